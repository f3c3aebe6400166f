"""Scenario -> Sample: the model's inputs and targets (docs/design.md section 2).

Everything is in the **ego frame** at the current step: origin at the ego's
box centre, x along its heading, SI units. Coordinates are transformed in
float64 and only then cast to float32 (WOMD coordinates reach 1e4 m).

Time: history = scenario indices ``cur - Th + 1 .. cur`` (Th = 10: indices
1..10 in WOMD, 10 = current); future = ``cur + 1 .. cur + Tf`` (Tf = 80).

A :class:`Sample` stores only what cannot be derived cheaply: map points as
(x, y) with a per-polyline type and signal state; directions, previous points
and one-hot encodings are computed when batching (``flowplan.data.dataset``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from flowplan.core.constants import AGENT_RADIUS, DT, FUTURE, HISTORY, NUM_AGENTS
from flowplan.core.geometry import wrap_angle
from flowplan.data.lanes import LaneIndex, Polyline, route_along
from flowplan.data.types import ObjectType, Scenario, SignalState


class State(IntEnum):
    """Channels of a trajectory state (the paper's n = 4)."""

    X = 0
    Y = 1
    VX = 2
    VY = 3


class AgentChannel(IntEnum):
    """Channels of a context-agent history step (``Sample.ctx_history``)."""

    X = 0
    Y = 1
    VX = 2
    VY = 3
    COS_H = 4
    SIN_H = 5
    LENGTH = 6
    WIDTH = 7


class GoalChannel(IntEnum):
    """Channels of the goal pose ``Sample.goal``."""

    X = 0
    Y = 1
    COS_H = 2
    SIN_H = 3
    VX = 4
    VY = 5


class MapType(IntEnum):
    """Polyline categories fed to the map encoder (one-hot / embedding)."""

    LANE_UNDEFINED = 0
    LANE_FREEWAY = 1
    LANE_SURFACE = 2
    LANE_BIKE = 3
    LINE_UNKNOWN = 4
    LINE_BROKEN_WHITE = 5
    LINE_SOLID_WHITE = 6
    LINE_DOUBLE_WHITE = 7
    LINE_BROKEN_YELLOW = 8
    LINE_BROKEN_DOUBLE_YELLOW = 9
    LINE_SOLID_YELLOW = 10
    LINE_DOUBLE_YELLOW = 11
    LINE_PASSING_DOUBLE_YELLOW = 12
    EDGE_BOUNDARY = 13
    EDGE_MEDIAN = 14
    CROSSWALK = 15
    STOP_SIGN = 16
    SPEED_BUMP = 17
    DRIVEWAY = 18


class LightState(IntEnum):
    """Traffic-light state of a lane polyline at the current step, grouped."""

    NONE = 0  # no signal known for this lane (or not a lane)
    STOP = 1
    CAUTION = 2
    GO = 3


_LIGHT_OF_SIGNAL = np.zeros(len(SignalState), np.int8)
for _s, _l in {SignalState.ARROW_STOP: LightState.STOP, SignalState.STOP: LightState.STOP,
               SignalState.FLASHING_STOP: LightState.STOP, SignalState.ARROW_CAUTION: LightState.CAUTION,
               SignalState.CAUTION: LightState.CAUTION, SignalState.FLASHING_CAUTION: LightState.CAUTION,
               SignalState.ARROW_GO: LightState.GO, SignalState.GO: LightState.GO}.items():
    _LIGHT_OF_SIGNAL[_s] = _l


#: the layout of a cache's samples (its ``meta.json`` "format"); /2: samples hold the route
CACHE_FORMAT = "flowplan-cache/2"

#: metres (ego frame) or m/s: a larger value in a sample is a data error, and the sample is skipped
MAX_ABS_STATE = 5000.0


@dataclass(frozen=True)
class FeatureConfig:
    """Sizes of a Sample; presets in :data:`FEATURE_PRESETS`."""

    history: int = HISTORY  # Th
    future: int = FUTURE  # Tf
    num_agents: int = NUM_AGENTS  # N_o predicted agents
    agent_radius: float = AGENT_RADIUS  # R_o, metres, at the current step (inclusive)
    num_context: int = 64  # N_ctx context agents (ego first)
    num_polylines: int = 256  # N_m
    points_per_polyline: int = 20  # L
    split_gap: float = 1.0  # split polylines where points are further apart than this
    route_points: int = 64  # R points of the route ahead of the ego ...
    route_spacing: float = 2.5  # ... this many metres apart (64 x 2.5 m: 8 s at 20 m/s)


FEATURE_PRESETS = {
    "cpu-small": FeatureConfig(),
    "paper": FeatureConfig(num_context=128, num_polylines=768),
}


@dataclass(frozen=True)
class Sample:
    """One training/eval sample. Shapes use Th, Tf, N_o (A), N_ctx (C), N_m (M), L (P).

    ego_history (Th, 4) float32 :class:`State`, ego_history_valid (Th,) bool;
    ego_future (Tf, 4), ego_future_valid (Tf,) (all True in training samples:
    incomplete futures are skipped; online samples, planned towards a given
    goal, hold what is recorded, often nothing).
    agents_history (A, Th, 4), agents_history_valid (A, Th); agents_future
    (A, Tf, 4), agents_future_valid (A, Tf); agents_valid (A,) slot filled;
    agents_type (A,) int8 :class:`ObjectType`; agents_ctx_index (A,) int16
    index of each predicted agent among the context agents (-1: empty slot).
    ctx_history (C, Th, 8) float32 :class:`AgentChannel`, ctx_history_valid
    (C, Th); ctx_future (C, Tf, 4), ctx_future_valid (C, Tf) (targets of the
    dense auxiliary head); ctx_type (C,) int8; ctx_valid (C,) (row 0 = ego).
    map_points (M, P, 2) float32 x, y; map_points_valid (M, P); map_type
    (M,) int8 :class:`MapType`; map_light (M,) int8 :class:`LightState`;
    map_valid (M,).
    goal (6,) float32 :class:`GoalChannel`: the ego's state at the last future step.
    route (R, 2) float32 x, y: the route's centre line ahead of the ego, from the ego's projection
    onto it, ``route_spacing`` metres apart; route_valid (R,) a prefix (the route can end; all
    False where a scene has no route: no lane near the ego). In training the route is the lane
    sequence the logged future drives along (:func:`~flowplan.data.lanes.route_along`); online the
    simulator's or the user's.
    origin (3,) float64 world x, y, heading of the ego frame.
    map_ids (M,) int64, not stored: each map slot's chunk of the map's :class:`StaticMap`
    (-1: empty slot), what an online planner keys its per-polyline cache on; None for samples
    read back from a cache.
    """

    scenario_id: str
    ego_track: int
    interactive: bool
    ego_history: np.ndarray
    ego_history_valid: np.ndarray
    ego_future: np.ndarray
    ego_future_valid: np.ndarray
    agents_history: np.ndarray
    agents_history_valid: np.ndarray
    agents_future: np.ndarray
    agents_future_valid: np.ndarray
    agents_valid: np.ndarray
    agents_type: np.ndarray
    agents_ctx_index: np.ndarray
    ctx_history: np.ndarray
    ctx_history_valid: np.ndarray
    ctx_future: np.ndarray
    ctx_future_valid: np.ndarray
    ctx_type: np.ndarray
    ctx_valid: np.ndarray
    map_points: np.ndarray
    map_points_valid: np.ndarray
    map_type: np.ndarray
    map_light: np.ndarray
    map_valid: np.ndarray
    goal: np.ndarray
    route: np.ndarray
    route_valid: np.ndarray
    origin: np.ndarray
    map_ids: np.ndarray | None = None

    #: names of the array fields, in storage order
    @staticmethod
    def array_fields() -> list[str]:
        return [f for f in Sample.__dataclass_fields__ if f not in ("scenario_id", "ego_track", "interactive", "map_ids")]

    def arrays(self) -> dict[str, np.ndarray]:
        """{array field: its array}: one item of :func:`flowplan.data.dataset.collate`."""
        return {k: getattr(self, k) for k in Sample.array_fields()}


def sample_spec(cfg: FeatureConfig) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """{array field: (shape, dtype)} of a :class:`Sample` under ``cfg``."""
    th, tf, a, c = cfg.history, cfg.future, cfg.num_agents, cfg.num_context
    m, p = cfg.num_polylines, cfg.points_per_polyline
    f32, b, i8 = np.dtype(np.float32), np.dtype(bool), np.dtype(np.int8)
    return {
        "ego_history": ((th, 4), f32), "ego_history_valid": ((th,), b),
        "ego_future": ((tf, 4), f32), "ego_future_valid": ((tf,), b),
        "agents_history": ((a, th, 4), f32), "agents_history_valid": ((a, th), b),
        "agents_future": ((a, tf, 4), f32), "agents_future_valid": ((a, tf), b),
        "agents_valid": ((a,), b), "agents_type": ((a,), i8), "agents_ctx_index": ((a,), np.dtype(np.int16)),
        "ctx_history": ((c, th, len(AgentChannel)), f32), "ctx_history_valid": ((c, th), b),
        "ctx_future": ((c, tf, 4), f32), "ctx_future_valid": ((c, tf), b),
        "ctx_type": ((c,), i8), "ctx_valid": ((c,), b),
        "map_points": ((m, p, 2), f32), "map_points_valid": ((m, p), b),
        "map_type": ((m,), i8), "map_light": ((m,), i8), "map_valid": ((m,), b),
        "goal": ((len(GoalChannel),), f32), "route": ((cfg.route_points, 2), f32),
        "route_valid": ((cfg.route_points,), b), "origin": ((3,), np.dtype(np.float64)),
    }


@dataclass
class SkipCounter:
    """Samples not produced, by reason."""

    counts: Counter = field(default_factory=Counter)

    def add(self, reason: str) -> None:
        self.counts[reason] += 1


def context_constant_velocity(sample: Sample, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The context objects a sample observes now, the ego and boxes without a size left out:
    their rows of ``ctx_history`` (M,) and their states (M, steps, 4) (:class:`State`, ego frame)
    at constant velocity from the last history step, at t = dt .. steps dt (the agents' reference)."""
    now = sample.ctx_history[:, -1].astype(np.float64)
    ok = (np.asarray(sample.ctx_valid, bool) & np.asarray(sample.ctx_history_valid[:, -1], bool)
          & (now[:, [AgentChannel.LENGTH, AgentChannel.WIDTH]] > 0).all(-1))
    ok[0] = False
    rows = np.flatnonzero(ok)
    xy = now[rows, None, :2] + now[rows, None, 2:4] * (np.arange(1, steps + 1)[:, None] * DT)
    return rows, np.concatenate([xy, np.broadcast_to(now[rows, None, 2:4], xy.shape)], -1)


# ------------------------------------------------------------------ frames


def to_ego_frame(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """World (..., 2) positions -> ego frame, in float64. origin = (x, y, heading)."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    d = np.asarray(xy, np.float64) - origin[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def rotate_to_ego(v: np.ndarray, heading: float) -> np.ndarray:
    """World (..., 2) vectors (velocities) -> ego frame."""
    c, s = np.cos(heading), np.sin(heading)
    v = np.asarray(v, np.float64)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def from_ego_frame(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Ego-frame (..., 2) positions -> world, float64 (exact inverse of :func:`to_ego_frame`)."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    p = np.asarray(xy, np.float64)
    return np.stack([c * p[..., 0] - s * p[..., 1], s * p[..., 0] + c * p[..., 1]], axis=-1) + origin[:2]




# ------------------------------------------------------------------ agents


def select_agents(scenario: Scenario, ego: int, cur: int, k: int, radius: float) -> np.ndarray:
    """Indices of the up-to-``k`` agents nearest the ego at step ``cur`` within ``radius``
    (inclusive), valid at ``cur``; never chosen by future positions."""
    tr = scenario.tracks
    ok = tr.valid[:, cur].copy()
    ok[ego] = False
    d = np.linalg.norm(tr.xyz[:, cur, :2] - tr.xyz[ego, cur, :2], axis=1)
    idx = np.nonzero(ok & (d <= radius))[0]
    return idx[np.argsort(d[idx], kind="stable")][:k]


def _states(scenario: Scenario, idx: np.ndarray, steps: np.ndarray, origin: np.ndarray):
    """(len(idx), len(steps), 4) float32 ego-frame states and (.., ..) validity."""
    tr = scenario.tracks
    inside = (steps >= 0) & (steps < scenario.num_steps)
    if not inside.any():  # e.g. the future of an observed scene (online planning): nothing recorded
        return np.zeros((len(idx), len(steps), 4), np.float32), np.zeros((len(idx), len(steps)), bool)
    st = np.clip(steps, 0, scenario.num_steps - 1)
    xy = to_ego_frame(tr.xyz[idx][:, st, :2], origin)
    v = rotate_to_ego(tr.velocity[idx][:, st], origin[2])
    valid = tr.valid[idx][:, st] & inside[None]
    out = np.concatenate([xy, v], axis=-1)
    out[~valid] = 0.0
    return out.astype(np.float32), valid


# --------------------------------------------------------------------- map


def _map_arrays(scenario: Scenario):
    """All polylines concatenated: points (P, 2) world, feature (P,) polyline
    number, per-polyline MapType and lane id (-1 for non-lanes)."""
    m = scenario.map
    pts, feat, types, lane_ids = [], [], [], []
    n = 0

    def add(poly, type_of, lane=False, closed=False):
        nonlocal n
        for i in range(len(poly)):
            p = poly.polyline(i)[:, :2]
            if len(p) == 0:
                continue
            if closed and len(p) > 2:
                p = np.concatenate([p, p[:1]])
            pts.append(p)
            feat.append(np.full(len(p), n, np.int64))
            types.append(type_of(int(poly.type[i])))
            lane_ids.append(int(poly.feature_id[i]) if lane else -1)
            n += 1

    add(m.lanes, lambda t: MapType.LANE_UNDEFINED + t if 0 <= t <= 3 else MapType.LANE_UNDEFINED, lane=True)
    add(m.road_lines, lambda t: MapType.LINE_UNKNOWN + t if 0 <= t <= 8 else MapType.LINE_UNKNOWN)
    add(m.road_edges, lambda t: MapType.EDGE_MEDIAN if t == 2 else MapType.EDGE_BOUNDARY)
    add(m.crosswalks, lambda t: MapType.CROSSWALK, closed=True)
    add(m.speed_bumps, lambda t: MapType.SPEED_BUMP, closed=True)
    add(m.driveways, lambda t: MapType.DRIVEWAY, closed=True)
    if len(m.stop_signs):
        pts.append(m.stop_signs.position[:, :2])
        feat.append(np.arange(n, n + len(m.stop_signs), dtype=np.int64))
        types += [MapType.STOP_SIGN] * len(m.stop_signs)
        lane_ids += [-1] * len(m.stop_signs)
        n += len(m.stop_signs)
    if n == 0:
        return np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int8), np.zeros(0, np.int64)
    return (np.concatenate(pts), np.concatenate(feat), np.array(types, np.int8), np.array(lane_ids, np.int64))


def split_and_chunk(points: np.ndarray, feature: np.ndarray, gap: float, length: int):
    """Split polylines at gaps > ``gap`` and cut them into chunks of <= ``length`` points.

    points (P, 2) in order, feature (P,) polyline number (non-decreasing runs).
    Returns (chunk (P,) chunk number per point, position (P,) index within
    its chunk, chunk_feature (C,) the polyline each chunk came from).
    """
    p = len(points)
    if p == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    brk = np.ones(p, bool)
    if p > 1:
        step = np.linalg.norm(np.diff(points, axis=0), axis=1)
        brk[1:] = (feature[1:] != feature[:-1]) | (step > gap)
    run = np.cumsum(brk) - 1
    run_start = np.nonzero(brk)[0]
    pos_in_run = np.arange(p) - run_start[run]
    new_chunk = brk | (pos_in_run % length == 0)
    chunk = np.cumsum(new_chunk) - 1
    chunk_start = np.nonzero(new_chunk)[0]
    position = np.arange(p) - chunk_start[chunk]
    return chunk, position, feature[chunk_start]


@dataclass(frozen=True)
class StaticMap:
    """The part of :func:`map_polylines` that depends on the map alone, not on the ego: every
    polyline concatenated (world frame), split at gaps and cut into chunks. Computed once per
    map and reused across the ticks of a drive (:class:`MapCache`); the features are then the
    same, bit for bit, as without it (the split is frame-invariant and done in the world frame
    either way).

    world (P, 2) float64, types (F,) int8 :class:`MapType` per polyline, lane_ids (F,) int64
    (-1: not a lane), chunk (P,) / position (P,) chunk number and index within it per point,
    chunk_feature (C,) polyline of each chunk, starts (C,) first point of each chunk,
    box (C, 4) each chunk's bounding box (x min, y min, x max, y max; world frame).
    """

    world: np.ndarray
    types: np.ndarray
    lane_ids: np.ndarray
    chunk: np.ndarray
    position: np.ndarray
    chunk_feature: np.ndarray
    starts: np.ndarray
    box: np.ndarray

    @staticmethod
    def of(scenario: Scenario, cfg: FeatureConfig) -> "StaticMap":
        world, feat, types, lane_ids = _map_arrays(scenario)
        chunk, position, chunk_feat = split_and_chunk(world, feat, cfg.split_gap, cfg.points_per_polyline)
        starts = np.nonzero(np.r_[True, chunk[1:] != chunk[:-1]])[0] if len(chunk) else np.zeros(0, np.int64)
        box = (np.concatenate([np.minimum.reduceat(world, starts), np.maximum.reduceat(world, starts)], 1)
               if len(starts) else np.zeros((0, 4)))
        return StaticMap(world, types, lane_ids, chunk, position, chunk_feat, starts, box)

    def candidates(self, origin: np.ndarray, k: int) -> np.ndarray | None:
        """Indices (ascending) of the points of every chunk that can be among the ``k`` nearest the
        ego at ``origin`` (by nearest point), or None when there are at most ``k`` chunks. A chunk is
        left out only if the distance to its bounding box exceeds the k-th smallest distance of
        the chunks' first points (an upper bound of the k-th nearest chunk's distance), by more
        than float rounding -- so the chunks a full search would keep, and their order, are kept
        exactly; a large map then costs its neighbourhood, not its size."""
        n = len(self.starts)
        if n <= k:
            return None
        d0 = np.linalg.norm(to_ego_frame(self.world[self.starts], origin), axis=1)
        bound = np.partition(d0, k - 1)[k - 1]
        ox, oy = origin[0], origin[1]
        dx = np.maximum(np.maximum(self.box[:, 0] - ox, ox - self.box[:, 2]), 0.0)
        dy = np.maximum(np.maximum(self.box[:, 1] - oy, oy - self.box[:, 3]), 0.0)
        near = np.nonzero(np.sqrt(dx * dx + dy * dy) <= bound * (1 + 1e-9) + 1e-6)[0]
        counts = np.diff(np.r_[self.starts, len(self.world)])[near]
        # the points of the near chunks (contiguous runs): O(their points), not O(the map's)
        return np.repeat(self.starts[near] - np.cumsum(np.r_[0, counts[:-1]]), counts) + np.arange(counts.sum())


class MapCache:
    """:class:`StaticMap` per map object, for the few maps a planner sees in a row (a closed-loop
    drive observes one map at every tick). Holds the maps it has seen (so an id is never reused
    for another map while cached); least recently used out first."""

    def __init__(self, size: int = 4):
        self.size = size
        self._entries: dict[int, tuple[object, tuple, StaticMap]] = {}
        self.hits = self.misses = 0

    def get(self, scenario: Scenario, cfg: FeatureConfig) -> StaticMap:
        key = id(scenario.map)
        spec = (cfg.split_gap, cfg.points_per_polyline)
        hit = self._entries.pop(key, None)
        if hit is not None and hit[0] is scenario.map and hit[1] == spec:
            self.hits += 1
        else:
            self.misses += 1
            hit = (scenario.map, spec, StaticMap.of(scenario, cfg))
        self._entries[key] = hit  # most recent last
        while len(self._entries) > self.size:
            self._entries.pop(next(iter(self._entries)))
        return hit[2]


def map_polylines(scenario: Scenario, origin: np.ndarray, cfg: FeatureConfig, static: StaticMap | None = None,
                  with_ids: bool = False):
    """(M, L, 2) points, (M, L) valid, (M,) type, (M,) light, (M,) valid: the
    N_m chunks nearest the ego (by their nearest point). ``static``: the map's
    :class:`StaticMap`, if already computed. ``with_ids``: and (M,) int64 each slot's chunk
    index in the :class:`StaticMap` (-1: empty slot)."""
    m_, l_ = cfg.num_polylines, cfg.points_per_polyline
    pts = np.zeros((m_, l_, 2), np.float32)
    pvalid = np.zeros((m_, l_), bool)
    mtype = np.zeros(m_, np.int8)
    light = np.zeros(m_, np.int8)
    mvalid = np.zeros(m_, bool)
    ids_out = np.full(m_, -1, np.int64)
    st = static if static is not None else StaticMap.of(scenario, cfg)
    if len(st.world) == 0:
        return (pts, pvalid, mtype, light, mvalid) + ((ids_out,) if with_ids else ())
    types, lane_ids, chunk_feat = st.types, st.lane_ids, st.chunk_feature
    near = st.candidates(origin, m_)  # None: every chunk is a candidate
    if near is None:
        world, chunk, position, starts = st.world, st.chunk, st.position, st.starts
    else:
        world, chunk, position = st.world[near], st.chunk[near], st.position[near]
        starts = np.nonzero(np.r_[True, chunk[1:] != chunk[:-1]])[0]
    ids = chunk[starts]  # the candidate chunks, in map order
    local = to_ego_frame(world, origin)
    lx, ly = local[:, 0], local[:, 1]
    dist = np.sqrt(lx * lx + ly * ly)  # np.linalg.norm(local, axis=1), bit for bit, without its overhead
    chunk_dist = np.minimum.reduceat(dist, starts)
    keep = ids[np.argsort(chunk_dist, kind="stable")[:m_]]  # stable: ties keep map order, as a full search
    slot = np.full(len(chunk_feat), -1, np.int64)
    slot[keep] = np.arange(len(keep))
    row = slot[chunk]
    sel = np.flatnonzero(row >= 0)
    where = (row[sel], position[sel])
    pts[where] = local[sel]
    pvalid[where] = True
    mtype[: len(keep)] = types[chunk_feat[keep]]
    mvalid[: len(keep)] = True
    # lane signal state at the current step
    sig = scenario.signals
    now = sig.step == scenario.current_time_index
    if now.any():
        lid = lane_ids[chunk_feat[keep]]
        table = dict(zip(sig.lane_id[now].tolist(), sig.state[now].tolist()))
        light[: len(keep)] = [_LIGHT_OF_SIGNAL[table[x]] if x in table else 0 for x in lid.tolist()]
    ids_out[: len(keep)] = keep
    return (pts, pvalid, mtype, light, mvalid) + ((ids_out,) if with_ids else ())


# ------------------------------------------------------------------- route


#: metres a route is continued straight back before its first point (:func:`route_ahead`)
ROUTE_BACK = 10.0


def route_ahead(route: np.ndarray | Polyline | None, origin: np.ndarray, cfg: FeatureConfig):
    """((R, 2) float32 ego-frame points, (R,) valid) of a world-frame route centre line (a
    :class:`~flowplan.data.lanes.Polyline` or (N, 2) points): from the ego's projection onto it
    forward, ``cfg.route_spacing`` metres apart, valid up to the route's end. All invalid for no
    route (or a route of fewer than two points)."""
    r = cfg.route_points
    pts, valid = np.zeros((r, 2), np.float32), np.zeros(r, bool)
    if route is None:
        return pts, valid
    line = route if isinstance(route, Polyline) else Polyline.of(route)
    if len(line.xy) < 2:
        return pts, valid
    # a route found from the ego's nearest lane point can start a little ahead of the ego: continue
    # it straight back, so the ego projects onto it rather than onto its first point
    back = line.xy[0] - (line.xy[1] - line.xy[0]) / max(float(np.linalg.norm(line.xy[1] - line.xy[0])), 1e-9) * ROUTE_BACK
    line = Polyline(np.concatenate([back[None], line.xy]), np.r_[0.0, line.s + ROUTE_BACK])
    s0, _ = line.project(origin[None, :2])
    s = float(s0[0]) + np.arange(r) * cfg.route_spacing
    valid[:] = s <= line.length + 1e-6
    xy, _ = line.at(s)
    pts[valid] = to_ego_frame(xy[valid], origin)
    return pts, valid


def logged_route(scenario: Scenario, ego: int, cfg: FeatureConfig, lanes: LaneIndex | None = None) -> Polyline | None:
    """The training route: the lanes the ego's logged path from now to the end of its future
    drives along (:func:`~flowplan.data.lanes.route_along`, the route finder the simulators use),
    or None where the scene has no lane near the ego."""
    tr, cur = scenario.tracks, scenario.current_time_index
    steps = np.arange(cur, min(cur + cfg.future + 1, scenario.num_steps))
    steps = steps[tr.valid[ego, steps]]
    lanes = lanes if lanes is not None else LaneIndex(scenario.map)
    if lanes.empty or len(steps) == 0:
        return None
    return route_along(lanes, tr.xyz[ego, steps, :2], tr.heading[ego, steps])


# ----------------------------------------------------------------- samples


def ego_candidates(scenario: Scenario, mode: str) -> list[int]:
    """Track indices used as ego: ``sdc`` or every vehicle in tracks_to_predict (+ the SDC)."""
    if mode == "sdc":
        return [scenario.sdc_index]
    if mode == "tracks_to_predict":
        ttp = [int(i) for i in scenario.tracks_to_predict
               if scenario.tracks.object_type[i] == ObjectType.VEHICLE]
        return sorted(set([scenario.sdc_index] + ttp))
    raise ValueError(f"unknown ego mode {mode!r} (sdc | tracks_to_predict)")


def make_sample(scenario: Scenario, ego: int, cfg: FeatureConfig, skips: SkipCounter | None = None, *,
                goal: np.ndarray | None = None, map_cache: MapCache | None = None,
                future: bool = True, route: np.ndarray | Polyline | None = None,
                lanes: LaneIndex | None = None) -> Sample | None:
    """The sample for ``ego`` (a track index) at the scenario's current step, or None (reason
    counted in ``skips``). The one feature function of training, evaluation and driving.

    ``goal`` None (training, open-loop evaluation): the goal is the ego's logged state at the
    last future step, and the ego's whole future must be recorded. ``goal`` given (online
    planning, closed loop): a world-frame pose (x, y, heading, vx, vy); no future is needed,
    and the future arrays hold whatever the scenario records (their masks say what).
    ``map_cache``: reuse the map's ego-independent part across calls (same result).
    ``future=False`` (with a ``goal``): leave the future arrays empty (all invalid) -- a planner
    reads none of them, and the futures of the 64 context agents were a third of a tick's features.
    ``route``: the world-frame route centre line (online: the simulator's or the user's); None
    with ``goal`` None: the logged route (:func:`logged_route`, on ``lanes`` if given); None with
    a goal: no route (the sample's route is all invalid)."""
    if not future and goal is None:
        raise ValueError("make_sample(future=False) needs a goal: without one the goal is read from the future")
    tr = scenario.tracks
    cur = scenario.current_time_index
    skips = skips if skips is not None else SkipCounter()
    if not tr.valid[ego, cur]:
        skips.add("ego_invalid_now")
        return None
    fut = np.arange(cur + 1, cur + 1 + cfg.future)
    if goal is None:
        if fut[-1] >= scenario.num_steps:
            skips.add("scenario_too_short")
            return None
        if not tr.valid[ego, fut].all():
            skips.add("ego_future_incomplete")
            return None
    hist = np.arange(cur - cfg.history + 1, cur + 1)
    origin = np.array([tr.xyz[ego, cur, 0], tr.xyz[ego, cur, 1], float(tr.heading[ego, cur])], np.float64)

    ego_h, ego_hv = _states(scenario, np.array([ego]), hist, origin)
    ego_f, ego_fv = (_states(scenario, np.array([ego]), fut, origin) if future else
                     (np.zeros((1, cfg.future, 4), np.float32), np.zeros((1, cfg.future), bool)))

    a = cfg.num_agents
    sel = select_agents(scenario, ego, cur, a, cfg.agent_radius)
    ag_h = np.zeros((a, cfg.history, 4), np.float32)
    ag_hv = np.zeros((a, cfg.history), bool)
    ag_f = np.zeros((a, cfg.future, 4), np.float32)
    ag_fv = np.zeros((a, cfg.future), bool)
    ag_valid = np.zeros(a, bool)
    ag_type = np.zeros(a, np.int8)
    if len(sel):
        ag_h[: len(sel)], ag_hv[: len(sel)] = _states(scenario, sel, hist, origin)
        if future:
            ag_f[: len(sel)], ag_fv[: len(sel)] = _states(scenario, sel, fut, origin)
        ag_valid[: len(sel)] = True
        ag_type[: len(sel)] = tr.object_type[sel]

    # context agents: the ego first, then the nearest valid at the current step
    c = cfg.num_context
    d = np.linalg.norm(tr.xyz[:, cur, :2] - tr.xyz[ego, cur, :2], axis=1)
    others = np.nonzero(tr.valid[:, cur] & (np.arange(tr.num_agents) != ego))[0]
    others = others[np.argsort(d[others], kind="stable")][: c - 1]
    ctx = np.concatenate([[ego], others]).astype(np.int64)
    n = len(ctx)
    ctx_h = np.zeros((c, cfg.history, len(AgentChannel)), np.float32)
    ctx_hv = np.zeros((c, cfg.history), bool)
    ctx_f = np.zeros((c, cfg.future, 4), np.float32)
    ctx_fv = np.zeros((c, cfg.future), bool)
    states, valid = _states(scenario, ctx, hist, origin)
    rel_h = wrap_angle(tr.heading[ctx][:, hist].astype(np.float64) - origin[2])
    ctx_h[:n, :, :4] = states
    ctx_h[:n, :, AgentChannel.COS_H] = np.where(valid, np.cos(rel_h), 0)
    ctx_h[:n, :, AgentChannel.SIN_H] = np.where(valid, np.sin(rel_h), 0)
    ctx_h[:n, :, AgentChannel.LENGTH] = np.where(valid, tr.size[ctx][:, hist, 0], 0)
    ctx_h[:n, :, AgentChannel.WIDTH] = np.where(valid, tr.size[ctx][:, hist, 1], 0)
    ctx_hv[:n] = valid
    if future:
        ctx_f[:n], ctx_fv[:n] = _states(scenario, ctx, fut, origin)
    ctx_type = np.zeros(c, np.int8)
    ctx_type[:n] = tr.object_type[ctx]
    ctx_valid = np.zeros(c, bool)
    ctx_valid[:n] = True
    pos = {int(t): i for i, t in enumerate(ctx)}
    ag_ctx = np.full(a, -1, np.int16)
    ag_ctx[: len(sel)] = [pos.get(int(t), -1) for t in sel]

    # a finite but absurd state (e.g. a simulator's "invalid" sentinel) would dominate every loss
    for arr in (ego_h, ego_f, ctx_h[..., :4], ctx_f):
        if np.abs(arr).max(initial=0.0) > MAX_ABS_STATE:
            skips.add("implausible_state")
            return None
    static = map_cache.get(scenario, cfg) if map_cache is not None else None
    mp, mpv, mt, ml, mv, mids = map_polylines(scenario, origin, cfg, static, with_ids=True)

    goal_given = goal is not None
    if goal is None:
        last = fut[-1]
        g_pos, g_vel, g_head = tr.xyz[ego, last, :2], tr.velocity[ego, last], float(tr.heading[ego, last])
    else:
        goal = np.asarray(goal, np.float64)
        g_pos, g_vel, g_head = goal[:2], goal[3:5], float(goal[2])
    g_xy = to_ego_frame(g_pos, origin)
    g_v = rotate_to_ego(g_vel, origin[2])
    g_h = float(wrap_angle(g_head - origin[2]))
    goal = np.array([g_xy[0], g_xy[1], np.cos(g_h), np.sin(g_h), g_v[0], g_v[1]], np.float32)

    if route is None and not goal_given:
        route = logged_route(scenario, ego, cfg, lanes)
    route_xy, route_valid = route_ahead(route, origin, cfg)

    ooi = set(scenario.objects_of_interest.tolist())
    interactive = int(tr.id[ego]) in ooi  # docs/design.md section 5: objects_of_interest involving the ego
    return Sample(
        scenario_id=scenario.scenario_id, ego_track=int(ego), interactive=interactive,
        ego_history=ego_h[0], ego_history_valid=ego_hv[0], ego_future=ego_f[0], ego_future_valid=ego_fv[0],
        agents_history=ag_h, agents_history_valid=ag_hv, agents_future=ag_f, agents_future_valid=ag_fv,
        agents_valid=ag_valid, agents_type=ag_type, agents_ctx_index=ag_ctx,
        ctx_history=ctx_h, ctx_history_valid=ctx_hv, ctx_future=ctx_f, ctx_future_valid=ctx_fv,
        ctx_type=ctx_type, ctx_valid=ctx_valid,
        map_points=mp, map_points_valid=mpv, map_type=mt, map_light=ml, map_valid=mv,
        goal=goal, route=route_xy, route_valid=route_valid, origin=origin, map_ids=mids,
    )


def make_samples(scenario: Scenario, cfg: FeatureConfig, ego_mode: str = "sdc",
                 skips: SkipCounter | None = None) -> list[Sample]:
    out = []
    lanes = LaneIndex(scenario.map)  # one lane index for every ego's route
    for ego in ego_candidates(scenario, ego_mode):
        s = make_sample(scenario, ego, cfg, skips, lanes=lanes)
        if s is not None:
            out.append(s)
    return out
