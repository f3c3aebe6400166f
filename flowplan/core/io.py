"""Atomic file writes: a reader (or a resumed job) sees the old file or the new
one, never a half-written one. Write to a temporary name beside the target,
then ``os.replace``."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import Iterator


def _tmp_of(path: Path) -> Path:
    # the suffix stays last: writers that choose a format by suffix (Pillow, numpy) still do
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically; creates parent folders."""
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path to write (a file or a folder) that replaces ``path`` on success
    and is removed on failure: ``with atomic_path(out) as tmp: torch.save(x, tmp)``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_of(path)
    _remove(tmp)
    try:
        yield tmp
        if tmp.is_dir() and path.is_dir():
            shutil.rmtree(path)  # os.replace cannot replace a non-empty folder
        os.replace(tmp, path)
    finally:
        _remove(tmp)


def _remove(p: Path) -> None:
    if p.is_dir():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists():
        p.unlink()


def cache_dir() -> Path:
    """flowplan's cache (built SUMO networks, ONNX exports of shipped models):
    ``$FLOWPLAN_CACHE``, else ``~/.cache/flowplan``."""
    return Path(os.environ.get("FLOWPLAN_CACHE", Path.home() / ".cache" / "flowplan"))
