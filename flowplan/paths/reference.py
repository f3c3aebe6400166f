"""Reference futures from the current state alone (torch, batched): the constant-velocity
extrapolation every predictor is held to, and the cubic Hermite curve from the ego's
current state to its goal state, the goal-conditioned reference a learned planner must
beat. They are the baselines of the evaluation and the origin of the residual trajectory
space (:mod:`flowplan.model.space`).

Times t_k = k dt, k = 1..Tf, after the current step (t = 0). Shapes: (..., Tf, 4) states
(x, y, vx, vy) in the frame of the inputs.
"""

from __future__ import annotations

import functools

import torch

from flowplan.core.constants import DT


def _times(tf: int, dt: float, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(1, tf + 1, device=like.device, dtype=like.dtype) * dt


def constant_velocity(p0: torch.Tensor, v0: torch.Tensor, tf: int, dt: float = DT) -> torch.Tensor:
    """p0, v0 (..., 2) -> (..., Tf, 4): p0 + v0 t at constant velocity v0."""
    t = _times(tf, dt, p0)[:, None]
    pos = p0[..., None, :] + v0[..., None, :] * t
    return torch.cat([pos, v0[..., None, :].expand_as(pos)], -1)


@functools.lru_cache(maxsize=16)
def _hermite_basis(tf: int, dt: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(2 Tf, 4): rows 0..Tf-1 map (p0, v0, p1, v1) to the positions at t_1..t_Tf, rows Tf.. to
    the velocities (the Hermite basis functions and their derivatives; computed once per shape)."""
    T = tf * dt
    s = torch.arange(1, tf + 1, dtype=torch.float64) * dt / T  # (Tf,) in (0, 1]
    pos = torch.stack([2 * s**3 - 3 * s**2 + 1, (s**3 - 2 * s**2 + s) * T, -2 * s**3 + 3 * s**2, (s**3 - s**2) * T], -1)
    vel = torch.stack([(6 * s**2 - 6 * s) / T, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / T, 3 * s**2 - 2 * s], -1)
    return torch.cat([pos, vel]).to(dtype=dtype, device=device)


def hermite(p0: torch.Tensor, v0: torch.Tensor, p1: torch.Tensor, v1: torch.Tensor, tf: int,
            dt: float = DT) -> torch.Tensor:
    """(..., Tf, 4): the cubic with p(0) = p0, p'(0) = v0, p(T) = p1, p'(T) = v1, T = Tf dt,
    sampled at t_1..t_Tf (positions and their exact derivatives). One product with the basis
    of :func:`_hermite_basis` (the planner computes a reference every tick)."""
    coef = torch.stack([p0, v0, p1, v1], -2)  # (..., 4, 2)
    both = torch.matmul(_hermite_basis(tf, float(dt), p0.dtype, p0.device), coef)  # (..., 2 Tf, 2)
    return torch.cat([both[..., :tf, :], both[..., tf:, :]], -1)


def reference_futures(ego_now: torch.Tensor, goal: torch.Tensor, agents_now: torch.Tensor, tf: int,
                      dt: float = DT) -> torch.Tensor:
    """(B, 1 + A, Tf, 4): the ego's Hermite curve to its goal state, each agent's constant
    velocity. ego_now (B, 4) and agents_now (B, A, 4) states (x, y, vx, vy); goal (B, 6)
    :class:`~flowplan.data.features.GoalChannel` (x, y, cos, sin, vx, vy)."""
    ego = hermite(ego_now[:, :2], ego_now[:, 2:4], goal[:, 0:2], goal[:, 4:6], tf, dt)
    agents = constant_velocity(agents_now[..., :2], agents_now[..., 2:4], tf, dt)
    return torch.cat([ego[:, None], agents], 1)
