"""Progress bars for long work: tqdm on a terminal; elsewhere (a log file, a pipe,
CI) one plain line each time another tenth is done, instead of tqdm's
carriage-return frames that fill a log with redraws."""

from __future__ import annotations

import sys
import time

from tqdm import tqdm


class LineProgress:
    """The part of tqdm's interface flowplan uses, printing whole lines to ``file``."""

    def __init__(self, total: int | None = None, desc: str = "", unit: str = "it", initial: int = 0,
                 disable: bool = False, file=None, step_percent: int = 10):
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self.disable, self.file = disable, file or sys.stderr
        self.step = step_percent
        self._next = self._after(initial)
        self._postfix = ""
        self._t0 = time.perf_counter()
        self._closed = False
        self._printed = None

    def _after(self, n: int) -> int:
        if not self.total:
            return 0
        return (int(100 * n / self.total) // self.step + 1) * self.step

    def _line(self) -> None:
        el = time.perf_counter() - self._t0
        of = f"/{self.total}" if self.total else ""
        pct = f" {100 * self.n / self.total:3.0f}%" if self.total else ""
        post = f" {self._postfix}" if self._postfix else ""
        self._printed = self.n
        print(f"{self.desc}:{pct} {self.n}{of} {self.unit} [{el:.0f} s]{post}", file=self.file, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.disable or not self.total:
            return
        if 100 * self.n / self.total >= self._next or self.n >= self.total:
            self._next = self._after(self.n)
            self._line()

    def set_postfix(self, **kw) -> None:
        self._postfix = ", ".join(f"{k}={v}" for k, v in kw.items())

    def close(self) -> None:
        if not self._closed and not self.disable and self.total and self._printed != self.n:
            self._line()
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def progress(total: int | None = None, desc: str = "", unit: str = "it", *, disable: bool = False, initial: int = 0,
             leave: bool = True, file=None):
    """A progress bar: tqdm when ``file`` (default stderr) is a terminal, else :class:`LineProgress`."""
    f = file or sys.stderr
    if not disable and hasattr(f, "isatty") and f.isatty():
        return tqdm(total=total, desc=desc, unit=unit, initial=initial, leave=leave, file=f)
    return LineProgress(total=total, desc=desc, unit=unit, initial=initial, disable=disable, file=f)
