"""Reference futures from the current state alone (torch, batched): the constant-velocity
extrapolation every predictor is held to, and the cubic Hermite curve from the ego's
current state to its goal state, the goal-conditioned reference a learned planner must
beat. They are the baselines of the evaluation and the origin of the residual trajectory
space (:mod:`flowplan.model.space`).

Times t_k = k dt, k = 1..Tf, after the current step (t = 0). Shapes: (..., Tf, 4) states
(x, y, vx, vy) in the frame of the inputs.
"""

from __future__ import annotations

import torch

from flowplan.core.constants import DT


def _times(tf: int, dt: float, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(1, tf + 1, device=like.device, dtype=like.dtype) * dt


def constant_velocity(p0: torch.Tensor, v0: torch.Tensor, tf: int, dt: float = DT) -> torch.Tensor:
    """p0, v0 (..., 2) -> (..., Tf, 4): p0 + v0 t at constant velocity v0."""
    t = _times(tf, dt, p0)[:, None]
    pos = p0[..., None, :] + v0[..., None, :] * t
    return torch.cat([pos, v0[..., None, :].expand_as(pos)], -1)


def hermite(p0: torch.Tensor, v0: torch.Tensor, p1: torch.Tensor, v1: torch.Tensor, tf: int,
            dt: float = DT) -> torch.Tensor:
    """(..., Tf, 4): the cubic with p(0) = p0, p'(0) = v0, p(T) = p1, p'(T) = v1, T = Tf dt,
    sampled at t_1..t_Tf (positions and their exact derivatives)."""
    T = tf * dt
    s = (_times(tf, dt, p0) / T)[:, None]  # (Tf, 1) in (0, 1]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    P0, V0, P1, V1 = (x[..., None, :] for x in (p0, v0, p1, v1))
    pos = h00 * P0 + h10 * T * V0 + h01 * P1 + h11 * T * V1
    vel = (d00 * P0 + d10 * T * V0 + d01 * P1 + d11 * T * V1) / T
    return torch.cat([pos, vel], -1)


def reference_futures(ego_now: torch.Tensor, goal: torch.Tensor, agents_now: torch.Tensor, tf: int,
                      dt: float = DT) -> torch.Tensor:
    """(B, 1 + A, Tf, 4): the ego's Hermite curve to its goal state, each agent's constant
    velocity. ego_now (B, 4) and agents_now (B, A, 4) states (x, y, vx, vy); goal (B, 6)
    :class:`~flowplan.data.features.GoalChannel` (x, y, cos, sin, vx, vy)."""
    ego = hermite(ego_now[:, :2], ego_now[:, 2:4], goal[:, 0:2], goal[:, 4:6], tf, dt)
    agents = constant_velocity(agents_now[..., :2], agents_now[..., 2:4], tf, dt)
    return torch.cat([ego[:, None], agents], 1)
