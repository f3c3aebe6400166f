"""Hand-built roads, scenes and rollouts for the closed-loop tests (a helper module, not a conftest:
the package's tests import the top-level conftest by that name)."""

from __future__ import annotations

import numpy as np

from flowplan.data.types import Lanes, MapFeatures, Polylines, Ragged, Scenario, SignalStates, StopSigns, Tracks
from flowplan.sim.rollout import Rollout


def straight_road(length: float = 400.0, speed_mph: float = 30.0) -> MapFeatures:
    """One lane along +x at y = 0 (two features, 1 -> 2, each half the road), edges at +-3.5 m."""
    half = length / 2
    xa, xb = np.arange(-50.0, half, 1.0), np.arange(half, length, 1.0)
    pts = np.concatenate([np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1) for x in (xa, xb)])
    lanes = Lanes(np.array([1, 2], np.int64), np.array([2, 2], np.int16), pts,
                  np.array([0, len(xa), len(xa) + len(xb)], np.int64),
                  speed_limit_mph=np.full(2, speed_mph, np.float32), interpolating=np.zeros(2, bool),
                  entry_lanes=Ragged.from_lists([[], [1]]), exit_lanes=Ragged.from_lists([[2], []]))
    xs = np.arange(-50.0, length, 1.0)
    edges = Polylines(np.array([10, 11], np.int64), np.ones(2, np.int16),
                      np.concatenate([np.stack([xs, np.full_like(xs, y), np.zeros_like(xs)], 1) for y in (-3.5, 3.5)]),
                      np.array([0, len(xs), 2 * len(xs)], np.int64))
    e = Polylines.empty()
    return MapFeatures(lanes, e, edges, e, e, e, StopSigns.empty())


def road_scene(agents=(), ego_speed: float = 8.0, steps: int = 91, seed_id: str = "road") -> Scenario:
    """The ego on the straight road at x = 0 (now = step 10) at ``ego_speed``; ``agents``:
    (x at step 10, y, speed, object type) driving along +x at constant speed."""
    t = (np.arange(steps) - 10) * 0.1
    rows = [(0.0, 0.0, ego_speed, 1)] + list(agents)
    a = len(rows)
    xyz = np.zeros((a, steps, 3))
    vel = np.zeros((a, steps, 2), np.float32)
    for i, (x0, y0, v, _) in enumerate(rows):
        xyz[i, :, 0] = x0 + v * t
        xyz[i, :, 1] = y0
        vel[i, :, 0] = v
    size = np.broadcast_to(np.array([4.6, 1.9, 1.6], np.float32), (a, steps, 3)).copy()
    tracks = Tracks(np.arange(1, a + 1, dtype=np.int64), np.array([r[3] for r in rows], np.int8), xyz, size,
                    np.zeros((a, steps), np.float32), vel, np.ones((a, steps), bool))
    return Scenario(scenario_id=seed_id, timestamps=np.round(np.arange(steps) * 0.1, 6), current_time_index=10,
                    tracks=tracks, map=straight_road(), signals=SignalStates.empty(), sdc_index=0,
                    tracks_to_predict=np.zeros(0, np.int64), tracks_to_predict_difficulty=np.zeros(0, np.int8),
                    objects_of_interest=np.zeros(0, np.int64))


def make_rollout(ego_x, ego_y=None, *, speed=None, agents=(), expert_x=None, limit: float = 15.0,
                 size=(4.6, 1.9)) -> Rollout:
    """A rollout on the straight road (lane points along y = 0 every 1 m, tangent +x, the given
    speed limit in m/s). ``ego_x`` (T,) positions along x; ``agents``: dicts with x (T,), y,
    vx (T,) or a constant, type. The expert drives ``expert_x`` (default: the ego's path)."""
    ego_x = np.asarray(ego_x, np.float64)
    t = len(ego_x)
    ego_y = np.zeros(t) if ego_y is None else np.broadcast_to(np.asarray(ego_y, np.float64), (t,)).copy()
    xy = np.stack([ego_x, ego_y], 1)
    if speed is None:
        speed = np.abs(np.gradient(ego_x) / 0.1) if t > 1 else np.zeros(t)
    heading = np.zeros(t)
    a = len(agents)
    ag_xy = np.zeros((a, t, 2))
    ag_v = np.zeros((a, t, 2), np.float32)
    for i, ag in enumerate(agents):
        ag_xy[i, :, 0] = ag["x"]
        ag_xy[i, :, 1] = ag.get("y", 0.0)
        ag_v[i, :, 0] = ag.get("vx", np.gradient(np.broadcast_to(ag["x"], (t,)).astype(float)) / 0.1)
    lane_x = np.arange(-100.0, 600.0, 1.0)
    ex = ego_x if expert_x is None else np.asarray(expert_x, np.float64)
    return Rollout(
        ego_xy=xy, ego_heading=heading, ego_speed=np.asarray(speed, np.float64), ego_accel=np.zeros(t),
        ego_kappa=np.zeros(t), ego_size=np.array(size, np.float64),
        agent_id=np.arange(a, dtype=np.int64), agent_type=np.array([ag.get("type", 1) for ag in agents], np.int8),
        agent_xy=ag_xy, agent_heading=np.zeros((a, t), np.float32), agent_velocity=ag_v,
        agent_size=np.tile(np.array([4.6, 1.9], np.float32), (a, 1)), agent_valid=np.ones((a, t), bool),
        expert_xy=np.stack([ex, np.zeros(t)], 1), expert_valid=np.ones(t, bool),
        route_xy=np.stack([lane_x, np.zeros_like(lane_x)], 1),
        lane_xy=np.stack([lane_x, np.zeros_like(lane_x)], 1), lane_tangent=np.tile([1.0, 0.0], (len(lane_x), 1)),
        lane_speed_limit=np.full(len(lane_x), limit, np.float32),
        plan_xy=np.zeros((t - 1, 80, 2)), plan_valid=np.zeros(t - 1, bool), pred_xy=np.zeros((t - 1, 5, 80, 2)),
        pred_valid=np.zeros((t - 1, 5), bool), nfe=np.zeros(t - 1, np.int32), latency_ms=np.full(t - 1, 10.0),
        meta={"scenario": "hand-made", "method": "test", "status": "ok"})
