"""Metrics of the paper's Tables I-V, as docs/design.md section 5 fixes them.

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

from flowplan.core.constants import DT, PAPER_LIMITS
from flowplan.core.comfort import path_headings
from flowplan.core.geometry import box_corners, boxes_overlap, wrap_angle
from flowplan.refine.kinematics import kinematics, violations


MISS_THRESHOLDS = {3: (1.0, 2.0), 5: (1.8, 3.6), 8: (3.0, 6.0)}  # seconds -> (lateral, longitudinal) m


def min_ade_fde(plans: np.ndarray, truth: np.ndarray, valid: np.ndarray | None = None) -> tuple[float, float]:
    """plans (K, T, 2), truth (T, 2), valid (T,) -> (minADE, minFDE) over K; FDE at the last
    valid step of the truth (docs/design.md section 5: the last valid ground-truth point)."""
    plans = np.asarray(plans, np.float64)
    valid = np.ones(len(truth), bool) if valid is None else np.asarray(valid, bool)
    if not valid.any():
        return float("nan"), float("nan")
    err = np.linalg.norm(plans - truth[None], axis=-1)  # (K, T)
    last = int(np.flatnonzero(valid)[-1])
    return float(err[:, valid].mean(1).min()), float(err[:, last].min())


def angle_change(path: np.ndarray, *, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> float:
    """Mean |wrap(delta heading)| between consecutive moving segments of a (T + 1, 2) path
    (headings: :func:`~flowplan.core.comfort.path_headings`, at its moving segments)."""
    seg = np.diff(np.asarray(path, np.float64), axis=0)
    ok = np.hypot(seg[:, 0], seg[:, 1]) >= min_speed * dt
    if ok.sum() < 2:
        return 0.0
    h = path_headings(path, 0.0, min_speed, dt)[ok]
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


@dataclass(frozen=True)
class Collision:
    """centre: within ``radius`` at some step; first_step (-1: none) for the cumulative
    curve; box: oriented boxes overlap at some step."""

    centre: bool
    first_step: int
    box: bool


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
