"""Diffusion and consistency samplers and the guidance step on closed-form cases."""

import math

import numpy as np
import pytest
import torch

from flowplan.refine import violations
from flowplan.refine.guidance import GuidanceConfig, guide
from flowplan.sampling.consistency import (boundary_scales, consistency_sample, flow_time, karras_sigmas,
                                           sampling_sigmas)
from flowplan.sampling.diffusion import alpha_bar, ddim, ddpm, posterior_mean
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
    assert float(flow_time(torch.tensor(80.0))) == pytest.approx(0.0)
    assert float(flow_time(torch.tensor(0.002))) == pytest.approx(1.0)
    c_skip, c_out, _ = boundary_scales(torch.tensor(0.002))
    assert float(c_skip) == pytest.approx(1.0) and float(c_out) == pytest.approx(0.0, abs=1e-8)
    four = sampling_sigmas(4)
    assert len(four) == 4 and float(four[0]) == pytest.approx(80.0) and torch.all(torch.diff(four) < 0)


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
    assert res.times[0][0] == pytest.approx(0.0) and res.times[0][-1] == pytest.approx(1.0)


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
