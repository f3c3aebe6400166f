"""Metrics of the paper's Tables I-V, as DESIGN.md section 5 fixes them.

All on the ego, in the ego frame of the sample (metres, seconds, radians),
dt = 0.1 s, plans of T = 80 points after the current position p_0.

- minADE / minFDE over K samples: mean / final L2 error to the recorded future,
  minimum over the samples (per scene).
- goal error: ||p_T - g|| of the evaluated plan.
- angle change: mean |wrap(heading_{k+1} - heading_k)| over consecutive path
  segments, headings from the segments p_{k+1} - p_k; segments shorter than
  ``min_speed * dt`` (near-zero speed: no heading) are skipped.
- path length: sum of the segment lengths from p_0 to p_T.
- curvature: mean |x'y'' - y'x''| / (x'^2 + y'^2)^1.5 over the interior points
  that move at >= ``min_speed`` (central differences, as the QP).
- acceleration / yaw-rate violation: mean relu(|alpha| - a_lim), mean
  relu(|omega| - w_lim) (:mod:`flowplan.refine.kinematics`; omega over moving points).
- collision: the ego centre within 2 m of a valid other agent's recorded centre
  at the same step (and, separately, oriented boxes overlapping), per scene;
  also the first step of the collision for the cumulative curve (paper Fig. 4).
- miss rate at 3 / 5 / 8 s, WOMD style: a scene is a miss at t when no sample
  lies within the lateral / longitudinal thresholds (1/2, 1.8/3.6, 3/6 m,
  scaled by 0.5 .. 1 with the recorded speed at t: 0.5 below 1.4 m/s, 1 above
  11 m/s, linear between), measured in the frame of the recorded heading at t.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from flowplan.core.constants import DT, PAPER_LIMITS
from flowplan.core.geometry import box_corners, wrap_angle
from flowplan.refine.kinematics import kinematics, violations


MISS_THRESHOLDS = {3: (1.0, 2.0), 5: (1.8, 3.6), 8: (3.0, 6.0)}  # seconds -> (lateral, longitudinal) m


def min_ade_fde(plans: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> tuple[float, float]:
    """plans (K, T, 2), truth (T, 2), valid (T,) -> (minADE, minFDE) over K; FDE at the last
    valid step of the truth (DESIGN: the last valid ground-truth point)."""
    plans = np.asarray(plans, np.float64)
    valid = np.ones(len(truth), bool) if valid is None else np.asarray(valid, bool)
    if not valid.any():
        return float("nan"), float("nan")
    err = np.linalg.norm(plans - truth[None], axis=-1)  # (K, T)
    last = int(np.flatnonzero(valid)[-1])
    return float(err[:, valid].mean(1).min()), float(err[:, last].min())


def angle_change(path: np.ndarray, *, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> float:
    """Mean |wrap(delta heading)| between consecutive moving segments of a (T + 1, 2) path."""
    seg = np.diff(np.asarray(path, np.float64), axis=0)
    ok = np.linalg.norm(seg, axis=1) >= min_speed * dt
    if ok.sum() < 2:
        return 0.0
    h = np.arctan2(seg[ok, 1], seg[ok, 0])
    return float(np.abs(wrap_angle(np.diff(h))).mean())


def path_length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(np.asarray(path, np.float64), axis=0), axis=1).sum())


def curvature(path: np.ndarray, *, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> float:
    """Mean |v x a| / |v|^3 over the interior points moving at >= min_speed (0 if none)."""
    k = kinematics(path, dt, min_speed=min_speed)
    if not k.moving.any():
        return 0.0
    v, a = k.v[k.moving], k.a[k.moving]
    cross = np.abs(v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0])
    return float((cross / np.linalg.norm(v, axis=1) ** 3).mean())


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of convex quads a, b (..., 4, 2) -> (...,) bool."""
    def axes(p):
        e = np.roll(p, -1, axis=-2) - p
        return np.stack([-e[..., 1], e[..., 0]], -1)  # (..., 4, 2) edge normals

    ax = np.concatenate([axes(a), axes(b)], -2)  # (..., 8, 2)
    pa = np.einsum("...kd,...pd->...kp", ax, a)
    pb = np.einsum("...kd,...pd->...kp", ax, b)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)


@dataclass(frozen=True)
class Collision:
    """centre: within ``radius`` at some step; first_step (-1: none) for the cumulative
    curve; box: oriented boxes overlap at some step."""

    centre: bool
    first_step: int
    box: bool


def path_headings(path: np.ndarray, heading0: float, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> np.ndarray:
    """(T,) heading at each planned point from its incoming segment; segments slower than
    min_speed keep the previous heading (starting from ``heading0``)."""
    seg = np.diff(np.asarray(path, np.float64), axis=0)
    out = np.empty(len(seg))
    h = heading0
    for i, d in enumerate(seg):
        if np.hypot(*d) >= min_speed * dt:
            h = np.arctan2(d[1], d[0])
        out[i] = h
    return out


def collision(plan: np.ndarray, others: np.ndarray, others_valid: np.ndarray, *, radius: float = 2.0,
              ego_size=(4.8, 2.0), others_size: np.ndarray | None = None, others_heading: np.ndarray | None = None,
              heading0: float = 0.0) -> Collision:
    """plan (T, 2) after p_0 = origin; others (A, T, 2) recorded centres, others_valid (A, T);
    others_size (A, 2) length, width and others_heading (A, T) for the box test."""
    plan = np.asarray(plan, np.float64)
    others = np.asarray(others, np.float64)
    valid = np.asarray(others_valid, bool)
    d = np.linalg.norm(others - plan[None], axis=-1)
    hit = (d <= radius) & valid  # (A, T)
    steps = np.flatnonzero(hit.any(0))
    box = False
    if others_size is not None and others_heading is not None and valid.any():
        h = path_headings(np.vstack([np.zeros(2), plan]), heading0)
        ego = box_corners(plan, h, np.full(len(plan), ego_size[0]), np.full(len(plan), ego_size[1]))  # (T, 4, 2)
        a, t = np.nonzero(valid)
        ob = box_corners(others[a, t], others_heading[a, t], others_size[a, 0], others_size[a, 1])
        box = bool(boxes_overlap(ego[t], ob).any())
    return Collision(bool(len(steps)), int(steps[0]) if len(steps) else -1, box)


def speed_scale(speed: float) -> float:
    """WOMD's threshold scale: 0.5 below 1.4 m/s, 1 above 11 m/s, linear between."""
    return float(np.clip(0.5 + 0.5 * (speed - 1.4) / (11.0 - 1.4), 0.5, 1.0))


def miss(plans: np.ndarray, truth: np.ndarray, truth_heading: np.ndarray, truth_speed: np.ndarray,
         seconds: int, valid: np.ndarray | None = None, dt: float = DT) -> float:
    """1.0 if no sample is within the thresholds at ``seconds`` (3, 5, 8), else 0.0; NaN if
    the truth is not valid then. plans (K, T, 2), truth (T, 2), heading/speed (T,)."""
    k = int(round(seconds / dt)) - 1
    if valid is not None and not valid[k]:
        return float("nan")
    lat_t, lon_t = MISS_THRESHOLDS[seconds]
    s = speed_scale(float(truth_speed[k]))
    c, si = np.cos(truth_heading[k]), np.sin(truth_heading[k])
    e = np.asarray(plans)[:, k] - truth[k]
    lon = np.abs(e[:, 0] * c + e[:, 1] * si)
    lat = np.abs(-e[:, 0] * si + e[:, 1] * c)
    return float(not np.any((lat <= lat_t * s) & (lon <= lon_t * s)))


def plan_quality(plan: np.ndarray, goal: np.ndarray, *, a_lim: float = PAPER_LIMITS.a_lim,
                 w_lim: float = PAPER_LIMITS.w_lim, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> dict[str, float]:
    """Quality and constraint metrics of one (T, 2) plan after p_0 = (0, 0)."""
    path = np.vstack([np.zeros(2), np.asarray(plan, np.float64)])
    v = violations(path, dt, a_lim, w_lim, min_speed=min_speed)
    return {"angle_change": angle_change(path, min_speed=min_speed, dt=dt), "path_length": path_length(path),
            "curvature": curvature(path, min_speed=min_speed, dt=dt),
            "goal_error": float(np.linalg.norm(path[-1] - np.asarray(goal[:2], np.float64))),
            "acc_violation": v.acc_mean, "omega_violation": v.omega_mean}


#: nuPlan's comfort bounds (closed_loop.md): lon. accel [-4.05, 2.40] m/s^2, |lat. accel| <= 4.89
#: m/s^2, |jerk| <= 8.37 m/s^3, |lon. jerk| <= 4.13 m/s^3, |yaw rate| <= 0.95 rad/s, |yaw accel| <=
#: 1.93 rad/s^2
COMFORT_BOUNDS = {"lon_accel": (-4.05, 2.40), "lat_accel": 4.89, "jerk": 8.37, "lon_jerk": 4.13, "yaw_rate": 0.95,
                  "yaw_accel": 1.93}


@dataclass(frozen=True)
class Comfort:
    """Per-plan comfort after nuPlan: the extreme value of each signal over the plan and whether
    all six stay within :data:`COMFORT_BOUNDS`; ``median_jerk`` m/s^3 (unsmoothed third
    differences, the number the model-quality targets use)."""

    lon_accel_min: float
    lon_accel_max: float
    lat_accel: float
    jerk: float
    lon_jerk: float
    yaw_rate: float
    yaw_accel: float
    median_jerk: float

    @property
    def failed(self) -> list[str]:
        """The :data:`COMFORT_BOUNDS` names this plan exceeds (empty: comfortable)."""
        b = COMFORT_BOUNDS
        checks = {"lon_accel": b["lon_accel"][0] <= self.lon_accel_min and self.lon_accel_max <= b["lon_accel"][1],
                  "lat_accel": self.lat_accel <= b["lat_accel"], "jerk": self.jerk <= b["jerk"],
                  "lon_jerk": self.lon_jerk <= b["lon_jerk"], "yaw_rate": self.yaw_rate <= b["yaw_rate"],
                  "yaw_accel": self.yaw_accel <= b["yaw_accel"]}
        return [name for name, fine in checks.items() if not fine]

    @property
    def ok(self) -> bool:
        return not self.failed


def comfort_signals(path: np.ndarray, *, dt: float = DT, heading0: float = 0.0,
                    min_speed: float = PAPER_LIMITS.min_speed) -> dict[str, np.ndarray]:
    """Per-point comfort signals of a (T + 1, 2) path (the current position first), each (T + 1,):
    speed, lon_accel, lat_accel, jerk (norm), lon_jerk, yaw_rate, yaw_accel, and ``moving``
    (bool, speed >= ``min_speed``; the yaw signals count only there). Savitzky-Golay derivatives
    as nuPlan smooths them (order 2; window 8 for acceleration, 15 for jerk and the yaw signals);
    heading from the velocity direction, held while slower than ``min_speed``. Needs T + 1 >= 4."""
    p = np.asarray(path, np.float64)
    n = len(p)
    if n < 4:
        raise ValueError(f"comfort needs at least 4 points, got {n}")
    w8, w15 = min(8, n - (1 - n % 2)), min(15, n - (1 - n % 2))
    vel = savgol_filter(p, w15, 2, deriv=1, delta=dt, axis=0)
    acc = savgol_filter(p, w8, 2, deriv=2, delta=dt, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    heading = path_headings(p, heading0, min_speed, dt)
    heading = np.unwrap(np.concatenate([[heading0], heading]))[: n]
    u = np.stack([np.cos(heading), np.sin(heading)], 1)
    lon = (acc * u).sum(1)
    return {"speed": speed, "lon_accel": lon, "lat_accel": u[:, 0] * acc[:, 1] - u[:, 1] * acc[:, 0],
            "jerk": np.linalg.norm(savgol_filter(acc, w15, 2, deriv=1, delta=dt, axis=0), axis=1),
            "lon_jerk": savgol_filter(lon, w15, 2, deriv=1, delta=dt),
            "yaw_rate": savgol_filter(heading, w15, 2, deriv=1, delta=dt),
            "yaw_accel": savgol_filter(heading, w15, 2, deriv=2, delta=dt), "moving": speed >= min_speed}


def comfort(path: np.ndarray, *, dt: float = DT, heading0: float = 0.0,
            min_speed: float = PAPER_LIMITS.min_speed) -> Comfort:
    """Comfort of a (T + 1, 2) path (the current position first): the extremes of
    :func:`comfort_signals` against :data:`COMFORT_BOUNDS`; ``median_jerk`` from unsmoothed
    third differences."""
    p = np.asarray(path, np.float64)
    s = comfort_signals(p, dt=dt, heading0=heading0, min_speed=min_speed)
    moving = s["moving"]
    yr = np.abs(s["yaw_rate"][moving]).max() if moving.any() else 0.0
    ya = np.abs(s["yaw_accel"][moving]).max() if moving.any() else 0.0
    raw_jerk = np.linalg.norm(np.diff(p, n=3, axis=0), axis=1) / dt**3
    return Comfort(float(s["lon_accel"].min()), float(s["lon_accel"].max()), float(np.abs(s["lat_accel"]).max()),
                   float(s["jerk"].max()), float(np.abs(s["lon_jerk"]).max()), float(yr), float(ya),
                   float(np.median(raw_jerk)) if len(raw_jerk) else 0.0)
