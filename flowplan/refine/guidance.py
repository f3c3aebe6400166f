"""Gradient-guided constraint enforcement of the consistency baseline (after Li et
al.): a few gradient steps on the ego plan that lower the goal error and the
acceleration / yaw-rate excess while staying near the sampled plan. The steps are
covariant (preconditioned by the cost's quadratic part, as CHOMP does), so a goal
pull reshapes the whole plan. The iteration count is capped, as the paper caps it to match the
flow planner's runtime."""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from flowplan.core.constants import DT, PAPER_LIMITS


@dataclass(frozen=True)
class GuidanceConfig:
    dt: float = DT
    a_lim: float = PAPER_LIMITS.a_lim
    w_lim: float = PAPER_LIMITS.w_lim
    w_goal: float = 100.0
    w_acc: float = 1.0
    w_omega: float = 1.0
    #: mean squared distance to the sampled plan (as the QP's tracking term): keeps the guided plan
    #: the model's; without it the covariant steps slid whole plans along the velocity direction
    w_track: float = 100.0
    #: covariant iterations per plan (0.6-0.9 ms each in bench_guidance, docs/baselines.md); a
    #: count, not a time budget, so seeded plans stay bit-identical
    max_iters: int = 3
    min_speed: float = PAPER_LIMITS.min_speed


def constraint_cost(p: torch.Tensor, goal: torch.Tensor | None, cfg: GuidanceConfig,
                    ref: torch.Tensor | None = None) -> torch.Tensor:
    """p (T + 1, 2) with p_0 first: w_goal x goal error^2 + w_acc / w_omega x the mean squared excess of |alpha| / |omega|
    (central differences as :mod:`flowplan.refine.kinematics`; omega only where moving)
    + w_track x the mean squared distance of p_1..p_T to ``ref`` (T, 2) when given."""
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
    if ref is not None and cfg.w_track > 0:
        cost = cost + cfg.w_track * (p[1:] - ref).pow(2).sum(1).mean()
    return cost


def covariant_metric(t: int, cfg: GuidanceConfig) -> torch.Tensor:
    """(T, T) SPD metric: the Hessian of ``constraint_cost``'s quadratic parts -- goal, tracking, and
    the acceleration term as if every step were past the limit: 2 w_goal e e^T + 2 w_track I / T
    + 2 w_acc K^T K / ((T - 1) dt^4); K the second difference of p_1..p_T after the fixed p_0."""
    k = torch.zeros(t - 1, t, dtype=torch.float64)
    for r in range(t - 1):  # row r: p_{r+2} - 2 p_{r+1} + p_r on columns 0..T-1 = p_1..p_T
        k[r, r + 1], k[r, r] = 1.0, -2.0
        if r > 0:
            k[r, r - 1] = 1.0
    a = 2 * cfg.w_acc * k.T @ k / ((t - 1) * cfg.dt**4)
    a[-1, -1] += 2 * cfg.w_goal
    return a + (2 * cfg.w_track / t + 1e-9 * float(a.diagonal().mean())) * torch.eye(t, dtype=torch.float64)


def guide(plan: np.ndarray, current: np.ndarray, goal: np.ndarray | None = None,
          cfg: GuidanceConfig = GuidanceConfig()) -> tuple[np.ndarray, int, float]:
    """(refined (T, 2), iterations run, ms) for a (T, 2) plan after ``current``: covariant
    gradient steps in the metric of the cost's quadratic part (goal + tracking + squared
    acceleration), d = -A^-1 grad with backtracking (CHOMP's covariant gradient, Ratliff et al.
    2009): a goal pull bends the whole plan smoothly instead of moving its last point. (On 60
    validation plans 6 Adam / L-BFGS steps moved the goal error 10.9 -> 10.6 / 9.9 m, 6 covariant
    steps -> 0.3 m; benchmarks/bench_guidance.py measured them before they were dropped.)"""
    t0 = time.perf_counter()
    cur = torch.as_tensor(np.asarray(current, np.float64)).reshape(1, 2)
    base = torch.as_tensor(np.asarray(plan, np.float64))
    g = None if goal is None else torch.as_tensor(np.asarray(goal, np.float64)[:2])
    return _covariant(cur, base, g, cfg, t0)


@lru_cache(maxsize=8)
def _metric_factor(t: int, cfg: GuidanceConfig) -> torch.Tensor:
    return torch.linalg.cholesky(covariant_metric(t, cfg))


def _covariant(cur: torch.Tensor, base: torch.Tensor, g: torch.Tensor | None, cfg: GuidanceConfig,
               t0: float) -> tuple[np.ndarray, int, float]:
    """Covariant gradient descent: x <- x - s A^-1 grad, s = 1, 1/2, ... until the cost drops (Armijo)."""
    chol = _metric_factor(len(base), cfg)
    x = base.clone()

    def cost_grad(y: torch.Tensor):
        y = y.detach().requires_grad_(True)
        c = constraint_cost(torch.cat([cur, y]), g, cfg, base)
        (gr,) = torch.autograd.grad(c, y)
        return float(c.detach()), gr

    cost, grad = cost_grad(x)
    it = 0  # steps taken; stops early at a stationary point or when no step length lowers the cost
    while it < cfg.max_iters:
        d = -torch.cholesky_solve(grad, chol)
        slope = float((grad * d).sum())
        if slope > -1e-12:
            break
        step, accepted = 1.0, False
        for _ in range(8):
            y = x + step * d
            with torch.no_grad():
                c = float(constraint_cost(torch.cat([cur, y]), g, cfg, base))
            if c <= cost + 1e-4 * step * slope:
                accepted = True
                break
            step *= 0.5
        if not accepted:
            break
        x, it = y, it + 1
        cost, grad = cost_grad(x)
    return x.numpy().copy(), it, (time.perf_counter() - t0) * 1e3
