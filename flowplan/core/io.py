"""Atomic file writes: a reader (or a resumed job) sees the old file or the new
one, never a half-written one. Write to a temporary name beside the target,
then ``os.replace``."""

from __future__ import annotations

import contextlib
import hashlib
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


def content_digest(path: str | Path) -> str:
    """16 hex digits of the sha256 of a file (or of every file under a folder, names included):
    what identifies a checkpoint by content, so one replaced at the same path is never taken for
    the one seen before."""
    p = Path(path)
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        with f.open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """flowplan's cache (built SUMO networks, ONNX exports of shipped models):
    ``$FLOWPLAN_CACHE``, else ``~/.cache/flowplan``."""
    return Path(os.environ.get("FLOWPLAN_CACHE", Path.home() / ".cache" / "flowplan"))
