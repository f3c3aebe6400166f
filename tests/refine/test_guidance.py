"""Gradient-guided constraint enforcement (the consistency-guided baseline) on closed-form cases."""

from dataclasses import replace

import numpy as np

from flowplan.refine import violations
from flowplan.refine.guidance import GuidanceConfig, guide


def test_guidance_reduces_the_constraint_violation():
    rng = np.random.default_rng(0)
    t = np.arange(1, 81) * 0.1
    plan = np.stack([10 * t, np.zeros(80)], 1) + rng.normal(0, 0.2, (80, 2))
    goal = np.array([80.0, 0.0])
    before = violations(np.vstack([np.zeros(2), plan]), 0.1, 6.0, 0.3)
    out, iters, _ = guide(plan, np.zeros(2), goal, GuidanceConfig(max_iters=40))
    after = violations(np.vstack([np.zeros(2), out]), 0.1, 6.0, 0.3)
    assert iters == 40
    assert after.acc_mean < 0.5 * before.acc_mean and after.omega_mean < before.omega_mean
    assert np.linalg.norm(out[-1] - goal) <= np.linalg.norm(plan[-1] - goal) + 1e-9


def test_covariant_guidance_is_newton_on_a_quadratic_cost():
    """Without the (non-quadratic) kinematic terms the metric is the cost's exact Hessian, so one
    covariant step lands on the closed-form minimiser: every point stays, the end moves to
    (w_goal g + w_track / T p_T) / (w_goal + w_track / T)."""
    rng = np.random.default_rng(1)
    plan = np.cumsum(rng.normal(1.0, 0.3, (80, 2)), 0)
    goal = plan[-1] + np.array([5.0, -3.0])
    cfg = GuidanceConfig(w_acc=0.0, w_omega=0.0, w_goal=100.0, w_track=100.0, max_iters=1)
    out, iters, _ = guide(plan, np.zeros(2), goal, cfg)
    want = plan.copy()
    want[-1] = (100.0 * goal + 100.0 / 80 * plan[-1]) / (100.0 + 100.0 / 80)
    assert iters == 1 and np.allclose(out, want, atol=1e-8)
    out2, iters2, _ = guide(plan, np.zeros(2), goal, replace(cfg, max_iters=5))
    assert iters2 == 1 and np.allclose(out2, want, atol=1e-8)  # then stationary: it stops


def test_covariant_guidance_beats_fixed_steps_at_equal_iterations():
    """Six covariant steps against six Adam steps (lr 0.05 m) on the same cost: the covariant
    ones bring the goal error and the acceleration excess down far more."""
    import torch

    from flowplan.refine.guidance import constraint_cost

    rng = np.random.default_rng(0)
    t = np.arange(1, 81) * 0.1
    plan = np.stack([10 * t, np.zeros(80)], 1) + rng.normal(0, 0.2, (80, 2))
    goal = np.array([86.0, 4.0])
    cfg = GuidanceConfig(max_iters=6)
    base = torch.as_tensor(plan)
    var = base.clone().requires_grad_(True)
    opt = torch.optim.Adam([var], lr=0.05)
    for _ in range(6):
        opt.zero_grad()
        constraint_cost(torch.cat([torch.zeros(1, 2, dtype=base.dtype), var]), torch.as_tensor(goal), cfg,
                        base).backward()
        opt.step()
    res = {"covariant": guide(plan, np.zeros(2), goal, cfg)[0], "adam": var.detach().numpy()}
    err = {k: np.linalg.norm(v[-1] - goal) for k, v in res.items()}
    acc = {k: violations(np.vstack([np.zeros(2), v]), 0.1, 6.0, 0.3).acc_mean for k, v in res.items()}
    assert err["covariant"] < 0.2 * err["adam"] and acc["covariant"] < acc["adam"]
