"""Diffusion and consistency samplers on closed-form cases."""

import math

import pytest
import torch

from flowplan.paths.consistency import flow_time, sampling_sigmas
from flowplan.paths.diffusion import alpha_bar
from flowplan.sampling.consistency import consistency_sample
from flowplan.sampling.diffusion import ddim, ddpm, posterior_mean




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






