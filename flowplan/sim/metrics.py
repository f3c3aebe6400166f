"""Closed-loop metrics of a :class:`~flowplan.sim.rollout.Rollout` (closed_loop.md): the
nuPlan score and its parts, Waymax-style per-step checks, and planner latency.

nuPlan (per rollout): score = no_at_fault_collisions x drivable_area x driving_direction x
making_progress x (5 progress + 5 ttc + 4 speed_limit + 2 comfort) / 16. Where our data
holds less than nuPlan's maps, we say how each part is measured:

- collisions: the first step each object's box overlaps the ego's (objects already
  overlapping at the start are not counted, nor objects that first appear in the log on top
  of the ego: they were not there to be seen). At fault unless the ego stands (<= 0.05 m/s)
  or is hit from behind (the object's centre more than 135 degrees off the ego's heading);
  a hit on a standing object, a front hit (within 45 degrees) and a lateral hit while the
  ego straddles lanes (centre more than 0.6 m off the nearest lane centre line) or is off the
  drivable area are at fault. Per class max(0, 1 - n / (threshold + 1)): threshold 0 for
  vehicles, cyclists and pedestrians, 1 for other objects; the classes multiply.
- drivable area: a corner more than 0.3 m beyond the drivable area at any step scores 0.
  The drivable area is bounded by the map's road edges (Waymax's offroad: the signed
  distance to the nearest edge, the edges oriented by the lanes beside them,
  :class:`~flowplan.data.lanes.RoadEdges`); a corner farther than ``EDGE_REACH`` (10 m) from
  every edge, or in a scene without edges, is drivable within ``LANE_HALF_WIDTH`` (1.8 m)
  across the direction of a nearby lane centre-line point (WOMD lanes carry no width).
  Where no lane point lies within 30 m of the ego (outside a cropped map) the check is not
  made.
- driving direction: the ego's displacement along the nearest lane's direction summed over
  every 1 s window; the worst backward sum < 2 m -> 1, < 6 m -> 0.5, else 0.
- progress: arc length along the expert's lane route, ego vs expert;
  min(1, max(ego, 2) / max(expert, 2)), 0 if the ego went back more than 2 m;
  making progress: that ratio >= 0.2.
- TTC: ego and objects projected at constant velocity in 0.1 s steps over 3 s from every
  step the ego moves; objects behind the ego's rear are not counted; 1 if the TTC stays
  above 0.95 s.
- speed limit: 1 - sum(max(0, v - limit) dt) / (2.23 m/s x duration), floored at 0 (lanes
  without a limit are not checked).
- comfort: :func:`flowplan.eval.metrics.comfort` on the driven path (nuPlan's bounds).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from flowplan.core.constants import DT, STOPPED
from flowplan.core.comfort import comfort
from flowplan.core.geometry import box_corners, boxes_overlap, wrap_angle
from flowplan.data.lanes import LANE_HALF_WIDTH, Polyline
from flowplan.data.types import ObjectType
from flowplan.sim.rollout import Rollout
from flowplan.sim.vehicle import inverse

TTC_BOUND = 0.95  # s
TTC_HORIZON = 3.0  # s
WEIGHTS = {"progress": 5.0, "ttc": 5.0, "speed_limit": 4.0, "comfort": 2.0}
MULTIPLIERS = ("no_at_fault_collisions", "drivable_area", "driving_direction", "making_progress")
#: a corner farther than this from every road edge is judged by the lanes (a map cropped
#: short of its edges, the middle of a wide road)
EDGE_REACH = 10.0  # m
#: Waymax-style thresholds
WRONG_WAY_M = 3.5
MAX_ACCEL = 10.4
MAX_CURVATURE = 0.3


class _Lanes:
    """The rollout's lane points as a k-d tree."""

    def __init__(self, r: Rollout):
        self.xy, self.tangent, self.limit = r.lane_xy, r.lane_tangent, r.lane_speed_limit
        self.end = r.lane_end if r.lane_end is not None else np.zeros(len(self.xy), np.int8)
        self.tree = cKDTree(self.xy) if len(self.xy) else None

    def query(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.asarray(p, np.float64)
        if self.tree is None:
            return np.full(p.shape[:-1], np.inf), np.zeros(p.shape[:-1], np.int64)
        return self.tree.query(p)


def _ego_boxes(r: Rollout) -> np.ndarray:
    return box_corners(r.ego_xy, r.ego_heading, np.full(r.num_steps, r.ego_size[0]), np.full(r.num_steps, r.ego_size[1]))


def _agent_boxes(r: Rollout) -> np.ndarray:
    a, t = r.agent_valid.shape
    length = np.broadcast_to(r.agent_size[:, None, 0], (a, t))
    width = np.broadcast_to(r.agent_size[:, None, 1], (a, t))
    return box_corners(r.agent_xy, r.agent_heading, length, width)


def overlaps(r: Rollout) -> np.ndarray:
    """(A, T) the ego's box overlaps object a's (valid) box at step t."""
    if r.agent_xy.shape[0] == 0:
        return np.zeros((0, r.num_steps), bool)
    ego = _ego_boxes(r)
    ag = _agent_boxes(r)
    near = np.linalg.norm(r.agent_xy - r.ego_xy[None], axis=-1) < 0.5 * (np.hypot(*r.ego_size) +
                                                                         np.hypot(r.agent_size[:, 0], r.agent_size[:, 1]))[:, None] + 0.1
    out = np.zeros(r.agent_valid.shape, bool)
    ai, ti = np.nonzero(near & r.agent_valid)
    if len(ai):
        out[ai, ti] = boxes_overlap(ego[ti], ag[ai, ti])
    return out


def offroad_steps(r: Rollout, margin: float, lanes: _Lanes | None = None) -> np.ndarray:
    """(T,) some ego corner lies more than ``margin`` beyond the drivable area: beyond a road
    edge where one lies within ``EDGE_REACH`` of the corner, else beyond a lane's width (not
    checked where no lane point lies within 30 m of the ego)."""
    lanes = lanes or _Lanes(r)
    if lanes.tree is None:
        return np.zeros(r.num_steps, bool)
    corners = _ego_boxes(r)  # (T, 4, 2)
    off = ~_on_lanes(corners, lanes, LANE_HALF_WIDTH + margin)
    edges = r.edges
    if not edges.empty:
        sd = edges.signed_distance(corners)
        near = np.abs(sd) <= EDGE_REACH
        off = np.where(near, sd > margin, off)
    dc, _ = lanes.query(r.ego_xy)
    return (dc < 30.0) & off.any(axis=1)


def _on_lanes(corners: np.ndarray, lanes: _Lanes, limit: float) -> np.ndarray:
    """(T, 4) corners within ``limit`` across the direction of a nearby lane point (where lanes
    fork or cross, any of them); with no lane point within 4 m, across the nearest one's: past
    the last point of a lane a corner is still on that lane; past the point where the map ends
    (a cropped map) nothing is judged."""
    k = min(8, len(lanes.xy))
    d, i = lanes.tree.query(corners, k=k)
    d, i = d.reshape(corners.shape[:2] + (k,)), i.reshape(corners.shape[:2] + (k,))
    rel = corners[..., None, :] - lanes.xy[i]
    tan = lanes.tangent[i]
    lateral = np.abs(tan[..., 0] * rel[..., 1] - tan[..., 1] * rel[..., 0])
    on_near = ((lateral <= limit) & (d <= 4.0)).any(-1)
    on_far = (d[..., 0] > 4.0) & (lateral[..., 0] <= limit)
    beyond_map = lanes.end[i[..., 0]] * (tan[..., 0, :] * rel[..., 0, :]).sum(-1) > 0.5
    return on_near | on_far | beyond_map


def straddling(r: Rollout, lanes: _Lanes | None = None) -> np.ndarray:
    """(T,) the ego's centre is more than 0.6 m off the nearest lane centre line (between lanes)."""
    d, _ = (lanes or _Lanes(r)).query(r.ego_xy)
    return np.isfinite(d) & (d > 0.6)


def collisions(r: Rollout, lanes: _Lanes | None = None, off: np.ndarray | None = None) -> dict:
    """At-fault collisions by class, and every collision with its kind."""
    over = overlaps(r)
    events = []
    if over.size:
        lanes = lanes or _Lanes(r)
        off = (offroad_steps(r, 0.3, lanes) if off is None else off) | straddling(r, lanes)
        for a in range(over.shape[0]):
            if over[a, 0]:
                continue  # overlapping at the start: a data artefact, not the planner's doing
            hit = np.nonzero(over[a])[0]
            if not len(hit):
                continue
            k = int(hit[0])
            first_seen = int(np.argmax(r.agent_valid[a]))
            ego_v = r.ego_speed[k]
            ag_v = float(np.hypot(*r.agent_velocity[a, k]))
            rel = r.agent_xy[a, k] - r.ego_xy[k]
            bearing = abs(float(wrap_angle(np.arctan2(rel[1], rel[0]) - r.ego_heading[k])))
            if k == first_seen:
                kind, fault = "appeared", False  # the log brings it into being on top of the ego
            elif ego_v <= STOPPED:
                kind, fault = "stopped_ego", False
            elif ag_v <= STOPPED:
                kind, fault = "stopped_track", True
            elif bearing <= np.pi / 4:
                kind, fault = "front", True
            elif bearing >= 3 * np.pi / 4:
                kind, fault = "rear", False
            else:
                kind, fault = "lateral", bool(off[k])
            events.append({"step": k, "agent": int(r.agent_id[a]), "type": int(r.agent_type[a]), "kind": kind,
                           "at_fault": fault})
    at_fault = [e for e in events if e["at_fault"]]
    n_vru = sum(e["type"] in (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST) for e in at_fault)
    n_obj = len(at_fault) - n_vru
    score = max(0.0, 1 - n_vru / 1.0) * max(0.0, 1 - n_obj / 2.0)
    return {"score": score, "events": events, "at_fault": len(at_fault), "any": len(events)}


def driving_direction(r: Rollout, window: int = 10, lanes: _Lanes | None = None) -> tuple[float, float]:
    """(score, worst backward metres along the lane within ``window`` steps)."""
    lanes = lanes or _Lanes(r)
    if lanes.tree is None or r.num_steps < 2:
        return 1.0, 0.0
    d, i = lanes.query(r.ego_xy[:-1])
    step = np.diff(r.ego_xy, axis=0)
    along = np.where(d < 5.0, (step * lanes.tangent[i]).sum(-1), 0.0)
    c = np.r_[0.0, np.cumsum(along)]
    w = min(window, len(along))
    worst = float(-(c[w:] - c[:-w]).min()) if len(along) else 0.0
    worst = max(worst, 0.0)
    return (1.0 if worst < 2.0 else 0.5 if worst < 6.0 else 0.0), worst


def progress(r: Rollout) -> dict:
    """Ego and expert progress along the expert's lane route (metres) and the ratio score."""
    route = Polyline.of(r.route_xy)
    s_ego, d_ego = route.project(r.ego_xy)
    ego = float(s_ego[-1] - s_ego[0])
    ev = r.expert_valid
    if ev.any():
        s_ex, _ = route.project(r.expert_xy[ev])
        expert = float(s_ex[-1] - s_ex[0])
    else:
        expert = 0.0
    ratio = 0.0 if ego < -2.0 else min(1.0, max(ego, 2.0) / max(expert, 2.0))
    return {"ego_m": ego, "expert_m": expert, "ratio": ratio, "max_off_route_m": float(np.abs(d_ego).max())}


def ttc(r: Rollout) -> tuple[float, float]:
    """(score, the smallest TTC seen in seconds, capped at the 3 s horizon)."""
    n = r.num_steps
    if r.agent_xy.shape[0] == 0:
        return 1.0, TTC_HORIZON
    horizon = np.arange(0, int(round(TTC_HORIZON / DT)) + 1) * DT  # (H,)
    v_ego = r.ego_speed[:, None] * np.stack([np.cos(r.ego_heading), np.sin(r.ego_heading)], -1)  # (T, 2)
    best = TTC_HORIZON
    ego_len, ego_w = r.ego_size
    for k in range(n):
        if r.ego_speed[k] <= STOPPED:
            continue
        ok = r.agent_valid[:, k]
        if not ok.any():
            continue
        rel = r.agent_xy[ok, k] - r.ego_xy[k]
        c, s = np.cos(r.ego_heading[k]), np.sin(r.ego_heading[k])
        lon = rel[:, 0] * c + rel[:, 1] * s
        reach = np.linalg.norm(rel, axis=1) < 5.0 + TTC_HORIZON * (r.ego_speed[k] + np.linalg.norm(r.agent_velocity[ok, k], axis=1))
        idx = np.nonzero(ok)[0][(lon > -ego_len / 2) & reach]
        if not len(idx):
            continue
        ego_xy = r.ego_xy[k] + horizon[:, None] * v_ego[k]  # (H, 2)
        ego_box = box_corners(ego_xy, np.full(len(horizon), r.ego_heading[k]), np.full(len(horizon), ego_len),
                              np.full(len(horizon), ego_w))
        ag_xy = r.agent_xy[idx, k][:, None] + horizon[None, :, None] * r.agent_velocity[idx, k][:, None].astype(np.float64)
        ag_box = box_corners(ag_xy, np.broadcast_to(r.agent_heading[idx, k][:, None], ag_xy.shape[:2]),
                             np.broadcast_to(r.agent_size[idx, 0][:, None], ag_xy.shape[:2]),
                             np.broadcast_to(r.agent_size[idx, 1][:, None], ag_xy.shape[:2]))
        hit = boxes_overlap(np.broadcast_to(ego_box[None], ag_box.shape), ag_box)  # (N, H)
        if hit.any():
            first = horizon[np.argmax(hit, axis=1)[hit.any(axis=1)]].min()
            best = min(best, float(first))
    return (1.0 if best > TTC_BOUND else 0.0), best


def speed_limit(r: Rollout, lanes: _Lanes | None = None) -> tuple[float, float]:
    """(score, the largest overspeed in m/s)."""
    lanes = lanes or _Lanes(r)
    if lanes.tree is None or r.num_steps < 2:
        return 1.0, 0.0
    d, i = lanes.query(r.ego_xy)
    limit = np.where(d < 3.0, lanes.limit[i], 0.0)
    over = np.where(limit > 0.5, np.maximum(r.ego_speed - limit, 0.0), 0.0)
    duration = (r.num_steps - 1) * DT
    score = max(0.0, 1.0 - float(over[1:].sum() * DT) / (2.23 * duration))
    return score, float(over.max())


def rollout_metrics(r: Rollout) -> dict:
    """Every metric of one rollout (plain floats; see the module docstring)."""
    lanes = _Lanes(r)  # one k-d tree over the lane points for every map-based part
    off_dac = offroad_steps(r, 0.3, lanes)
    col = collisions(r, lanes, off_dac)
    dac = 0.0 if off_dac.any() else 1.0
    ddc, backward = driving_direction(r, lanes=lanes)
    prog = progress(r)
    making = 1.0 if prog["ratio"] >= 0.2 else 0.0
    ttc_score, ttc_min = ttc(r)
    sl_score, overspeed = speed_limit(r, lanes)
    comf = comfort(r.ego_xy, heading0=float(r.ego_heading[0])) if r.num_steps >= 4 else None
    comf_ok = 1.0 if comf is None or comf.ok else 0.0
    parts = {"no_at_fault_collisions": col["score"], "drivable_area": dac, "driving_direction": ddc,
             "making_progress": making, "progress": prog["ratio"], "ttc": ttc_score, "speed_limit": sl_score,
             "comfort": comf_ok}
    mult = float(np.prod([parts[m] for m in MULTIPLIERS]))
    weighted = sum(WEIGHTS[k] * parts[k] for k in WEIGHTS) / sum(WEIGHTS.values())
    over = overlaps(r)
    ev = r.expert_valid
    div = np.linalg.norm(r.ego_xy[ev] - r.expert_xy[ev], axis=1) if ev.any() else np.zeros(1)
    route = Polyline.of(r.route_xy)
    _, lateral = route.project(r.ego_xy)
    a, kappa = inverse(r.ego_xy, r.ego_heading, r.ego_speed)
    lat = r.latency_ms[np.isfinite(r.latency_ms)]
    return {
        "score": mult * weighted, **parts,
        "at_fault_collisions": col["at_fault"], "collisions": col["any"], "collision_events": col["events"],
        "backward_m": backward, "progress_m": prog["ego_m"], "expert_progress_m": prog["expert_m"],
        "min_ttc_s": ttc_min, "max_overspeed": overspeed,
        # Waymax-style
        "overlap": float(over[:, 1:].any()) if over.size else 0.0,
        "offroad": float(offroad_steps(r, 0.0, lanes).any()),
        "wrong_way": float((np.abs(lateral) > WRONG_WAY_M).any()),
        "log_divergence_m": float(div.mean()), "final_divergence_m": float(div[-1]),
        # (a rounding margin: the simulated ego's curvature is clipped at exactly Waymax's bound)
        "kinematic_infeasible": float(((np.abs(a) > MAX_ACCEL + 1e-3) | (np.abs(kappa) > MAX_CURVATURE + 1e-3)).any()),
        "curvature_saturated": float((np.abs(r.ego_kappa) >= MAX_CURVATURE - 1e-6).any()),
        "off_route_m": prog["max_off_route_m"],
        "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        "nfe_mean": float(r.nfe[r.plan_valid].mean()) if r.plan_valid.any() else 0.0,
        "status": r.meta.get("status", "ok"), "steps": r.num_steps - 1,
    }


#: columns averaged over rollouts (the rest are per-rollout details)
MEAN_KEYS = ("score",) + MULTIPLIERS + ("progress", "ttc", "speed_limit", "comfort", "overlap", "offroad", "wrong_way",
                                        "log_divergence_m", "kinematic_infeasible", "curvature_saturated")


def aggregate(per_rollout: list[dict], latencies: list[np.ndarray] | None = None) -> dict:
    """Means over rollouts (the nuPlan score is the plain mean), the at-fault collision rate
    (share of rollouts with one), failures by status, and latency p50 / p99 over all ticks."""
    if not per_rollout:
        return {"rollouts": 0}
    out = {"rollouts": len(per_rollout)}
    for k in MEAN_KEYS:
        out[k] = float(np.mean([m[k] for m in per_rollout]))
    out["at_fault_collision_rate"] = float(np.mean([m["at_fault_collisions"] > 0 for m in per_rollout]))
    out["collision_rate"] = float(np.mean([m["collisions"] > 0 for m in per_rollout]))
    out["progress_m"] = float(np.mean([m["progress_m"] for m in per_rollout]))
    out["not_ok"] = int(sum(m["status"] != "ok" for m in per_rollout))
    lat = np.concatenate([x[np.isfinite(x)] for x in latencies]) if latencies else np.zeros(0)
    out["latency_p50_ms"] = float(np.percentile(lat, 50)) if len(lat) else float("nan")
    out["latency_p99_ms"] = float(np.percentile(lat, 99)) if len(lat) else float("nan")
    return out


__all__ = ["MEAN_KEYS", "MULTIPLIERS", "WEIGHTS", "aggregate", "collisions", "driving_direction", "offroad_steps",
           "overlaps", "progress", "rollout_metrics", "speed_limit", "ttc"]
