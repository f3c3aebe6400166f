"""Comfort of a driven or planned path after nuPlan: the bounds, the Savitzky-Golay smoothed
signals and the per-path extremes, shared by the open-loop metrics (:mod:`flowplan.eval`), the
closed-loop metrics (:mod:`flowplan.sim.metrics`) and the viewer's plots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_filter

from flowplan.core.constants import DT, PAPER_LIMITS, VEHICLE_LIMITS


def path_headings(path: np.ndarray, heading0: float, min_speed: float = PAPER_LIMITS.min_speed, dt: float = DT) -> np.ndarray:
    """(..., T) heading at each planned point of paths (..., T + 1, 2) from its incoming segment;
    segments slower than min_speed keep the previous heading (starting from ``heading0``). The
    one definition of a path's headings that the metrics read (the angle change, the comfort
    signals, collisions)."""
    seg = np.diff(np.asarray(path, np.float64), axis=-2)
    moving = np.hypot(seg[..., 0], seg[..., 1]) >= min_speed * dt
    h = np.where(moving, np.arctan2(seg[..., 1], seg[..., 0]), heading0)
    # the last moving segment so far
    last = np.maximum.accumulate(np.where(moving, np.arange(seg.shape[-2]), -1), axis=-1)
    return np.where(last >= 0, np.take_along_axis(h, np.maximum(last, 0), axis=-1), heading0)


_NUPLAN = VEHICLE_LIMITS["default"]
#: nuPlan's comfort bounds (closed_loop.md): lon. accel [-4.05, 2.40] m/s^2, |lat. accel| <= 4.89
#: m/s^2, |yaw rate| <= 0.95 rad/s -- the refinement's default limits, from one home
#: (:data:`~flowplan.core.constants.VEHICLE_LIMITS`) -- and |jerk| <= 8.37 m/s^3, |lon. jerk| <= 4.13
#: m/s^3, |yaw accel| <= 1.93 rad/s^2, which no QP row holds
COMFORT_BOUNDS = {"lon_accel": (-_NUPLAN.a_lim, _NUPLAN.accel_lim), "lat_accel": _NUPLAN.lat_lim, "jerk": 8.37,
                  "lon_jerk": 4.13, "yaw_rate": _NUPLAN.w_lim, "yaw_accel": 1.93}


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
        return [name for name, fine in _within(vars(self)).items() if not fine]

    @property
    def ok(self) -> bool:
        return not self.failed


def _within(e: dict) -> dict:
    """{bound name: (...,) bool} the extremes ``e`` (:class:`Comfort`'s fields) within each bound."""
    b = COMFORT_BOUNDS
    return {"lon_accel": (b["lon_accel"][0] <= e["lon_accel_min"]) & (e["lon_accel_max"] <= b["lon_accel"][1]),
            "lat_accel": e["lat_accel"] <= b["lat_accel"], "jerk": e["jerk"] <= b["jerk"],
            "lon_jerk": e["lon_jerk"] <= b["lon_jerk"], "yaw_rate": e["yaw_rate"] <= b["yaw_rate"],
            "yaw_accel": e["yaw_accel"] <= b["yaw_accel"]}


def comfort_signals(path: np.ndarray, *, dt: float = DT, heading0: float = 0.0,
                    min_speed: float = PAPER_LIMITS.min_speed) -> dict[str, np.ndarray]:
    """Per-point comfort signals of paths (..., T + 1, 2) (the current position first), each
    (..., T + 1): speed, lon_accel, lat_accel, jerk (norm), lon_jerk, yaw_rate, yaw_accel, and
    ``moving`` (bool, speed >= ``min_speed``; the yaw signals count only there). Savitzky-Golay
    derivatives as nuPlan smooths them (order 2; window 8 for acceleration, 15 for jerk and the
    yaw signals); heading from the velocity direction, held while slower than ``min_speed``.
    Needs T + 1 >= 4."""
    p = np.asarray(path, np.float64)
    n = p.shape[-2]
    if n < 4:
        raise ValueError(f"comfort needs at least 4 points, got {n}")
    w8, w15 = min(8, n - (1 - n % 2)), min(15, n - (1 - n % 2))
    vel = savgol_filter(p, w15, 2, deriv=1, delta=dt, axis=-2)
    acc = savgol_filter(p, w8, 2, deriv=2, delta=dt, axis=-2)
    speed = np.linalg.norm(vel, axis=-1)
    heading = path_headings(p, heading0, min_speed, dt)
    heading = np.unwrap(np.concatenate([np.full(heading.shape[:-1] + (1,), heading0), heading], -1), axis=-1)[..., :n]
    u = np.stack([np.cos(heading), np.sin(heading)], -1)
    lon = (acc * u).sum(-1)
    return {"speed": speed, "lon_accel": lon, "lat_accel": u[..., 0] * acc[..., 1] - u[..., 1] * acc[..., 0],
            "jerk": np.linalg.norm(savgol_filter(acc, w15, 2, deriv=1, delta=dt, axis=-2), axis=-1),
            "lon_jerk": savgol_filter(lon, w15, 2, deriv=1, delta=dt, axis=-1),
            "yaw_rate": savgol_filter(heading, w15, 2, deriv=1, delta=dt, axis=-1),
            "yaw_accel": savgol_filter(heading, w15, 2, deriv=2, delta=dt, axis=-1), "moving": speed >= min_speed}


def _extremes(path: np.ndarray, dt: float, heading0: float, min_speed: float) -> dict[str, np.ndarray]:
    """:class:`Comfort`'s fields, each (...,), of paths (..., T + 1, 2)."""
    p = np.asarray(path, np.float64)
    s = comfort_signals(p, dt=dt, heading0=heading0, min_speed=min_speed)
    moving = s["moving"]
    raw_jerk = np.linalg.norm(np.diff(p, n=3, axis=-2), axis=-1) / dt**3
    return {"lon_accel_min": s["lon_accel"].min(-1), "lon_accel_max": s["lon_accel"].max(-1),
            "lat_accel": np.abs(s["lat_accel"]).max(-1), "jerk": s["jerk"].max(-1),
            "lon_jerk": np.abs(s["lon_jerk"]).max(-1),
            "yaw_rate": np.where(moving, np.abs(s["yaw_rate"]), 0.0).max(-1),
            "yaw_accel": np.where(moving, np.abs(s["yaw_accel"]), 0.0).max(-1),
            "median_jerk": np.median(raw_jerk, -1) if raw_jerk.shape[-1] else np.zeros(p.shape[:-2])}


def comfort(path: np.ndarray, *, dt: float = DT, heading0: float = 0.0,
            min_speed: float = PAPER_LIMITS.min_speed) -> Comfort:
    """Comfort of a (T + 1, 2) path (the current position first): the extremes of
    :func:`comfort_signals` against :data:`COMFORT_BOUNDS`; ``median_jerk`` from unsmoothed
    third differences."""
    return Comfort(**{k: float(v) for k, v in _extremes(path, dt, heading0, min_speed).items()})


def comfortable(paths: np.ndarray, *, dt: float = DT, heading0: float = 0.0,
                min_speed: float = PAPER_LIMITS.min_speed) -> np.ndarray:
    """(...,) bool: each of paths (..., T + 1, 2) within every bound (:attr:`Comfort.ok`, batched)."""
    checks = _within(_extremes(paths, dt, heading0, min_speed))
    return np.logical_and.reduce([np.asarray(v) for v in checks.values()])
