"""Encode a typed :class:`Scenario` as a WOMD Scenario record and write shards.

The bytes are standard protobuf wire format for ``waymo.open_dataset.Scenario``
(same field numbers and types, fields in field-number order), so both flowplan's
reader and Waymo's own tools accept them. Object states and map points, the
bulk of a record, are serialised in numpy (:func:`fastdecode.encode_fixed`)
rather than one protobuf object each. Invalid object states are written as
``valid: false`` only, as WOMD does for missing steps: their other values are
not stored and read back as zeros.
"""

from __future__ import annotations

import os
from typing import Iterable

import numpy as np

from flowplan.data.types import Polylines, Scenario
from flowplan.data.womd import schema
from flowplan.data.womd.decode import POINT_FIELDS, STATE_FIELDS
from flowplan.data.womd.fastdecode import encode_fixed
from flowplan.data.womd.tfrecord import TFRecordWriter

_LEN = 2  # protobuf wire type: length-delimited


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field: key, length, payload."""
    return _varint((number << 3) | _LEN) + _varint(len(payload)) + payload


def _points_bytes(points: np.ndarray, field_number: int) -> np.ndarray:
    """(P, 29) uint8: each row one ``MapPoint`` entry of field ``field_number``."""
    return encode_fixed({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2]}, POINT_FIELDS, field_number)


def _encode_tracks(s: Scenario) -> list[bytes]:
    tr = s.tracks
    a, t = tr.valid.shape
    values = {
        "center_x": tr.xyz[..., 0], "center_y": tr.xyz[..., 1], "center_z": tr.xyz[..., 2],
        "length": tr.size[..., 0], "width": tr.size[..., 1], "height": tr.size[..., 2],
        "heading": tr.heading, "velocity_x": tr.velocity[..., 0], "velocity_y": tr.velocity[..., 1],
        "valid": tr.valid,
    }
    full = encode_fixed({k: np.asarray(v).reshape(-1) for k, v in values.items()}, STATE_FIELDS, 3)
    width = full.shape[1]
    # invalid steps: "valid: false" only -> 0x1a 0x02 0x58 0x00
    compact = np.array([(3 << 3) | _LEN, 2, (11 << 3) | 0, 0], np.uint8)
    valid = tr.valid.reshape(-1)
    full[~valid, :4] = compact
    keep = np.zeros_like(full, dtype=bool)
    keep[valid] = True
    keep[~valid, :4] = True
    row_len = np.where(valid, width, 4).reshape(a, t)
    flat = full[keep]
    ends = np.cumsum(row_len.sum(axis=1))
    starts = ends - row_len.sum(axis=1)
    out = []
    for i in range(a):
        header = schema.TrackView(id=int(tr.id[i]), object_type=int(tr.object_type[i])).SerializeToString()
        out.append(_field(2, header + flat[starts[i] : ends[i]].tobytes()))
    return out


def _encode_polylines(p: Polylines, kind_field: int, points_field: int, header_msg, with_type: bool) -> list[bytes]:
    rows = _points_bytes(p.points, points_field) if len(p.points) else np.zeros((0, 29), np.uint8)
    out = []
    for i in range(len(p)):
        head = header_msg(type=int(p.type[i])) if with_type else header_msg()
        body = head.SerializeToString() + rows[p.offsets[i] : p.offsets[i + 1]].tobytes()
        feature = schema.MapFeatureView(id=int(p.feature_id[i])).SerializeToString() + _field(kind_field, body)
        out.append(_field(8, feature))
    return out


def _encode_map(s: Scenario) -> list[bytes]:
    m = s.map
    lanes = m.lanes
    out: list[bytes] = []

    rows = _points_bytes(lanes.points, 8) if len(lanes.points) else np.zeros((0, 29), np.uint8)
    for i in range(len(lanes)):
        head = schema.LaneCenterView(speed_limit_mph=float(lanes.speed_limit_mph[i]), type=int(lanes.type[i]),
                                     interpolating=bool(lanes.interpolating[i])).SerializeToString()
        tail = schema.LaneCenterView(entry_lanes=lanes.entry_lanes[i].tolist(),
                                     exit_lanes=lanes.exit_lanes[i].tolist()).SerializeToString()
        body = head + rows[lanes.offsets[i] : lanes.offsets[i + 1]].tobytes() + tail
        feature = schema.MapFeatureView(id=int(lanes.feature_id[i])).SerializeToString() + _field(3, body)
        out.append(_field(8, feature))
    out += _encode_polylines(m.road_lines, 4, 2, schema.RoadLineView, True)
    out += _encode_polylines(m.road_edges, 5, 2, schema.RoadEdgeView, True)
    ss = m.stop_signs
    for i in range(len(ss)):
        x, y, z = (float(v) for v in ss.position[i])
        f = schema.MapFeature(id=int(ss.feature_id[i]))
        f.stop_sign.lane.extend(ss.lanes[i].tolist())
        f.stop_sign.position.x, f.stop_sign.position.y, f.stop_sign.position.z = x, y, z
        out.append(_field(8, f.SerializeToString()))
    out += _encode_polylines(m.crosswalks, 8, 1, schema.PolygonView, False)
    out += _encode_polylines(m.speed_bumps, 9, 1, schema.PolygonView, False)
    out += _encode_polylines(m.driveways, 10, 1, schema.PolygonView, False)
    return out


def _encode_signals(s: Scenario) -> list[bytes]:
    """One ``DynamicMapState`` per step; lane-state entries are cached per
    (lane, state, stop point), since a lane's stop point rarely changes."""
    sig = s.signals
    order = np.argsort(sig.step, kind="stable")
    per_step = np.bincount(sig.step, minlength=s.num_steps)
    lanes = sig.lane_id[order].tolist()
    states = sig.state[order].tolist()
    points = sig.stop_point[order]
    cache: dict = {}
    entries = []
    for lane, state, p in zip(lanes, states, points):
        key = (lane, state, p.tobytes())
        b = cache.get(key)
        if b is None:
            ls = schema.TrafficSignalLaneState(lane=lane, state=state)
            ls.stop_point.x, ls.stop_point.y, ls.stop_point.z = (float(v) for v in p)
            b = cache[key] = _field(1, ls.SerializeToString())
        entries.append(b)
    out = []
    cursor = 0
    for t in range(s.num_steps):
        n = int(per_step[t])
        out.append(_field(7, b"".join(entries[cursor : cursor + n])))
        cursor += n
    return out


def encode_scenario(s: Scenario) -> bytes:
    """Serialise a scenario as a WOMD ``Scenario`` protobuf message."""
    # Fields in canonical (field number) order, as protobuf itself writes them.
    parts = [schema.Scenario(timestamps_seconds=s.timestamps.tolist()).SerializeToString()]  # 1
    parts += _encode_tracks(s)  # 2
    mid = schema.Scenario(objects_of_interest=s.objects_of_interest.tolist(), scenario_id=s.scenario_id,
                          sdc_track_index=int(s.sdc_index))
    parts.append(mid.SerializeToString())  # 4, 5, 6
    parts += _encode_signals(s)  # field 7
    parts += _encode_map(s)  # field 8
    last = schema.Scenario(current_time_index=int(s.current_time_index))
    for idx, diff in zip(s.tracks_to_predict.tolist(), s.tracks_to_predict_difficulty.tolist()):
        last.tracks_to_predict.add(track_index=idx, difficulty=diff)
    parts.append(last.SerializeToString())  # fields 10, 11
    return b"".join(parts)


def write_scenarios(path: str | os.PathLike, scenarios: Iterable[Scenario], *, validate: bool = True) -> int:
    """Write scenarios to one TFRecord shard atomically; returns the count."""
    with TFRecordWriter(path) as w:
        for s in scenarios:
            if validate:
                s.validate()
            w.write(encode_scenario(s))
        return w.count
