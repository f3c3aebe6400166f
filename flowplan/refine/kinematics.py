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
from flowplan.core.jit import njit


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
    out = np.empty((len(v), 2))
    _fill_directions(np.ascontiguousarray(v, np.float64), np.ascontiguousarray(moving, np.bool_),
                     float(fallback[0]), float(fallback[1]), out)
    return out


@njit(cache=True)
def _fill_directions(v, moving, fx, fy, out):
    """:func:`fill_directions` into ``out`` (compiled: the QP's merit runs it several times a plan)."""
    n = v.shape[0]
    left = -1
    nearest = np.empty(n, np.int64)
    for k in range(n):  # the last moving row at or before k
        if moving[k]:
            left = k
        nearest[k] = left
    right = -1
    for k in range(n - 1, -1, -1):  # the first at or after k, if nearer (ties: the earlier)
        if moving[k]:
            right = k
        if nearest[k] < 0 or (right >= 0 and right - k < k - nearest[k]):
            nearest[k] = right
    if right < 0:  # nothing moves
        norm = max(math.sqrt(fx * fx + fy * fy), 1e-12)
        for k in range(n):
            out[k, 0], out[k, 1] = fx / norm, fy / norm
        return
    for k in range(n):
        j = nearest[k]
        sp = math.sqrt(v[j, 0] * v[j, 0] + v[j, 1] * v[j, 1])
        out[k, 0], out[k, 1] = v[j, 0] / sp, v[j, 1] / sp


def car_directions(v: np.ndarray, moving: np.ndarray, fallback: np.ndarray, max_turn: float = np.pi,
                   curvature_dt: float = -1.0) -> np.ndarray:
    """(N, 2) unit heading of a car that only drives forwards and turns at most ``max_turn`` rad
    per row: it follows the direction of v where the car moves and v points ahead of the
    previous row's heading (the first row's previous heading: ``fallback`` (2,), the heading
    now), turning towards it by at most ``max_turn`` -- and, with ``curvature_dt`` >= 0 (a
    curvature bound times dt), by at most ``curvature_dt`` x |v|: no sharper than that curvature
    over the distance the row moves; elsewhere it holds the previous heading.
    Held while the car stands or creeps, as the comfort metric holds it; a backwards step never
    turns it round, and a path that turns on the spot leaves it behind."""
    out = np.empty((len(v), 2))
    _car_directions(np.ascontiguousarray(v, np.float64), np.ascontiguousarray(moving, np.bool_),
                    float(fallback[0]), float(fallback[1]), float(max_turn), float(curvature_dt), out)
    return out


@njit(cache=True)
def turn_limit(max_turn, curvature_dt, speed):
    """The most a heading may turn (rad) over one step at ``speed`` (m/s): ``max_turn``, and with
    ``curvature_dt`` >= 0 (a curvature bound times dt) at most ``curvature_dt`` x speed."""
    return max_turn if curvature_dt < 0 else min(max_turn, curvature_dt * speed)


@njit(cache=True)
def _car_directions(v, moving, fx, fy, max_turn, curvature_dt, out):
    """:func:`car_directions` into ``out``, row by row (compiled: it runs inside the QP's merit)."""
    norm = max(math.sqrt(fx * fx + fy * fy), 1e-12)
    hx, hy = fx / norm, fy / norm
    c_max, s_max = math.cos(max_turn), math.sin(max_turn)  # the trigonometry only where the curvature binds:
    for k in range(v.shape[0]):                             # this runs in every merit evaluation of the QP
        if moving[k]:
            sp = max(math.sqrt(v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1]), 1e-12)
            turn = turn_limit(max_turn, curvature_dt, sp)
            ct = c_max if turn == max_turn else math.cos(turn)
            ox, oy = v[k, 0] / sp, v[k, 1] / sp
            ahead = ox * hx + oy * hy
            if ahead > max(ct, 0.0):  # within the turn's limit of the heading: the car points where it goes
                hx, hy = ox, oy
            elif ahead > 0.0:  # ahead, but turning faster than it can: turn by the limit towards it
                st = s_max if turn == max_turn else math.sin(turn)
                sn = st if hx * oy - hy * ox > 0.0 else -st
                hx, hy = ct * hx - sn * hy, sn * hx + ct * hy
        out[k, 0], out[k, 1] = hx, hy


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
