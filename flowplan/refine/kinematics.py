"""Finite-difference kinematics of a planned path (paper section IV-C).

One definition shared by the QP (which linearises it) and the metrics (which
measure it), so "the constraint holds" means the same thing in both places.

Positions ``P`` are (T + 1, 2): the current position followed by the T planned
points, dt apart. At each interior point k = 1 .. T - 1 (row k - 1 of the
outputs) we use the *central* velocity and the second difference, both centred
on P_k:

    v_k = (P_{k+1} - P_{k-1}) / (2 dt),   a_k = (P_{k+1} - 2 P_k + P_{k-1}) / dt^2

(the paper pairs a forward velocity with a forward second difference; the
central pair is second-order accurate and touches the same three points, so
the QP rows keep the same sparsity). Then, as in the paper,

    alpha_k = (a_k . v_k) / |v_k|          (tangential acceleration, m/s^2)
    omega_k = (v_k x a_k) / |v_k|^2        (yaw rate, rad/s)

Both are ill-posed where |v_k| is near zero (a stopped car has no direction of
travel). Below ``min_speed`` we use the unit direction ``u`` of the nearest
step that does move (or the given fallback heading, e.g. the ego's heading now)
and measure alpha_k = a_k . u, which bounds the acceleration along the car;
omega_k is undefined there and reported as NaN with ``omega_valid`` False.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flowplan.core.constants import DT, PAPER_LIMITS


@dataclass(frozen=True)
class Kinematics:
    """Per interior point (T - 1 rows): v (T-1, 2), a (T-1, 2), speed (T-1,),
    direction (T-1, 2) unit vector used for alpha, moving (T-1,) bool (speed >=
    min_speed), alpha (T-1,), omega (T-1,) (NaN where not moving), omega_valid = moving."""

    v: np.ndarray
    a: np.ndarray
    speed: np.ndarray
    direction: np.ndarray
    moving: np.ndarray
    alpha: np.ndarray
    omega: np.ndarray

    @property
    def omega_valid(self) -> np.ndarray:
        return self.moving


def fill_directions(v: np.ndarray, moving: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(N, 2) unit directions: v / |v| where moving, else that of the nearest moving
    row (ties: the earlier one), else ``fallback`` (2,) for every row."""
    n = len(v)
    if moving.all():  # the common case (the QP's merit calls this several times per plan)
        return v / np.sqrt((v * v).sum(1))[:, None]
    out = np.empty((n, 2))
    if not moving.any():
        out[:] = fallback / max(np.linalg.norm(fallback), 1e-12)
        return out
    idx = np.flatnonzero(moving)
    out[idx] = v[idx] / np.linalg.norm(v[idx], axis=1, keepdims=True)
    if len(idx) < n:
        rows = np.arange(n)
        pos = np.searchsorted(idx, rows)
        left = idx[np.clip(pos - 1, 0, len(idx) - 1)]
        right = idx[np.clip(pos, 0, len(idx) - 1)]
        nearest = np.where(np.abs(rows - left) <= np.abs(right - rows), left, right)
        still = ~moving
        out[still] = out[nearest[still]]
    return out


def car_directions(v: np.ndarray, moving: np.ndarray, fallback: np.ndarray, max_turn: float = np.pi,
                   speed: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) unit heading of a car that only drives forwards and turns at most ``max_turn`` rad
    per row: it follows the direction of v where the car moves and v points ahead of the
    previous row's heading (the first row's previous heading: ``fallback`` (2,), the heading
    now), turning towards it by at most ``max_turn``; elsewhere it holds the previous heading.
    Held while the car stands or creeps, as the comfort metric holds it; a backwards step never
    turns it round, and a path that turns on the spot leaves it behind. ``speed``: |v|, if known."""
    h = fallback / max(math.hypot(float(fallback[0]), float(fallback[1])), 1e-12)
    if speed is None:
        speed = np.sqrt((v * v).sum(1))
    own = v / np.maximum(speed, 1e-12)[:, None]
    c = max(math.cos(max_turn), 0.0)
    if moving.all():
        ox, oy = own[:, 0], own[:, 1]
        if ox[0] * h[0] + oy[0] * h[1] > c and ((ox[1:] * ox[:-1] + oy[1:] * oy[:-1]) > c).all():
            return own  # the common case: moving forwards throughout, never turning faster
    # next most common (plans that stop, creep or start): every moving row points ahead of the
    # heading held since the last moving row, within max_turn of it -- then the heading is simply
    # the last moving row's own direction, held forwards (checked here in numpy)
    n = len(v)
    last = np.maximum.accumulate(np.where(moving, np.arange(n), -1))
    held = np.concatenate((h[None], own))[last + 1]  # row k's heading if every moving row up to k updated it
    prev = np.concatenate((h[None], held[:-1]))
    ok = ~moving | (own[:, 0] * prev[:, 0] + own[:, 1] * prev[:, 1] > c)
    if ok.all():
        return held
    # else the rows before the first that breaks it are as held, and from there row by row, on
    # angles in plain floats (this runs inside the QP's merit, several times per plan)
    k0 = int(np.argmin(ok))
    ang = math.atan2(float(prev[k0, 1]), float(prev[k0, 0]))
    angs = []
    tau, half = 2.0 * math.pi, 0.5 * math.pi
    for th, mv in zip(np.arctan2(own[k0:, 1], own[k0:, 0]).tolist(), moving[k0:].tolist()):
        if mv:
            d = (th - ang + math.pi) % tau - math.pi  # the turn towards this row's direction
            if -half < d < half:  # it points ahead of the heading
                ang += min(max(d, -max_turn), max_turn)
        angs.append(ang)
    out = held.copy()
    a = np.array(angs)
    out[k0:, 0], out[k0:, 1] = np.cos(a), np.sin(a)
    return out


def kinematics(positions: np.ndarray, dt: float = DT, *, min_speed: float = PAPER_LIMITS.min_speed,
               fallback_heading: float = 0.0) -> Kinematics:
    """Kinematics of a (T + 1, 2) path; see the module docstring for the definitions."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        raise ValueError(f"positions must be (T + 1, 2) with T >= 2, got {p.shape}")
    v = (p[2:] - p[:-2]) / (2 * dt)
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    speed = np.linalg.norm(v, axis=1)
    moving = speed >= min_speed
    u = fill_directions(v, moving, np.array([np.cos(fallback_heading), np.sin(fallback_heading)]))
    alpha = (a * u).sum(1)
    with np.errstate(divide="ignore", invalid="ignore"):
        omega = np.where(moving, (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / np.maximum(speed, 1e-12) ** 2, np.nan)
    return Kinematics(v, a, speed, u, moving, alpha, omega)


@dataclass(frozen=True)
class Violations:
    """Excess over the limits along a path: mean of relu(|alpha| - a_lim) over the
    interior points (the paper's metric), its max; the same for |omega| - w_lim over
    the moving points."""

    acc_mean: float
    acc_max: float
    omega_mean: float
    omega_max: float


def violations(positions: np.ndarray, dt: float, a_lim: float, w_lim: float, *, min_speed: float = PAPER_LIMITS.min_speed,
               fallback_heading: float = 0.0) -> Violations:
    """:class:`Violations` of a (T + 1, 2) path."""
    k = kinematics(positions, dt, min_speed=min_speed, fallback_heading=fallback_heading)
    acc = np.maximum(np.abs(k.alpha) - a_lim, 0.0)
    om = np.maximum(np.abs(k.omega[k.moving]) - w_lim, 0.0)
    return Violations(float(acc.mean()), float(acc.max(initial=0.0)),
                      float(om.mean()) if len(om) else 0.0, float(om.max(initial=0.0)))
