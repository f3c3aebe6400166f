"""Diffusion and consistency samplers and the guidance step on closed-form cases."""

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from flowplan.refine import violations
from flowplan.refine.guidance import GuidanceConfig, guide
from flowplan.sampling.consistency import (boundary_scales, consistency_sample, flow_time, karras_sigmas,
                                           pair_sigma, sampling_sigmas)
from flowplan.sampling.diffusion import alpha_bar, ddim, ddpm, posterior_mean, tau_of_alpha_bar
from flowplan.sampling.diffusion import flow_time as diffusion_flow_time


def test_cosine_schedule_ends():
    assert float(alpha_bar(torch.tensor(0.0))) == pytest.approx(1.0)
    assert float(alpha_bar(torch.tensor(1.0))) == pytest.approx(0.0, abs=1e-9)
    taus = torch.linspace(0, 1, 11)
    assert torch.all(torch.diff(alpha_bar(taus)) <= 0)
    assert torch.equal(diffusion_flow_time(torch.tensor([1.0, 0.0])), torch.tensor([0.0, 1.0]))


def test_point_mass_data_is_reached_exactly_by_every_diffusion_sampler():
    c = torch.tensor([[1.5, -2.0, 0.25]])
    x0_of = lambda x, t, i: c.expand_as(x)  # noqa: E731  the exact denoiser of a point mass at c
    xT = torch.randn(4, 3, generator=torch.Generator().manual_seed(0))
    for res in (ddpm(x0_of, xT, 10, torch.Generator().manual_seed(1)), ddim(x0_of, xT, 4)):
        assert torch.allclose(res.z, c.expand(4, 3), atol=1e-6)
    assert ddpm(x0_of, xT, 20, torch.Generator().manual_seed(1)).nfe.tolist() == [20] * 4


def test_ddim_with_eta_one_is_ddpm_and_ddpm_without_noise_follows_the_posterior_mean():
    # a Gaussian data model N(m, 1) has the exact denoiser E[x0 | x_t] = m + sqrt(abar)(x_t - sqrt(abar) m)
    m = torch.tensor([0.7, -0.3])

    def denoise(x, t, i):
        a = float(alpha_bar(t[0]))
        return m + math.sqrt(a) * (x - math.sqrt(a) * m)

    steps = 10
    g = torch.Generator().manual_seed(3)
    noise = [torch.randn(5, 2, generator=g) for _ in range(steps)]
    xT = torch.randn(5, 2, generator=g)
    a = ddpm(denoise, xT, steps, noise=noise).z
    b = ddim(denoise, xT, steps, eta=1.0, noise=noise).z
    assert torch.allclose(a, b, atol=1e-6)
    # with zero noise DDPM's path is the chain of posterior means
    zero = [torch.zeros(5, 2) for _ in range(steps)]
    x = xT.clone()
    taus = torch.linspace(1, 0, steps + 1, dtype=torch.float64)
    for k in range(steps - 1):
        x = posterior_mean(x, denoise(x, torch.full((5,), float(taus[k])), None), float(taus[k]), float(taus[k + 1]))
    last = denoise(x, torch.full((5,), float(taus[steps - 1])), None)
    assert torch.allclose(ddpm(denoise, xT, steps, noise=zero).z, last.float(), atol=1e-5)


def test_karras_schedule_and_time_map():
    s = karras_sigmas(5, 0.002, 80.0, 7.0)
    assert float(s[0]) == pytest.approx(80.0) and float(s[-1]) == pytest.approx(0.002)
    mid = (80.0 ** (1 / 7) + 0.5 * (0.002 ** (1 / 7) - 80.0 ** (1 / 7))) ** 7
    assert float(s[2]) == pytest.approx(mid)
    # network time = flow time of the cosine-schedule tau with abar = 1 / (1 + sigma^2)
    sig = torch.tensor([0.002, 0.18, 1.0, 2.24, 16.8, 80.0], dtype=torch.float64)
    t = flow_time(sig)
    assert torch.allclose(alpha_bar(1.0 - t), 1.0 / (1.0 + sig**2), rtol=1e-9, atol=1e-12)
    assert torch.all(torch.diff(t) < 0) and float(t[0]) > 0.999 and float(t[-1]) < 0.01
    assert torch.allclose(tau_of_alpha_bar(alpha_bar(torch.linspace(0, 1, 11))), torch.linspace(0, 1, 11).double(),
                          atol=1e-6)
    c_skip, c_out, c_in = boundary_scales(sig, 0.002, 0.02, 1.0)
    assert float(c_skip[0]) == pytest.approx(1.0) and float(c_out[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(c_skip[1]) == pytest.approx(0.02**2 / (0.178**2 + 0.02**2))  # ~G from the 4th sampling level up
    assert torch.allclose(c_in, 1.0 / torch.sqrt(1.0 + sig**2))
    four = sampling_sigmas(4)
    assert len(four) == 4 and float(four[0]) == pytest.approx(80.0) and torch.all(torch.diff(four) < 0)


def test_pair_schedule_halves_the_gap_per_stage():
    sig = torch.tensor([0.01, 0.5, 2.0, 40.0], dtype=torch.float64)
    assert torch.equal(pair_sigma(sig, 0), torch.full((4,), 0.002, dtype=torch.float64))  # stage 0: denoising
    n = 1.0 + 8.0 * torch.sigmoid(-sig)
    for stage in (1, 3, 6):
        r = pair_sigma(sig, stage)
        want = (sig * (1 - n / 2.0**stage)).clamp_min(0.002)
        assert torch.allclose(r, want) and torch.all(r < sig) and torch.all(r >= 0.002)
    gap3, gap4 = sig - pair_sigma(sig, 3), sig - pair_sigma(sig, 4)
    assert torch.allclose(gap4[2:], gap3[2:] / 2)  # where no clamp applies


def test_consistency_sampler_calls_f_at_the_schedule():
    seen = []
    c = torch.tensor([2.0, -1.0])

    def f(x, sigma, i):
        seen.append(float(sigma[0]))
        return c.expand_as(x)

    sig = sampling_sigmas(4)
    res = consistency_sample(f, torch.randn(3, 2), sig, generator=torch.Generator().manual_seed(0))
    assert seen == pytest.approx(sig.tolist())
    assert torch.allclose(res.z, c.expand(3, 2)) and res.nfe.tolist() == [4, 4, 4]
    assert torch.allclose(res.times[0], flow_time(torch.cat([sig, torch.tensor([0.002], dtype=torch.float64)])))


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
    _, iters, _ = guide(plan, np.zeros(2), goal, GuidanceConfig(max_iters=1000, time_budget_ms=1.0))
    assert iters < 1000  # the time budget caps it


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
    rng = np.random.default_rng(0)
    t = np.arange(1, 81) * 0.1
    plan = np.stack([10 * t, np.zeros(80)], 1) + rng.normal(0, 0.2, (80, 2))
    goal = np.array([86.0, 4.0])
    res = {opt: guide(plan, np.zeros(2), goal, GuidanceConfig(optimizer=opt, max_iters=6))[0]
           for opt in ("covariant", "adam")}
    err = {k: np.linalg.norm(v[-1] - goal) for k, v in res.items()}
    acc = {k: violations(np.vstack([np.zeros(2), v]), 0.1, 6.0, 0.3).acc_mean for k, v in res.items()}
    assert err["covariant"] < 0.2 * err["adam"] and acc["covariant"] < acc["adam"]
