"""The Intelligent Driver Model along a route: the driver that the ``idm`` planner, the safety
envelope and the reactive agents of log replay follow, and the goal it gives -- where such a
driver would be some steps ahead (the closed loop's goal from a route).

IDM (Treiber et al. 2000): a = a_max [1 - (v / v0)^delta - (s* / s)^2], with the desired gap
s* = s0 + v T + v (v - v_lead) / (2 sqrt(a_max b)). Leaders on the route are found by
projecting agents onto its centre line; a red light is a standing leader at its stop line.

Shapes: Tf future steps (dt = 0.1 s), R route points, N agents.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flowplan.core.constants import DT
from flowplan.data.lanes import LaneIndex, Polyline
from flowplan.data.types import Scenario, SignalState


@dataclass(frozen=True)
class IdmParams:
    """IDM parameters. Presets: :data:`IDM_PRESETS` (closed_loop.md)."""

    desired_speed: float = 15.0  # v0, m/s (the route's speed limit when known)
    min_gap: float = 2.0  # s0, m
    headway: float = 1.5  # T, s
    max_accel: float = 1.0  # a_max, m/s^2
    decel: float = 3.0  # b, comfortable deceleration, m/s^2
    exponent: float = 4.0  # delta
    max_brake: float = 6.0  # the hardest braking applied, m/s^2


IDM_PRESETS = {
    # the ego planner: nuPlan's IDM planner (headway 1.5 s, decel 3.0) with a livelier 1.5 m/s^2
    # start (nuPlan's 1.0 left it 30% behind the expert's progress on SUMO scenes)
    "planner": IdmParams(desired_speed=15.0, min_gap=2.0, headway=1.5, max_accel=1.5, decel=3.0),
    # Waymax's route-following IDM agents (the desired speed comes from the agent's log)
    "waymax": IdmParams(desired_speed=30.0, min_gap=2.0, headway=2.0, max_accel=2.0, decel=4.0),
    # nuPlan's reactive IDM agents
    "nuplan": IdmParams(desired_speed=10.0, min_gap=1.0, headway=1.5, max_accel=1.0, decel=2.0),
    # the safety envelope of the guarded flow planner: the farthest a brisk but safe driver goes
    # (a short headway, hard braking allowed), so it binds only behind a leader or a red light
    "envelope": IdmParams(desired_speed=15.0, min_gap=2.0, headway=0.8, max_accel=3.0, decel=4.0, max_brake=6.0),
}


def _accel_one(v: float, gap: float, v_lead: float, p: IdmParams, v0: float) -> float:
    """The IDM law of the module docstring for one driver, in float arithmetic (~10x faster than
    numpy on scalars; :func:`idm_profile` calls it every step)."""
    v0 = max(v0, 0.1)
    gap = max(gap, 0.1)
    s_star = p.min_gap + max(0.0, v * p.headway + v * (v - v_lead) / (2 * math.sqrt(p.max_accel * p.decel)))
    a = p.max_accel * (1 - (v / v0) ** p.exponent - ((s_star / gap) ** 2 if math.isfinite(gap) else 0.0))
    return min(max(a, -p.max_brake), p.max_accel)


def idm_accel(v, gap, v_lead, p: IdmParams, v0=None):
    """IDM acceleration (m/s^2) of one driver (numbers: a float) or of many (arrays, broadcast:
    an array). ``gap`` bumper-to-bumper metres (inf: free road); ``v0`` the desired speed (None:
    ``p.desired_speed``). Every element is :func:`_accel_one`'s, so one driver's answer does not
    depend on how it was asked."""
    v0 = p.desired_speed if v0 is None else v0
    if np.ndim(v) == np.ndim(gap) == np.ndim(v_lead) == np.ndim(v0) == 0:
        return _accel_one(float(v), float(gap), float(v_lead), p, float(v0))
    one = np.vectorize(lambda a, g, b, c: _accel_one(a, g, b, p, c), otypes=[np.float64])
    return one(np.asarray(v, np.float64), np.asarray(gap, np.float64), np.asarray(v_lead, np.float64),
               np.asarray(v0, np.float64))


def idm_profile(v: float, gap: float, v_lead: float, p: IdmParams, v0, steps: int, dt: float = DT):
    """Arc lengths (steps,) travelled and speeds (steps,) of an IDM driver for ``steps`` steps
    behind a leader ``gap`` metres ahead moving at constant ``v_lead`` (inf gap: none). ``v0``:
    the desired speed, a number or an array over the distance ahead at 1 m steps (a curve's cap)."""
    s = np.zeros(steps)
    speed = np.zeros(steps)
    x, vv, lead, v_lead = 0.0, float(v), float(gap), float(v_lead)
    cap = np.atleast_1d(np.asarray(v0, np.float64)).tolist()
    for k in range(steps):
        v0_here = cap[min(int(x), len(cap) - 1)]
        a = _accel_one(vv, lead - x if math.isfinite(lead) else math.inf, v_lead, p, v0_here)
        nv = max(0.0, vv + a * dt)
        x += 0.5 * (vv + nv) * dt
        vv = nv
        if math.isfinite(lead):
            lead += v_lead * dt
        s[k], speed[k] = x, vv
    return s, speed


@dataclass(frozen=True)
class Leader:
    """What the ego follows on its route: bumper gap (m; inf: nothing) and the leader's speed along it."""

    gap: float
    speed: float
    kind: str  # "agent", "light", "none"


def route_leader(route: Polyline, scenario: Scenario, ego: int, *, lateral: float = 1.3,
                 horizon: float = 120.0) -> Leader:
    """The nearest obstacle ahead of the ego on ``route`` at the scenario's current step: agents
    whose centre lies within ``lateral`` metres (plus half their width) of the centre line or of
    the ego's heading line (up to 40 m: its own lane where the route changes lanes), and red lights (a standing leader at the stop line, ignored once the ego could not stop before it
    at 6 m/s^2)."""
    tr, cur = scenario.tracks, scenario.current_time_index
    ego_xy = tr.xyz[ego, cur, :2]
    s_ego, _ = route.project(ego_xy)
    half_len = float(tr.size[ego, cur, 0]) / 2
    best = Leader(np.inf, 0.0, "none")
    ok = tr.valid[:, cur].copy()
    ok[ego] = False
    idx = np.nonzero(ok & (np.linalg.norm(tr.xyz[:, cur, :2] - ego_xy, axis=1) < horizon))[0]
    if len(idx):
        s, d = route.project(tr.xyz[idx, cur, :2])
        width = tr.size[idx, cur, 1].astype(np.float64)
        length = tr.size[idx, cur, 0].astype(np.float64)
        vel = tr.velocity[idx, cur].astype(np.float64)
        # centres ahead of the ego's (beside it is not ahead) and within the lane ...
        on_route = (s > s_ego + 1.0) & (np.abs(d) < lateral + width / 2) & (s < route.length - 0.5)
        gap_route = s - s_ego - half_len - length / 2
        # ... or straight ahead of the ego in its own lane (where the route changes lanes, the ego
        # is still behind whoever is in front of it)
        h0 = float(tr.heading[ego, cur])
        rel = tr.xyz[idx, cur, :2] - ego_xy
        lon = rel[:, 0] * np.cos(h0) + rel[:, 1] * np.sin(h0)
        lat = -rel[:, 0] * np.sin(h0) + rel[:, 1] * np.cos(h0)
        in_lane = (lon > 1.0) & (lon < 40.0) & (np.abs(lat) < lateral + width / 2)
        gap_lane = lon - half_len - length / 2
        gap = np.where(on_route, gap_route, np.inf)
        gap = np.minimum(gap, np.where(in_lane, gap_lane, np.inf))
        if np.isfinite(gap).any():
            j = int(np.argmin(gap))
            if on_route[j] and gap[j] == gap_route[j]:
                _, h = route.at(s[j])
            else:
                h = h0
            v_along = max(0.0, float(vel[j, 0] * np.cos(h) + vel[j, 1] * np.sin(h)))
            best = Leader(float(gap[j]), v_along, "agent")
    sig = scenario.signals
    now = (sig.step == cur) & np.isin(sig.state, [SignalState.STOP, SignalState.ARROW_STOP, SignalState.FLASHING_STOP,
                                                  SignalState.CAUTION, SignalState.ARROW_CAUTION])
    if now.any():
        v_ego = float(np.hypot(*tr.velocity[ego, cur].astype(np.float64)))
        s, d = route.project(sig.stop_point[now, :2])
        gap = s - s_ego - half_len
        red = (np.abs(d) < 2.0) & (gap > -0.5) & (gap > v_ego ** 2 / (2 * 6.0) - 1.0) & (s < route.length - 0.5)
        if red.any() and float(gap[red].min()) < best.gap:
            best = Leader(float(gap[red].min()), 0.0, "light")
    return best


def route_speed_limit(index: LaneIndex | None, xy: np.ndarray, default: float) -> float:
    """The speed limit (m/s) of the lane nearest ``xy``, or ``default`` where unknown."""
    if index is None or index.empty:
        return default
    d, i = index.distance(np.asarray(xy, np.float64))
    lim = float(index.speed_limit(np.array(i))) if np.isfinite(d) and d < 5.0 else 0.0
    return lim if lim > 0.5 else default


def curve_speed_cap(route: Polyline, s_from: float, v_max: float, *, length: float = 250.0, lat_accel: float = 2.5,
                    decel: float = 2.0) -> np.ndarray:
    """(M,) the speed cap at 1 m steps ahead of arc length ``s_from``: the speed at which each
    curve of the route stays within ``lat_accel`` (v = sqrt(a / curvature), curvature over 5 m),
    reached from behind at ``decel`` (v^2 = v_c^2 + 2 b d), never above ``v_max``."""
    q = s_from + np.arange(0.0, length + 1.0)
    if route.length < 2.0:
        return np.full(len(q), v_max)
    _, h = route.at(np.clip(q, 0.0, route.length))
    h = np.unwrap(h)
    kappa = np.abs(np.gradient(h)) if len(h) > 1 else np.zeros(len(h))
    kappa = np.convolve(kappa, np.ones(5) / 5, mode="same")
    kappa[q > route.length] = 0.0
    cap = np.minimum(v_max, np.sqrt(lat_accel / np.maximum(kappa, 1e-6)))
    for i in range(len(cap) - 2, -1, -1):
        cap[i] = min(cap[i], np.sqrt(cap[i + 1] ** 2 + 2 * decel))
    return cap


@dataclass(frozen=True)
class IdmGoal:
    """Where an IDM driver on a route would be after ``steps`` steps: world-frame ``xy`` (2,),
    ``heading`` (rad) and ``speed`` (m/s) there, and the profile it drove, arc lengths ``s`` and
    speeds ``v`` (steps,) measured from the ego's projection onto the route."""

    xy: np.ndarray
    heading: float
    speed: float
    s: np.ndarray
    v: np.ndarray


def route_profile(route: Polyline, scenario: Scenario, ego: int, index: LaneIndex | None, params: IdmParams,
                  steps: int, *, limit_scale: float = 1.0, lat_accel: float = 2.5):
    """(s_ego, arc lengths (steps,), speeds (steps,)) of an IDM driver on ``route`` from the ego's
    state at the scenario's current step: the distance follows the leader and the lights
    (:func:`route_leader`); the speed limit where the ego is about to be (x ``limit_scale``) and
    the curves (:func:`curve_speed_cap` at ``lat_accel``) cap the speed. Arc lengths from the
    ego's projection ``s_ego`` onto the route."""
    tr, cur = scenario.tracks, scenario.current_time_index
    v = float(np.hypot(*tr.velocity[ego, cur].astype(np.float64)))
    lead = route_leader(route, scenario, ego)
    s_ego, _ = route.project(tr.xyz[ego, cur, :2])
    ahead, _ = route.at(np.array(s_ego + 20.0))  # the limit where the ego is about to be (not a junction's)
    v_max = limit_scale * route_speed_limit(index, ahead, params.desired_speed)
    v0 = curve_speed_cap(route, s_ego, v_max, lat_accel=lat_accel)
    s_rel, speed = idm_profile(v, lead.gap, lead.speed, params, v0, steps)
    return float(s_ego), s_rel, speed


def idm_goal(route: Polyline, scenario: Scenario, ego: int, index: LaneIndex | None = None,
             params: IdmParams = IDM_PRESETS["planner"], steps: int = 80) -> IdmGoal:
    """Where an IDM driver on ``route`` (:func:`route_profile`) would be after ``steps`` steps."""
    s_ego, s_rel, speed = route_profile(route, scenario, ego, index, params, steps)
    xy, h = route.at(np.array(s_ego + s_rel[-1]), extrapolate=True)
    return IdmGoal(np.asarray(xy, np.float64), float(h), float(speed[-1]), s_rel, speed)


__all__ = ["IDM_PRESETS", "IdmGoal", "IdmParams", "Leader", "curve_speed_cap", "idm_accel", "idm_goal", "idm_profile",
           "route_leader", "route_profile", "route_speed_limit"]
