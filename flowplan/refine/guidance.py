"""Gradient-guided constraint enforcement of the consistency baseline (after Li et
al.): a few gradient steps on the ego plan that lower the goal error and the
acceleration / yaw-rate excess. The iteration count is capped (and optionally a
time budget), as the paper caps it to match the flow planner's runtime."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class GuidanceConfig:
    dt: float = 0.1
    a_lim: float = 6.0
    w_lim: float = 0.3
    w_goal: float = 1.0
    w_acc: float = 1.0
    w_omega: float = 10.0
    lr: float = 0.05  # Adam step, metres
    #: 6 iterations (~0.6 ms each on the 2-core machine) cost about what the flow planner's QP
    #: costs per trajectory (~3.5 ms), so both methods spend the same time after sampling
    max_iters: int = 6
    time_budget_ms: float | None = None  # stop early when spent
    min_speed: float = 0.5


def constraint_cost(p: torch.Tensor, goal: torch.Tensor | None, cfg: GuidanceConfig) -> torch.Tensor:
    """p (T + 1, 2) with p_0 first: goal error^2 + mean squared excess of |alpha| and |omega|
    (central differences as :mod:`flowplan.refine.kinematics`; omega only where moving)."""
    dt = cfg.dt
    v = (p[2:] - p[:-2]) / (2 * dt)
    a = (p[2:] - 2 * p[1:-1] + p[:-2]) / dt**2
    speed = v.norm(dim=1)
    moving = (speed >= cfg.min_speed).detach()
    s = speed.clamp_min(cfg.min_speed)
    alpha = (a * v).sum(1) / s
    omega = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / s**2
    acc = torch.relu(alpha.abs() - cfg.a_lim).pow(2).mean()
    om = (torch.relu(omega.abs() - cfg.w_lim).pow(2) * moving).sum() / moving.sum().clamp_min(1)
    cost = cfg.w_acc * acc + cfg.w_omega * om
    if goal is not None:
        cost = cost + cfg.w_goal * (p[-1] - goal).pow(2).sum()
    return cost


def guide(plan: np.ndarray, current: np.ndarray, goal: np.ndarray | None = None,
          cfg: GuidanceConfig = GuidanceConfig()) -> tuple[np.ndarray, int, float]:
    """(refined (T, 2), iterations run, ms) for a (T, 2) plan after ``current``."""
    t0 = time.perf_counter()
    cur = torch.as_tensor(np.asarray(current, np.float64)).reshape(1, 2)
    x = torch.tensor(np.asarray(plan, np.float64), requires_grad=True)
    g = None if goal is None else torch.as_tensor(np.asarray(goal, np.float64)[:2])
    opt = torch.optim.Adam([x], lr=cfg.lr)
    it = 0
    for it in range(1, cfg.max_iters + 1):
        opt.zero_grad()
        cost = constraint_cost(torch.cat([cur, x]), g, cfg)
        cost.backward()
        opt.step()
        if cfg.time_budget_ms is not None and (time.perf_counter() - t0) * 1e3 >= cfg.time_budget_ms:
            break
    return x.detach().numpy().copy(), it, (time.perf_counter() - t0) * 1e3
