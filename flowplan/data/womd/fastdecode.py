"""Bulk, vectorised decoding of many small protobuf messages of one type.

WOMD records hold thousands of tiny messages (an ``ObjectState`` per agent per
step, a ``MapPoint`` per map point). Touching each through the protobuf Python
API costs about a microsecond per field, several times the parse itself. But
such messages are almost always serialised with the same fields in the same
order, so all messages of one byte length share one *layout*: the same tags at
the same offsets. This module

1. concatenates the raw messages (given as ``bytes``, from the ``*View``
   messages of ``womd.proto``) into one numpy buffer,
2. groups them by length, derives the layout of each group from its first
   message, and verifies in numpy that every message of the group has the same
   tag bytes and varint widths at the same offsets,
3. gathers each field's bytes as a column and reinterprets them as
   little-endian doubles / floats or decodes varints, all in numpy.

Messages that do not fit their group's layout (a repeated or unknown
length-delimited field, a different field order) are decoded one by one with
the real protobuf class, so the result is always exactly what protobuf gives;
only the speed differs. Fields absent from a message take the proto2 default
(zero / False).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

#: field kind -> protobuf wire type
_WIRE = {"f64": 1, "f32": 5, "varint": 0, "bool": 0}
_DTYPE = {"f64": np.float64, "f32": np.float32, "varint": np.int64, "bool": np.bool_}


@dataclass(frozen=True)
class FieldSpec:
    number: int
    name: str
    kind: str  # "f64", "f32", "varint" (int64 / enum), "bool"


def _read_varint(b: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(b) or shift > 63:
            raise ValueError("bad varint")
        byte = b[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        if byte < 0x80:
            return value, pos
        shift += 7


def _layout(row: bytes, specs: dict[int, FieldSpec]):
    """[(spec, tag_offset, tag_width, value_offset, value_width)] or None if irregular."""
    out, seen, pos = [], set(), 0
    while pos < len(row):
        start = pos
        key, pos = _read_varint(row, pos)
        number, wire = key >> 3, key & 7
        spec = specs.get(number)
        if spec is None or wire != _WIRE[spec.kind] or number in seen:
            return None  # unknown, repeated or wrongly-typed field: slow path
        seen.add(number)
        if wire == 1:
            width = 8
        elif wire == 5:
            width = 4
        else:
            _, end = _read_varint(row, pos)
            width = end - pos
        if pos + width > len(row):
            return None
        out.append((spec, start, pos - start, pos, width))
        pos += width
    return out


def decode_messages(
    rows: Sequence[bytes],
    fields: Sequence[FieldSpec],
    slow_decode: Callable[[bytes], dict],
) -> dict[str, np.ndarray]:
    """Decode ``rows`` (serialised messages) into one array per field.

    ``slow_decode(row)`` returns ``{name: value}`` for one message via the
    real protobuf class; it is used only for rows that break their layout.
    Returns ``{name: (N,) array}`` with dtypes float64 / float32 / int64 / bool.
    """
    n = len(rows)
    lengths = np.fromiter(map(len, rows), np.int64, count=n)
    starts = np.zeros(n, np.int64)
    if n > 1:
        np.cumsum(lengths[:-1], out=starts[1:])
    return decode_spans(np.frombuffer(b"".join(rows), np.uint8), starts, lengths, fields, slow_decode)


def byte_rows(buf: np.ndarray, width: int) -> np.ndarray:
    """A zero-copy (len - width + 1,) array of ``width``-byte items starting at
    every byte of ``buf``: indexing it gathers whole messages (or doubles) with
    one copy per item instead of one per byte."""
    return np.ndarray((len(buf) - width + 1,), np.dtype(f"V{width}"), buffer=buf, strides=(1,))


def decode_spans(
    buf: np.ndarray,
    starts: np.ndarray,
    lengths: np.ndarray,
    fields: Sequence[FieldSpec],
    slow_decode: Callable[[bytes], dict],
    blocks: dict[str, Sequence[str]] | None = None,
) -> dict[str, np.ndarray]:
    """Decode N messages given as spans of one uint8 buffer (message i is
    ``buf[starts[i] : starts[i] + lengths[i]]``).

    ``blocks`` groups fields of one kind into output arrays, e.g.
    ``{"xyz": ("x", "y", "z")}`` gives one (N, 3) array; a block of one field is
    (N,); fields in no block are skipped. Default: one block per field, named
    after it.

    Each layout group's fields are read through strided views of its rows and
    written straight into their block columns (no per-field arrays to stack).
    """
    n = len(starts)
    if blocks is None:
        blocks = {f.name: (f.name,) for f in fields}
    kind = {f.name: f.kind for f in fields}
    where: dict[str, tuple[str, int]] = {}  # field -> (block, column)
    for b, names in blocks.items():
        if len({kind[m] for m in names}) != 1:
            raise ValueError(f"decode_spans: block {b!r} mixes field kinds")
        for col, m in enumerate(names):
            where[m] = (b, col)
    out = {b: np.zeros((n, len(names)), _DTYPE[kind[names[0]]]) for b, names in blocks.items()}
    if n:
        specs = {f.number: f for f in fields}
        counts = np.bincount(lengths)
        uniq = np.flatnonzero(counts)  # distinct lengths, cheaper than np.unique
        slow: list[int] = []
        for length in uniq.tolist():
            if length == 0:  # empty messages keep all defaults
                continue
            whole = counts[length] == n
            idx = np.arange(n) if whole else np.flatnonzero(lengths == length)
            s0 = starts[idx]
            if len(idx) > 1 and np.all(np.diff(s0) == length):  # back to back: a reshape, no gather
                mat = buf[s0[0] : s0[0] + len(idx) * length].reshape(-1, length)
            else:
                mat = byte_rows(buf, length)[s0].view(np.uint8).reshape(-1, length)
            layout = _layout(mat[0].tobytes(), specs)
            if layout is None:
                slow.extend(idx.tolist())
                continue
            ok = _check_layout(mat, mat[0], layout)
            if not ok.all():
                slow.extend(idx[~ok].tolist())
                idx, mat, whole = idx[ok], mat[ok], False
            rows = slice(None) if whole else idx
            for name, values in _extract(mat, layout):
                if name in where:
                    b, col = where[name]
                    out[b][rows, col] = values
        for i in slow:
            row = buf[starts[i] : starts[i] + lengths[i]].tobytes()
            for name, value in slow_decode(row).items():
                if name in where:
                    b, col = where[name]
                    out[b][i, col] = value
    return {b: (arr[:, 0] if len(blocks[b]) == 1 else arr) for b, arr in out.items()}


def _check_layout(mat: np.ndarray, ref: np.ndarray, layout) -> np.ndarray:
    """(N,) bool: rows with the reference row's tag bytes and varint widths."""
    tag_cols = np.concatenate([np.arange(t0, t0 + tw) for _s, t0, tw, _v0, _vw in layout])
    ok = (mat[:, tag_cols] == ref[tag_cols]).all(axis=1)
    var = [(v0, vw) for s, _t0, _tw, v0, vw in layout if s.kind in ("varint", "bool")]
    if var:
        last = np.array([v0 + vw - 1 for v0, vw in var])
        ok &= (mat[:, last] < 0x80).all(axis=1)
        more = [c for v0, vw in var for c in range(v0, v0 + vw - 1)]
        if more:
            ok &= (mat[:, more] >= 0x80).all(axis=1)
    return ok


def _extract(mat: np.ndarray, layout):
    """Yield ``(field name, (N,) values)`` for every field of a verified (N, L)
    group of rows (strided views where the bytes allow)."""
    mat = np.ascontiguousarray(mat)
    names, formats, offsets, multi = [], [], [], []
    for spec, _t0, _tw, v0, vw in layout:
        if spec.kind == "f64":
            fmt = "<f8"
        elif spec.kind == "f32":
            fmt = "<f4"
        elif vw == 1:
            fmt = "u1"
        else:
            multi.append((spec, v0, vw))
            continue
        names.append(spec.name), formats.append(fmt), offsets.append(v0)
    rec = mat.reshape(-1).view(np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                         "itemsize": mat.shape[1]}))
    for name in names:
        yield name, rec[name]
    for spec, v0, vw in multi:
        col = mat[:, v0 : v0 + vw].astype(np.uint64)
        acc = np.zeros(len(col), np.uint64)
        for k in range(vw):
            acc |= (col[:, k] & np.uint64(0x7F)) << np.uint64(7 * k)
        yield spec.name, (acc.view(np.int64) if spec.kind == "varint" else acc != 0)


def encode_fixed(values: dict[str, np.ndarray], fields: Sequence[FieldSpec], outer_tag: int) -> np.ndarray:
    """Serialise N messages with *all* ``fields`` present, each wrapped as a
    length-delimited field ``outer_tag`` of a parent message.

    Returns an (N, W) uint8 matrix: row i is the tag, the length byte and the
    message bytes. Vectorised counterpart of ``decode_messages``; the message
    must be shorter than 128 bytes and varints single-byte (bools, small enums).
    """
    parts: list[tuple[str, object]] = []
    size = 0
    for f in fields:
        wire, fmt, width = {"f64": (1, "<f8", 8), "f32": (5, "<f4", 4)}.get(f.kind, (0, "u1", 1))
        parts += [("tag", (f.number << 3) | wire), (f.name, fmt)]
        size += 1 + width
    if size >= 128 or outer_tag >= 16:
        raise ValueError("encode_fixed: message too long for a one-byte length")
    n = len(next(iter(values.values())))
    dtype = [("outer", "u1"), ("len", "u1")]
    fill: dict[str, object] = {"outer": (outer_tag << 3) | 2, "len": size}
    for k, (name, spec) in enumerate(parts):
        if name == "tag":
            dtype.append((f"t{k}", "u1"))
            fill[f"t{k}"] = spec
        else:
            dtype.append((name, spec))
            fill[name] = values[name]
    rec = np.empty(n, dtype=np.dtype(dtype))
    for name, v in fill.items():
        rec[name] = v
    return rec.view(np.uint8).reshape(n, size + 2)
