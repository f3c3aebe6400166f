"""ScenarioNet scenario dicts -> typed :class:`~flowplan.data.types.Scenario` windows.

One ScenarioNet file holds one whole log (nuScenes ~20 s, WOMD training_20s
19.9 s, nuPlan and Argoverse 2 their own lengths) at 10 Hz; flowplan's
scenes are WOMD-shaped: 11 history steps, "now", 80 future steps. The
window rule (:class:`WindowConfig`):

* a scene of exactly ``history + future`` steps (91) that carries a
  ``current_time_index`` is taken as it is, id unchanged (a WOMD-derived
  validation record);
* otherwise windows of 91 steps start at 0, ``stride``, 2 ``stride``, ...
  while they fit; "now" is step 10 of each window and its id is
  ``<scenario id>_t<first step, 3 digits>`` (so ids stay unique per window);
* a scene shorter than 91 steps but at least ``history`` steps long gives one
  window with a shorter future (the masks say so); shorter scenes are
  refused (``too_short``).

Within a window, tracks never valid are dropped (the SDC always stays), and
``tracks_to_predict`` / ``objects_of_interest`` keep the tracks still there.
Logs sampled at an integer fraction of 0.1 s (e.g. 20 Hz) are decimated to
10 Hz; any other rate is refused.

Type mapping (every kind of the format): VEHICLE, PEDESTRIAN, CYCLIST and
OTHER map to WOMD's types; TRAFFIC_CONE, TRAFFIC_BARRIER and TRAFFIC_OBJECT
are static obstacles and map to OTHER (as WOMD labels them); tracks of an
unknown or UNSET type are skipped and counted. Lanes, road lines, road edges,
stop signs, crosswalks, speed bumps and driveways map to the WOMD map kinds;
nuPlan's unstructured lanes map to an UNDEFINED lane; a sidewalk polygon is
a road-edge BOUNDARY (closed); unknown map kinds are skipped and counted.
Signal states: WOMD's ``LANE_STATE_*`` names and nuPlan's ``TRAFFIC_LIGHT_*``
colours. String ids that are all decimal keep their value; otherwise the ids
of that namespace are numbered in file order (the original ids are lost in
the typed model, which uses int64 ids).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from flowplan.core.constants import DT
from flowplan.core.errors import FlowplanError, ScenarioFormatError
from flowplan.data.types import (
    LaneType,
    Lanes,
    MapFeatures,
    ObjectType,
    Polylines,
    Ragged,
    RoadEdgeType,
    RoadLineType,
    Scenario,
    SignalState,
    SignalStates,
    StopSigns,
    Tracks,
)

OBJECT_TYPES = {
    "VEHICLE": ObjectType.VEHICLE, "PEDESTRIAN": ObjectType.PEDESTRIAN, "CYCLIST": ObjectType.CYCLIST,
    "OTHER": ObjectType.OTHER, "TRAFFIC_CONE": ObjectType.OTHER, "TRAFFIC_BARRIER": ObjectType.OTHER,
    "TRAFFIC_OBJECT": ObjectType.OTHER,
}
LANE_TYPES = {
    "LANE_SURFACE_STREET": LaneType.SURFACE_STREET, "LANE_FREEWAY": LaneType.FREEWAY,
    "LANE_BIKE_LANE": LaneType.BIKE_LANE, "LANE_UNKNOWN": LaneType.UNDEFINED,
    "LANE_SURFACE_UNSTRUCTURE": LaneType.UNDEFINED,
}
ROAD_LINE_TYPES = {f"ROAD_LINE_{t.name}": t for t in RoadLineType if t is not RoadLineType.UNKNOWN}
ROAD_LINE_TYPES["UNKNOWN_LINE"] = RoadLineType.UNKNOWN
ROAD_LINE_TYPES["ROAD_LINE_UNKNOWN"] = RoadLineType.UNKNOWN
ROAD_EDGE_TYPES = {
    "ROAD_EDGE_BOUNDARY": RoadEdgeType.BOUNDARY, "ROAD_EDGE_MEDIAN": RoadEdgeType.MEDIAN,
    "ROAD_EDGE_SIDEWALK": RoadEdgeType.BOUNDARY, "ROAD_EDGE_UNKNOWN": RoadEdgeType.UNKNOWN,
    "UNKNOWN": RoadEdgeType.UNKNOWN,
}
POLYGON_KINDS = {"CROSSWALK": "crosswalks", "SPEED_BUMP": "speed_bumps", "DRIVEWAY": "driveways"}
SIGNAL_STATES = {f"LANE_STATE_{s.name}": s for s in SignalState}
SIGNAL_STATES.update({
    "TRAFFIC_LIGHT_GREEN": SignalState.GO, "TRAFFIC_LIGHT_RED": SignalState.STOP,
    "TRAFFIC_LIGHT_YELLOW": SignalState.CAUTION, "TRAFFIC_LIGHT_UNKNOWN": SignalState.UNKNOWN,
})


class ScenarioNetError(ScenarioFormatError):
    """The dict is not a usable ScenarioNet scenario; ``kind`` counts it."""


@dataclass(frozen=True)
class WindowConfig:
    """How long logs are cut into WOMD-shaped scenes (see the module doc)."""

    history: int = 11   # steps up to and including "now"
    future: int = 80
    stride: int = 80    # steps between window starts: each future step is scored once

    def __post_init__(self):
        if self.history < 1 or self.future < 0 or self.stride < 1:
            raise FlowplanError(f"window: need history >= 1, future >= 0, stride >= 1 (got {self})")

    @property
    def length(self) -> int:
        return self.history + self.future

    def starts(self, num_steps: int) -> list[int]:
        if num_steps < self.history:
            return []
        if num_steps <= self.length:
            return [0]
        return list(range(0, num_steps - self.length + 1, self.stride))


@dataclass
class DecodeCounts:
    """What decoding skipped without failing, by reason; and what it repaired, by kind."""

    skipped: Counter = field(default_factory=Counter)
    repaired: Counter = field(default_factory=Counter)


#: a vehicle whose box is wider than long by more than this (m) has its length and width swapped:
#: the shared nuScenes file's ego is 1.73 m long and 4.08 m wide (the car is 4.08 x 1.73), which
#: drew it sideways and made every closed-loop drive of it overlap the next lane's traffic
SWAPPED_BOX_MARGIN = 0.1


def _ids(keys) -> dict[str, int]:
    """String ids -> int64 ids, unique (decimal ids keep their value)."""
    keys = [str(k) for k in keys]
    if all(k.lstrip("-").isdigit() for k in keys) and len({int(k) for k in keys}) == len(keys):
        return {k: int(k) for k in keys}
    return {k: i for i, k in enumerate(keys)}


def _arr(a, name: str, dtype=np.float64) -> np.ndarray:
    try:
        return np.asarray(a, dtype)
    except (TypeError, ValueError) as e:
        raise ScenarioNetError("invalid", f"{name}: not numeric ({e})") from None


def _points(a, name: str) -> np.ndarray:
    """(N, 2) or (N, 3) list/array -> (N, 3) float64 (z = 0 where absent)."""
    p = _arr(a, name)
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ScenarioNetError("invalid", f"{name}: points shaped {p.shape}, expected (N, 2) or (N, 3)")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((len(p), 1))], axis=1)
    return p


def _per_step(a, name: str, t: int, width: int | None) -> np.ndarray:
    """A track state array -> (T,) or (T, width); accepts (T, 1) for scalars."""
    x = _arr(a, name)
    if width is None:
        x = x.reshape(x.shape[0], -1)[:, 0] if x.ndim == 2 and x.shape[1] == 1 else x
        ok = x.shape == (t,)
    else:
        if x.ndim == 2 and x.shape[1] > width:
            x = x[:, :width]
        if x.ndim == 2 and x.shape[1] == 2 and width == 3:
            x = np.concatenate([x, np.zeros((len(x), 1))], axis=1)
        ok = x.shape == (t, width)
    if not ok:
        want = f"({t}, {width})" if width else f"({t},)"
        raise ScenarioNetError("invalid", f"{name}: shape {x.shape}, expected {want}")
    return x


def _decimation(ts: np.ndarray | None, meta: dict, n: int) -> int:
    """Steps to keep every: 1 at 10 Hz, 2 at 20 Hz; refuses other rates."""
    dt = None
    if ts is not None and ts.shape == (n,) and n > 1 and np.all(np.diff(ts) > 0):
        dt = float(np.median(np.diff(ts)))
    elif meta.get("sample_rate"):
        dt = float(meta["sample_rate"])
    if dt is None:
        return 1
    k = round(DT / dt)
    if k < 1 or abs(k * dt - DT) > 0.1 * DT:
        raise ScenarioNetError("sample_rate", f"sampled every {dt:.3f} s; flowplan needs 10 Hz or a multiple of it")
    return k


def decode_scenarionet(d: object, window: WindowConfig = WindowConfig(),
                       counts: DecodeCounts | None = None) -> list[Scenario]:
    """All windows of one ScenarioNet scenario dict (not validated).

    Raises :class:`ScenarioNetError` for a dict that is not a scenario or
    that no window can be cut from.
    """
    counts = counts if counts is not None else DecodeCounts()
    if not isinstance(d, dict) or not {"tracks", "map_features", "metadata"} <= set(d):
        what = type(d).__name__ if not isinstance(d, dict) else f"a dict with keys {sorted(map(str, d))[:6]}"
        raise ScenarioNetError("not_scenario", f"not a ScenarioNet scenario ({what}; expected the keys "
                               "tracks, map_features, metadata)")
    meta = d["metadata"] if isinstance(d["metadata"], dict) else {}
    tracks_in = d["tracks"]
    if not isinstance(tracks_in, dict) or not tracks_in:
        raise ScenarioNetError("invalid", "scenario has no tracks")
    sid = str(d.get("id", meta.get("scenario_id", meta.get("id", ""))))
    n_total = int(d.get("length") or next(iter(tracks_in.values()))["state"]["position"].shape[0])
    ts = _arr(meta["ts"], "metadata.ts") if meta.get("ts") is not None else None
    step = _decimation(ts, meta, n_total)
    keep = np.arange(0, n_total, step)
    t = len(keep)

    tracks, sdc_index, track_keys = _tracks(tracks_in, str(meta.get("sdc_id", "")), n_total, keep, counts)
    map_features, lane_key_to_id = _map(d["map_features"], counts)
    sig_lane, sig_state, sig_stop = _signal_matrix(d.get("dynamic_map_states") or {}, lane_key_to_id,
                                                   map_features, n_total, keep, counts)
    if ts is not None and ts.shape == (n_total,) and np.all(np.diff(ts[keep]) > 0):
        times = ts[keep].astype(np.float64)
    else:
        times = np.arange(t) * DT

    key_to_index = {k: i for i, k in enumerate(track_keys)}
    ttp = meta.get("tracks_to_predict") or {}
    ttp_items = ttp.items() if isinstance(ttp, dict) else ((str(x), {}) for x in ttp)
    ttp_idx = [(key_to_index[str(k)], int((v or {}).get("difficulty", 0) or 0)) for k, v in ttp_items
               if str(k) in key_to_index]
    ooi = [str(k) for k in (meta.get("objects_of_interest") or []) if str(k) in key_to_index]

    current = meta.get("current_time_index")
    if t == window.length and current is not None and step == 1 and 0 <= int(current) < t:
        windows = [(0, int(current), sid, True)]
    else:
        windows = [(s, window.history - 1, f"{sid}_t{s * step:03d}", False) for s in window.starts(t)]
    if not windows:
        raise ScenarioNetError("too_short", f"scene has {t} steps at 10 Hz, fewer than the {window.history} "
                               "history steps a window needs")
    out = []
    for s, now, wid, as_is in windows:
        e = min(s + window.length, t)
        valid = tracks.valid[:, s:e]
        alive = valid.any(axis=1) | as_is  # a scene taken as it is keeps every track
        alive[sdc_index] = True
        idx = np.flatnonzero(alive)
        remap = -np.ones(len(alive), np.int64)
        remap[idx] = np.arange(len(idx))
        sub = Tracks(tracks.id[idx], tracks.object_type[idx], tracks.xyz[idx, s:e], tracks.size[idx, s:e],
                     tracks.heading[idx, s:e], tracks.velocity[idx, s:e], valid[idx])
        pred = [(int(remap[i]), dif) for i, dif in ttp_idx if remap[i] >= 0 and (as_is or valid[i, now])]
        states = sig_state[:, s:e]
        li, ti = np.nonzero(states >= 0)
        order = np.lexsort((li, ti))  # by step, then by signal
        li, ti = li[order], ti[order]
        out.append(Scenario(
            scenario_id=wid,
            timestamps=times[s:e].copy(),
            current_time_index=now,
            tracks=sub,
            map=map_features,
            signals=SignalStates(ti.astype(np.int32), sig_lane[li], states[li, ti].astype(np.int8), sig_stop[li]),
            sdc_index=int(remap[sdc_index]),
            tracks_to_predict=np.array([i for i, _ in pred], np.int64),
            tracks_to_predict_difficulty=np.array([dif for _, dif in pred], np.int8),
            objects_of_interest=np.array([tracks.id[key_to_index[k]] for k in ooi
                                          if remap[key_to_index[k]] >= 0], np.int64),
        ))
    return out


def _tracks(tracks_in: dict, sdc_key: str, n: int, keep: np.ndarray, counts: DecodeCounts):
    """-> (Tracks over the kept steps, sdc index, kept track keys)."""
    keys, types, xyz, size, heading, vel, valid = [], [], [], [], [], [], []
    for key, tr in tracks_in.items():
        key = str(key)
        typ = OBJECT_TYPES.get(str(tr.get("type", "")) if isinstance(tr, dict) else "")
        if typ is None:
            counts.skipped[f"track_type_{tr.get('type') if isinstance(tr, dict) else '?'}"] += 1
            continue
        st = tr.get("state")
        if not isinstance(st, dict):
            raise ScenarioNetError("invalid", f"track {key}: no state dict")
        try:
            pos = _per_step(st["position"], f"track {key}: position", n, 3)
            lwh = [_per_step(st[k], f"track {key}: {k}", n, None) for k in ("length", "width", "height")]
            hd = _per_step(st["heading"], f"track {key}: heading", n, None)
            v = _per_step(st["velocity"], f"track {key}: velocity", n, 2)
            ok = _per_step(st["valid"], f"track {key}: valid", n, None) > 0.5
        except KeyError as e:
            raise ScenarioNetError("invalid", f"track {key}: state lacks {e}") from None
        if typ == ObjectType.VEHICLE and ok.any() and \
                np.median(lwh[1][ok]) > np.median(lwh[0][ok]) + SWAPPED_BOX_MARGIN:
            lwh[0], lwh[1] = lwh[1], lwh[0]  # the box's long side lies along the heading (the direction of travel)
            counts.repaired["vehicle_length_width_swapped"] += 1
        keys.append(key), types.append(typ), xyz.append(pos[keep]), size.append(np.stack(lwh, -1)[keep])
        heading.append(hd[keep]), vel.append(v[keep]), valid.append(ok[keep])
    if sdc_key not in keys:
        raise ScenarioNetError("invalid", f"metadata.sdc_id {sdc_key!r} is not a track of the scene")
    ids = _ids(keys)
    valid_a = np.stack(valid)
    xyz_a = np.where(valid_a[..., None], np.stack(xyz), 0.0)
    tracks = Tracks(
        id=np.array([ids[k] for k in keys], np.int64),
        object_type=np.array(types, np.int8),
        xyz=xyz_a.astype(np.float64),
        size=np.where(valid_a[..., None], np.stack(size), 0.0).astype(np.float32),
        heading=np.where(valid_a, np.stack(heading), 0.0).astype(np.float32),
        velocity=np.where(valid_a[..., None], np.stack(vel), 0.0).astype(np.float32),
        valid=valid_a,
    )
    return tracks, keys.index(sdc_key), keys


def _map(features: dict, counts: DecodeCounts):
    """-> (MapFeatures, {string lane id: int id})."""
    if not isinstance(features, dict):
        raise ScenarioNetError("invalid", "map_features is not a dict")
    ids = _ids(features.keys())
    lanes, lines, edges, stops = [], [], [], []
    polys: dict[str, list] = {k: [] for k in POLYGON_KINDS.values()}
    for key, f in features.items():
        key = str(key)
        typ = str(f.get("type", "")) if isinstance(f, dict) else ""
        fid = ids[key]
        if typ in LANE_TYPES:
            if f.get("polyline") is None:
                counts.skipped["lane_without_polyline"] += 1
                continue
            lanes.append((fid, LANE_TYPES[typ], _points(f["polyline"], f"lane {key}: polyline"), f))
        elif typ in ROAD_LINE_TYPES and f.get("polyline") is not None:
            lines.append((fid, ROAD_LINE_TYPES[typ], _points(f["polyline"], f"road line {key}: polyline")))
        elif typ in ROAD_EDGE_TYPES and (f.get("polyline") is not None or f.get("polygon") is not None):
            if f.get("polyline") is not None:
                pts = _points(f["polyline"], f"road edge {key}: polyline")
            else:
                pts = _points(f["polygon"], f"road edge {key}: polygon")
                pts = np.concatenate([pts, pts[:1]]) if len(pts) else pts  # close the sidewalk outline
            edges.append((fid, ROAD_EDGE_TYPES[typ], pts))
        elif typ in POLYGON_KINDS and f.get("polygon") is not None:
            polys[POLYGON_KINDS[typ]].append((fid, 0, _points(f["polygon"], f"{typ.lower()} {key}: polygon")))
        elif typ == "STOP_SIGN":
            pos = _arr(f.get("position", (0, 0, 0)), f"stop sign {key}: position").reshape(-1)
            pos = np.concatenate([pos, np.zeros(3)])[:3]
            stops.append((fid, pos, [ids[str(x)] for x in (f.get("lane") or []) if str(x) in ids]))
        else:
            counts.skipped[f"map_type_{typ or '?'}"] += 1

    def polylines(items) -> Polylines:
        offsets = np.zeros(len(items) + 1, np.int64)
        np.cumsum([len(it[2]) for it in items], out=offsets[1:])
        pts = np.concatenate([it[2] for it in items]) if items else np.zeros((0, 3))
        return Polylines(np.array([it[0] for it in items], np.int64), np.array([int(it[1]) for it in items], np.int16),
                         pts.astype(np.float64), offsets)

    base = polylines(lanes)

    def speed_mph(f) -> float:
        if f.get("speed_limit_mph") is not None:
            return float(f["speed_limit_mph"])
        if f.get("speed_limit_kmh") is not None:
            return float(f["speed_limit_kmh"]) / 1.609344
        return 0.0

    def lane_refs(f, name):
        return [ids[str(x)] for x in (f.get(name) or []) if str(x) in ids]

    lane_map = Lanes(
        base.feature_id, base.type, base.points, base.offsets,
        speed_limit_mph=np.array([speed_mph(f) for *_, f in lanes], np.float32),
        interpolating=np.array([bool(f.get("interpolating", False)) for *_, f in lanes], np.bool_),
        entry_lanes=Ragged.from_lists([lane_refs(f, "entry_lanes") for *_, f in lanes]),
        exit_lanes=Ragged.from_lists([lane_refs(f, "exit_lanes") for *_, f in lanes]),
    )
    stop_signs = StopSigns(np.array([s[0] for s in stops], np.int64),
                           np.array([s[1] for s in stops], np.float64).reshape(-1, 3),
                           Ragged.from_lists([s[2] for s in stops]))
    m = MapFeatures(lane_map, polylines(lines), polylines(edges), polylines(polys["crosswalks"]),
                    polylines(polys["speed_bumps"]), polylines(polys["driveways"]), stop_signs)
    return m, ids


def _signal_matrix(dyn: dict, ids: dict[str, int], map_features: MapFeatures, n: int, keep: np.ndarray,
                   counts: DecodeCounts):
    """-> (S,) lane ids, (S, T) int8 states (-1 = no record), (S, 3) stop points."""
    lane_ids, states, stops = [], [], []
    lane_index = {int(f): i for i, f in enumerate(map_features.lanes.feature_id)}
    for key, light in (dyn.items() if isinstance(dyn, dict) else ()):
        if not isinstance(light, dict) or str(light.get("type", "TRAFFIC_LIGHT")) != "TRAFFIC_LIGHT":
            counts.skipped["dynamic_state_not_light"] += 1
            continue
        lane = light.get("lane", key)
        lane = lane[0] if isinstance(lane, (list, tuple, np.ndarray)) and len(lane) else lane
        lane_id = ids.get(str(lane))
        seq = (light.get("state") or {}).get("object_state")
        if lane_id is None or seq is None:
            counts.skipped["light_without_lane_or_states"] += 1
            continue
        row = np.full(n, -1, np.int8)
        for i, name in enumerate(list(seq)[:n]):
            if name is None:
                continue
            state = SIGNAL_STATES.get(str(name))
            if state is None:
                counts.skipped["light_state_unknown"] += 1
                continue
            row[i] = state
        stop = light.get("stop_point")
        if stop is None:  # no stop point: the start of the controlled lane
            li = lane_index.get(lane_id)
            if li is None:
                counts.skipped["light_without_stop_point"] += 1
                continue
            stop = map_features.lanes.polyline(li)[0]
        stop = np.concatenate([_arr(stop, f"light {key}: stop_point").reshape(-1), np.zeros(3)])[:3]
        lane_ids.append(lane_id), states.append(row[keep]), stops.append(stop)
    if not lane_ids:
        return np.zeros(0, np.int64), np.full((0, len(keep)), -1, np.int8), np.zeros((0, 3))
    return np.array(lane_ids, np.int64), np.stack(states), np.array(stops, np.float64)
