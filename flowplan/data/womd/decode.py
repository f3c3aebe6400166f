"""Decode one WOMD Scenario record (protobuf bytes) into a typed :class:`Scenario`.

Parsing uses the wire-compatible ``ScenarioView`` message, whose object states
and map points are raw bytes decoded in bulk by :mod:`fastdecode`; the result
is identical to decoding through the full ``Scenario`` message (a test checks
it field by field). Map feature kinds this schema does not know (added by a
future WOMD version) are skipped and counted, never a crash.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from google.protobuf.message import DecodeError

from flowplan.data.types import (
    Lanes,
    MapFeatures,
    Polylines,
    Ragged,
    Scenario,
    SignalStates,
    StopSigns,
    Tracks,
)
from flowplan.data.womd import schema
from flowplan.data.womd.fastdecode import FieldSpec, decode_messages, decode_spans
from flowplan.core.errors import ScenarioFormatError

STATE_FIELDS = (
    FieldSpec(2, "center_x", "f64"),
    FieldSpec(3, "center_y", "f64"),
    FieldSpec(4, "center_z", "f64"),
    FieldSpec(5, "length", "f32"),
    FieldSpec(6, "width", "f32"),
    FieldSpec(7, "height", "f32"),
    FieldSpec(8, "heading", "f32"),
    FieldSpec(9, "velocity_x", "f32"),
    FieldSpec(10, "velocity_y", "f32"),
    FieldSpec(11, "valid", "bool"),
)
#: output arrays of the bulk state decode: Tracks' channels, filled column by column
_STATE_BLOCKS = {"xyz": ("center_x", "center_y", "center_z"), "size": ("length", "width", "height"),
                 "heading": ("heading",), "velocity": ("velocity_x", "velocity_y"), "valid": ("valid",)}
POINT_FIELDS = (FieldSpec(1, "x", "f64"), FieldSpec(2, "y", "f64"), FieldSpec(3, "z", "f64"))


class NotAScenarioError(ScenarioFormatError):
    """The payload is not a WOMD Scenario (``kind`` says what it looks like)."""


@dataclass(frozen=True)
class DecodeInfo:
    """What decoding noticed without failing: unknown map kinds skipped."""

    unknown_map_features: int = 0


def _slow(cls, fields):
    names = [f.name for f in fields]

    def decode(row: bytes) -> dict:
        msg = cls.FromString(row)
        return {n: getattr(msg, n) for n in names}

    return decode


_slow_state = _slow(schema.ObjectState, STATE_FIELDS)
_slow_point = _slow(schema.MapPoint, POINT_FIELDS)


def _points(rows) -> np.ndarray:
    d = decode_messages(rows, POINT_FIELDS, _slow_point)
    return np.stack([d["x"], d["y"], d["z"]], axis=1) if len(rows) else np.zeros((0, 3))


def looks_like_tf_example(data: bytes) -> bool:
    """True for a WOMD ``tf.Example`` record (features such as ``state/x``)."""
    return data[:1] == b"\x0a" and (b"state/" in data[:200_000] or b"roadgraph_samples/" in data[:200_000])


def decode_scenario(data: bytes) -> tuple[Scenario, DecodeInfo]:
    """Decode and return ``(scenario, info)``; the scenario is *not* validated.

    Raises :class:`NotAScenarioError` when the bytes are not a Scenario.
    """
    if looks_like_tf_example(data):
        raise NotAScenarioError("tf_example", "tf.Example format (WOMD tf_example files), not Scenario; "
                                "use the scenario/ files of the dataset")
    try:
        v = schema.ScenarioBulk.FromString(data)
    except DecodeError as e:
        raise NotAScenarioError("not_scenario", f"not a Scenario protobuf ({e})") from None
    except RecursionError:
        raise NotAScenarioError("not_scenario", "not a Scenario protobuf (nesting too deep)") from None
    num_steps = len(v.timestamps_seconds)
    if num_steps == 0 and len(v.tracks) == 0 and not v.HasField("scenario_id"):
        raise NotAScenarioError("not_scenario", "not a Scenario protobuf (no id, timestamps or tracks)")

    # The bulk path (one packed array per column); any irregular part is decoded
    # again through the view messages, which are exact for every valid record.
    view = None
    tracks = _bulk_tracks(list(v.tracks), num_steps)
    bulk_map = _bulk_map(v)
    signals = _bulk_signals(v)
    if tracks is None or bulk_map is None or signals is None:
        view = schema.ScenarioView.FromString(data)
    if tracks is None:
        tracks = _decode_tracks(view, num_steps)
    map_features, unknown = bulk_map if bulk_map is not None else _decode_map(view)
    if signals is None:
        signals = _decode_signals(view)
    scenario = Scenario(
        scenario_id=v.scenario_id,
        timestamps=np.asarray(v.timestamps_seconds, np.float64),
        current_time_index=int(v.current_time_index),
        tracks=tracks,
        map=map_features,
        signals=signals,
        sdc_index=int(v.sdc_track_index),
        tracks_to_predict=np.array([r.track_index for r in v.tracks_to_predict], np.int64),
        tracks_to_predict_difficulty=np.array([r.difficulty for r in v.tracks_to_predict], np.int8),
        objects_of_interest=np.asarray(v.objects_of_interest, np.int64),
    )
    return scenario, DecodeInfo(unknown_map_features=unknown)


def _varint_len(n: np.ndarray) -> np.ndarray:
    """Bytes of the varint encoding of each non-negative ``n``."""
    out = np.ones(n.shape, np.int64)
    for k in range(1, 10):
        out += n >= (1 << (7 * k))
    return out


def _varints(buf: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(values as uint64, widths) of the varints starting at ``pos``; None if one
    is longer than 10 bytes."""
    win = buf[pos[:, None] + np.arange(10)]
    last = win < 0x80
    if not last.any(axis=1).all():
        return None
    width = last.argmax(axis=1) + 1
    shift = (7 * np.arange(10)).astype(np.uint64)
    keep = np.arange(10) < width[:, None]
    values = (((win & 0x7F).astype(np.uint64) << shift) * keep).sum(axis=1, dtype=np.uint64)
    return values, width


def _bulk_tracks(raw: list[bytes], num_steps: int) -> Tracks | None:
    """Tracks from their raw bytes, scanned in numpy: each Track must be written
    as id, object_type, then exactly ``num_steps`` states of under 128 bytes (how
    every WOMD writer lays it out); any other layout returns None (view path)."""
    a = len(raw)
    if a == 0 or num_steps == 0:
        return None
    lengths = np.fromiter(map(len, raw), np.int64, count=a)
    starts = np.zeros(a, np.int64)
    np.cumsum(lengths[:-1], out=starts[1:])
    ends = starts + lengths
    pad = 2 + 130 * num_steps  # a bad length byte can jump at most this far before the check
    buf = np.frombuffer(b"".join([*raw, bytes(pad)]), np.uint8)
    if not (buf[starts] == 0x08).all():
        return None
    got = _varints(buf, starts + 1)
    if got is None:
        return None
    ids, w = got
    tpos = starts + 1 + w
    if not (buf[tpos] == 0x10).all() or not (buf[tpos + 1] < 0x80).all():
        return None
    types = buf[tpos + 1].astype(np.int64)
    if types.max() > 4:  # an enum value this schema does not know: the view path's default applies
        return None
    # walk the states of every track at once, one step per iteration: a state is
    # 0x1A, a one-byte length L < 128 and L bytes, so the next one starts L + 2 on
    st = np.empty((num_steps + 1, a), np.int64)
    st[0] = tpos + 2
    lens = buf[1:]  # lens[p] = the length byte of a state whose tag is at p
    for k in range(num_steps):
        np.add(st[k], lens.take(st[k]), out=st[k + 1])
        st[k + 1] += 2
    if not (st[-1] == ends).all():
        return None
    st = st[:-1].T.ravel()  # track-major, like the outputs
    ln = lens.take(st)
    if not (buf.take(st) == 0x1A).all() or not (ln < 0x80).all():
        return None
    d = decode_spans(buf, st + 2, ln.astype(np.int64), STATE_FIELDS, _slow_state, _STATE_BLOCKS)
    shape = (a, num_steps)
    return Tracks(
        id=ids.view(np.int64).astype(np.int32).astype(np.int64),  # int32 on the wire, sign-extended
        object_type=types.astype(np.int8),
        xyz=d["xyz"].reshape(*shape, 3),
        size=d["size"].reshape(*shape, 3),
        heading=d["heading"].reshape(shape),
        velocity=d["velocity"].reshape(*shape, 2),
        valid=d["valid"].reshape(shape),
    )


def _bulk_points(pts) -> tuple[np.ndarray, np.ndarray] | None:
    """((P, 3) points, (N,) counts) of N merged ``PointsBulk`` messages, or None
    unless each re-serialises as exactly three packed columns x, y, z of one
    length (a point missing a coordinate would break that)."""
    n = len(pts)
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    blobs = [p.SerializeToString() for p in pts]
    size = np.fromiter(map(len, blobs), np.int64, count=n)
    # a blob is 3 * (1 + varint(8 k) + 8 k) bytes for k points: solve for k
    third = size // 3
    nx = np.zeros(n, np.int64)
    h = np.zeros(n, np.int64)
    for width in (1, 2, 3):
        k = (third - 1 - width) // 8
        hit = (size == 3 * (1 + width + 8 * k)) & (k > 0) & (_varint_len(8 * k) == width)
        nx[hit], h[hit] = k[hit], 1 + width
    if not np.array_equal(size, 3 * (h + 8 * nx)) or size.max() >= 3 * (4 + 8 * (1 << 18)):
        return None
    total = int(nx.sum())
    if total == 0:
        return np.zeros((0, 3)), nx
    joined = b"".join(blobs)
    buf = np.frombuffer(joined, np.uint8)
    nb = 8 * nx
    block = h + nb
    first = np.zeros(n, np.int64)
    np.cumsum(size[:-1], out=first[1:])
    for col in range(3):  # every column header, its tag and its length varint, checked
        at = (first + col * block)[nx > 0]
        hh, length = h[nx > 0], nb[nx > 0]
        if not (buf[at] == (0x0A + 8 * col)).all():
            return None
        for b in range(3):
            sel = hh > 1 + b
            want = (length[sel] >> (7 * b)) & 0x7F | np.where(hh[sel] > 2 + b, 0x80, 0)
            if not (buf[at[sel] + 1 + b] == want).all():
                return None
    # each polyline's x, y and z are contiguous runs of doubles: join the runs of a column as
    # bytes (one memoryview slice per polyline, no per-point index arithmetic, no numpy call
    # per slice; 0.6 + 0.15 ms less on a 20k-point map than per-point offsets)
    out = np.empty((total, 3))
    view = memoryview(joined)
    starts, blocks, nbytes = (first + h).tolist(), block.tolist(), nb.tolist()
    for col in range(3):
        runs = b"".join([view[s0 + col * b: s0 + col * b + m] for s0, b, m in zip(starts, blocks, nbytes)])
        out[:, col] = np.frombuffer(runs, "<f8")
    return out, nx


def _bulk_map(v) -> tuple[MapFeatures, int] | None:
    """The map through merged ``PointsBulk`` polylines, or None if irregular."""
    groups, unknown = _group_features(v.map_features)
    pts = [getattr(m, attr) for k, attr in _POLY_KINDS.items() for _, m in groups[k]]
    got = _bulk_points(pts)
    if got is None:
        return None
    all_points, counts = got
    item, point = 0, 0  # cursors: polylines come in _POLY_KINDS order

    def polylines(kind: str, with_type: bool) -> Polylines:
        nonlocal item, point
        items = groups[kind]
        offsets = np.zeros(len(items) + 1, np.int64)
        np.cumsum(counts[item : item + len(items)], out=offsets[1:])
        pts = all_points[point : point + offsets[-1]]
        item, point = item + len(items), point + int(offsets[-1])
        typ = np.array([m.type for _, m in items] if with_type else [0] * len(items), np.int16)
        return Polylines(np.array([i for i, _ in items], np.int64), typ, pts, offsets)

    return _assemble_map(groups, polylines), unknown


def _bulk_signals(v) -> SignalStates | None:
    """Signal records of all steps at once, or None if irregular.

    Each step's lane states are one merged ``LaneStatesBulk``; the steps'
    serialisations concatenated parse as one more merged message, so every
    lane id, state and stop point of the scenario comes out in one packed
    array each (in step order) and numpy reads the stop points' three packed
    columns whole. A lane state without a stop point or a state takes the view
    path: each step's stop-point count must equal its lane count, and the
    merged state, y and z counts the total (a step that loses a field while
    another repeats it would pass; protobuf would keep the last of the two).
    """
    steps = [d.lane_states for d in v.dynamic_map_states]
    n = len(steps)
    counts = np.fromiter((len(s.lane) for s in steps), np.int64, count=n)
    if not np.array_equal(np.fromiter((len(s.stop_point.x) for s in steps), np.int64, count=n), counts):
        return None
    total = int(counts.sum())
    merged = schema.LaneStatesBulk.FromString(b"".join([s.SerializeToString() for s in steps]))
    if any(len(c) != total for c in (merged.state, merged.stop_point.y, merged.stop_point.z)):
        return None
    stop = np.zeros((0, 3))
    if total:
        blob = merged.stop_point.SerializeToString()
        nb = 8 * total
        h = 1 + int(_varint_len(np.array([nb]))[0])  # tag byte + length varint of one packed column
        arr = np.frombuffer(blob, np.uint8)
        if len(blob) != 3 * (h + nb) or any(arr[c * (h + nb)] != 0x0A + 8 * c for c in range(3)):
            return None  # unknown fields in a stop point, or the like
        stop = np.empty((total, 3))
        for col in range(3):
            stop[:, col] = arr[col * (h + nb) + h : (col + 1) * (h + nb)].view("<f8")
    return SignalStates(
        step=np.repeat(np.arange(n, dtype=np.int32), counts),
        lane_id=np.fromiter(merged.lane, np.int64, count=total),
        state=np.fromiter(merged.state, np.int8, count=total),
        stop_point=stop,
    )


def _decode_tracks(v, num_steps: int) -> Tracks:
    a = len(v.tracks)
    counts = [len(t.states) for t in v.tracks]
    for i, c in enumerate(counts):
        if c != num_steps:
            raise NotAScenarioError("invalid", f"track index {i} has {c} states but the scenario has "
                                    f"{num_steps} timestamps")
    rows = list(itertools.chain.from_iterable(t.states for t in v.tracks))
    d = decode_messages(rows, STATE_FIELDS, _slow_state)
    shape = (a, num_steps)

    def cols(*names, dtype):
        return np.stack([d[n].reshape(shape) for n in names], axis=-1).astype(dtype, copy=False)

    return Tracks(
        id=np.array([t.id for t in v.tracks], np.int64),
        object_type=np.array([t.object_type for t in v.tracks], np.int8),
        xyz=cols("center_x", "center_y", "center_z", dtype=np.float64),
        size=cols("length", "width", "height", dtype=np.float32),
        heading=d["heading"].reshape(shape),
        velocity=cols("velocity_x", "velocity_y", dtype=np.float32),
        valid=d["valid"].reshape(shape),
    )


_POLY_KINDS = {"lane": "polyline", "road_line": "polyline", "road_edge": "polyline",
               "crosswalk": "polygon", "speed_bump": "polygon", "driveway": "polygon"}


def _group_features(features) -> tuple[dict[str, list], int]:
    """{kind: [(feature id, kind message)]} and the count of features of unknown kind."""
    groups: dict[str, list] = {k: [] for k in (*_POLY_KINDS, "stop_sign")}
    unknown = 0
    for feat in features:
        kind = feat.WhichOneof("feature_data")
        if kind is None:
            unknown += 1
            continue
        groups[kind].append((feat.id, getattr(feat, kind)))
    return groups, unknown


def _decode_map(v, points=_points) -> tuple[MapFeatures, int]:
    groups, unknown = _group_features(v.map_features)

    # All map points of all kinds are decoded in one bulk call, then split.
    containers = {k: [getattr(m, attr) for _, m in groups[k]] for k, attr in _POLY_KINDS.items()}
    all_points = points(list(itertools.chain.from_iterable(itertools.chain.from_iterable(containers.values()))))
    cursor = 0

    def polylines(kind: str, with_type: bool) -> Polylines:
        nonlocal cursor
        items = groups[kind]
        offsets = np.zeros(len(items) + 1, np.int64)
        np.cumsum(np.fromiter(map(len, containers[kind]), np.int64, count=len(items)), out=offsets[1:])
        pts = all_points[cursor : cursor + offsets[-1]]
        cursor += int(offsets[-1])
        typ = np.array([m.type for _, m in items] if with_type else [0] * len(items), np.int16)
        ids = np.array([i for i, _ in items], np.int64)
        return Polylines(ids, typ, pts, offsets)

    return _assemble_map(groups, polylines), unknown


def _assemble_map(groups: dict[str, list], polylines) -> MapFeatures:
    """MapFeatures from the (id, message) items per kind; ``polylines(kind, with_type)``
    builds each kind's Polylines and must be called in ``_POLY_KINDS`` order."""
    lane_base = polylines("lane", True)  # order must follow _POLY_KINDS
    lane_items = groups["lane"]
    lanes = Lanes(
        lane_base.feature_id, lane_base.type, lane_base.points, lane_base.offsets,
        speed_limit_mph=np.array([m.speed_limit_mph for _, m in lane_items], np.float32),
        interpolating=np.array([m.interpolating for _, m in lane_items], np.bool_),
        entry_lanes=Ragged.from_lists([m.entry_lanes for _, m in lane_items]),
        exit_lanes=Ragged.from_lists([m.exit_lanes for _, m in lane_items]),
    )
    road_lines = polylines("road_line", True)
    road_edges = polylines("road_edge", True)
    crosswalks = polylines("crosswalk", False)
    speed_bumps = polylines("speed_bump", False)
    driveways = polylines("driveway", False)
    stops = groups["stop_sign"]
    stop_signs = StopSigns(
        feature_id=np.array([i for i, _ in stops], np.int64),
        position=np.array([[m.position.x, m.position.y, m.position.z] for _, m in stops], np.float64).reshape(-1, 3),
        lanes=Ragged.from_lists([m.lane for _, m in stops]),
    )
    return MapFeatures(lanes, road_lines, road_edges, crosswalks, speed_bumps, driveways, stop_signs)


def _decode_signals(v, points=_points) -> SignalStates:
    per_step = [dms.lane_states for dms in v.dynamic_map_states]
    counts = np.fromiter(map(len, per_step), np.int64, count=len(per_step))
    records = list(itertools.chain.from_iterable(per_step))
    return SignalStates(
        step=np.repeat(np.arange(len(per_step), dtype=np.int32), counts),
        lane_id=np.array([r.lane for r in records], np.int64),
        state=np.array([r.state for r in records], np.int8),
        stop_point=points([r.stop_point for r in records]),
    )
