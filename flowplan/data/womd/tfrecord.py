"""TFRecord framing without TensorFlow, with CRC32C checks on length and data.

A TFRecord file is a sequence of records, each::

    uint64 length (little endian)
    uint32 masked_crc32c(length bytes)
    byte   data[length]
    uint32 masked_crc32c(data)

with ``masked(c) = ((c >> 15) | (c << 17)) + 0xa282ead8 (mod 2**32)``.

Reading streams one record at a time (a 1 GB shard is never loaded whole), and
never allocates a buffer for a length that has not passed its CRC and does not
fit in what is left of the file. A record whose data CRC fails is reported and
never returned. CRC32C comes from ``google-crc32c`` (Google's maintained,
hardware-accelerated implementation).
"""

from __future__ import annotations

import os
import struct
import tempfile
from pathlib import Path
from typing import BinaryIO, Iterator

import google_crc32c

from flowplan.core.errors import RecordError

_MASK_DELTA = 0xA282EAD8
_HEADER = struct.Struct("<QI")
_FOOTER = struct.Struct("<I")
#: Largest record the reader accepts when the file size is unknown (pipes).
MAX_RECORD_BYTES = 1 << 31


def masked_crc32c(data: bytes) -> int:
    """The TFRecord masked CRC32C of ``data``."""
    crc = google_crc32c.value(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


def frame(data: bytes) -> bytes:
    """One record's complete framed bytes."""
    length = struct.pack("<Q", len(data))
    return length + struct.pack("<I", masked_crc32c(length)) + data + struct.pack("<I", masked_crc32c(data))


def iter_records(path: str | os.PathLike, *, start: int = 0) -> Iterator[tuple[int, bytes]]:
    """Yield ``(record_index, data)`` for every record of a TFRecord file.

    Raises :class:`RecordError` at the first broken record. ``kind`` is one of
    ``empty_file``, ``truncated``, ``length_crc``, ``absurd_length``
    (framing broken: ``fatal_for_file``) or ``data_crc`` (this record only;
    iteration may continue with :func:`iter_records` ``start=index + 1``).
    """
    path = str(path)
    with open(path, "rb") as f:
        size = _file_size(f)
        if size == 0:
            raise RecordError(path, 0, "empty_file", "file is empty (0 bytes): not a TFRecord file",
                              fatal_for_file=True)
        index = 0
        while True:
            header = f.read(_HEADER.size)
            if not header:
                return
            if len(header) < _HEADER.size:
                raise RecordError(path, index, "truncated",
                                  f"truncated record header ({len(header)} of 12 bytes)", fatal_for_file=True)
            length, length_crc = _HEADER.unpack(header)
            if masked_crc32c(header[:8]) != length_crc:
                what = "not a TFRecord file" if index == 0 else "corrupt record framing"
                raise RecordError(path, index, "length_crc",
                                  f"{what}: length header CRC mismatch", fatal_for_file=True)
            remaining = (size - f.tell()) if size is not None else None
            limit = remaining - _FOOTER.size if remaining is not None else MAX_RECORD_BYTES
            if length > limit:
                if remaining is not None:
                    raise RecordError(path, index, "truncated",
                                      f"record length {length} bytes exceeds the {max(remaining, 0)} bytes left "
                                      f"in the file (truncated file?)", fatal_for_file=True)
                raise RecordError(path, index, "absurd_length",
                                  f"record length {length} bytes exceeds the {MAX_RECORD_BYTES} byte limit",
                                  fatal_for_file=True)
            if index < start:
                f.seek(length + _FOOTER.size, os.SEEK_CUR)
                index += 1
                continue
            data = f.read(length)
            footer = f.read(_FOOTER.size)
            if len(data) < length or len(footer) < _FOOTER.size:
                raise RecordError(path, index, "truncated", "file ends inside the record", fatal_for_file=True)
            if masked_crc32c(data) != _FOOTER.unpack(footer)[0]:
                raise RecordError(path, index, "data_crc", "data CRC mismatch (corrupt record)")
            yield index, data
            index += 1


def _file_size(f: BinaryIO) -> int | None:
    try:
        return os.fstat(f.fileno()).st_size if Path(f.name).is_file() else None
    except (OSError, AttributeError):
        return None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class TFRecordWriter:
    """Write records to ``path`` atomically: a temp file renamed on success.

    Use as a context manager; on an exception the temp file is removed and an
    existing ``path`` is left untouched.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        self._tmp = Path(tmp)
        self._f = os.fdopen(fd, "wb")
        self.count = 0

    def write(self, data: bytes) -> None:
        self._f.write(frame(data))
        self.count += 1

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()
        os.chmod(self._tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the usual permissions
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        if not self._f.closed:
            self._f.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "TFRecordWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def count_records(path: str | os.PathLike) -> int:
    """Number of records, reading only the 12-byte headers (seeks over data).

    Raises :class:`RecordError` on broken framing, like :func:`iter_records`.
    """
    path = str(path)
    n = 0
    with open(path, "rb") as f:
        size = _file_size(f)
        if size == 0:
            raise RecordError(path, 0, "empty_file", "file is empty (0 bytes): not a TFRecord file",
                              fatal_for_file=True)
        while True:
            header = f.read(_HEADER.size)
            if not header:
                return n
            if len(header) < _HEADER.size:
                raise RecordError(path, n, "truncated", "truncated record header", fatal_for_file=True)
            length, crc = _HEADER.unpack(header)
            if masked_crc32c(header[:8]) != crc:
                raise RecordError(path, n, "length_crc", "length header CRC mismatch", fatal_for_file=True)
            if size is not None and f.tell() + length + _FOOTER.size > size:
                raise RecordError(path, n, "truncated", "file ends inside the record", fatal_for_file=True)
            f.seek(length + _FOOTER.size, os.SEEK_CUR)
            n += 1
