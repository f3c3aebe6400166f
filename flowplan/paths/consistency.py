"""The Karras noise schedule of the consistency baseline (Song et al. 2023) and
its training pairs.

Noise level sigma runs from sigma_max (noise) to sigma_min (data) in the
variance-exploding form x_sigma = x0 + sigma z. The network sees
x_sigma / sqrt(1 + sigma^2) -- exactly the variance-preserving x_tau of the
diffusion baseline with abar = 1 / (1 + sigma^2) (unit-std data) -- and the
flow-convention time of that tau (:func:`flow_time`), so a consistency model can
start from the diffusion baseline's weights: at initialisation it *is* that
denoiser (consistency tuning, Geng et al. 2024, "Consistency models made easy").
"""

from __future__ import annotations

import torch

from flowplan.paths.diffusion import COSINE_S, flow_time as diffusion_flow_time, tau_of_alpha_bar


def karras_sigmas(n: int, sigma_min: float = 0.002, sigma_max: float = 80.0, rho: float = 7.0) -> torch.Tensor:
    """(n,) descending: sigma_i = (smax^(1/rho) + i / (n - 1) (smin^(1/rho) - smax^(1/rho)))^rho."""
    if n < 2:
        raise ValueError("need n >= 2")
    i = torch.arange(n, dtype=torch.float64)
    a, b = sigma_max ** (1 / rho), sigma_min ** (1 / rho)
    return (a + i / (n - 1) * (b - a)) ** rho


def flow_time(sigma: torch.Tensor, schedule_s: float = COSINE_S) -> torch.Tensor:
    """Network time for noise level sigma: the flow time (0 noise, 1 data) of the cosine-schedule
    diffusion time with the same signal fraction, abar = 1 / (1 + sigma^2)."""
    s = torch.as_tensor(sigma, dtype=torch.float64)
    return diffusion_flow_time(tau_of_alpha_bar(1.0 / (1.0 + s**2), schedule_s))


def boundary_scales(sigma: torch.Tensor, sigma_min: float = 0.002, sigma_skip: float = 0.02,
                    sigma_data: float = 1.0):
    """(c_skip, c_out, c_in) of f = c_skip x + c_out G(c_in x), G an x0-predictor:
    c_skip = sigma_skip^2 / ((sigma - sigma_min)^2 + sigma_skip^2), c_out = 1 - c_skip, so f is the
    identity at sigma_min and ~G above a few sigma_skip; c_in = 1 / sqrt(sigma^2 + sigma_data^2)."""
    s = torch.as_tensor(sigma, dtype=torch.float64)
    c_skip = sigma_skip**2 / ((s - sigma_min) ** 2 + sigma_skip**2)
    c_in = 1.0 / torch.sqrt(s**2 + sigma_data**2)
    return c_skip, 1.0 - c_skip, c_in


def pair_sigma(sigma: torch.Tensor, stage: int, sigma_min: float = 0.002, q: float = 2.0,
               k: float = 8.0) -> torch.Tensor:
    """The lower noise level r of a consistency-training pair (sigma, r), shrinking with the
    training stage (Geng et al. 2024): r = sigma (1 - n(sigma) / q^stage), n = 1 + k sigmoid(-sigma),
    clamped to sigma_min. Stage 0 gives r = sigma_min everywhere, i.e. plain denoising."""
    s = torch.as_tensor(sigma, dtype=torch.float64)
    n = 1.0 + k * torch.sigmoid(-s)
    return (s * (1.0 - n / q**stage)).clamp_min(sigma_min)


def sampling_sigmas(steps: int = 4, sigma_min: float = 0.002, sigma_max: float = 80.0, rho: float = 7.0,
                    grid: int = 40) -> torch.Tensor:
    """The ``steps`` noise levels of multistep sampling: evenly spaced indices of a
    ``grid``-point Karras schedule, starting at sigma_max (80, 16.8, 2.24, 0.18 for 4 of 40)."""
    sig = karras_sigmas(grid, sigma_min, sigma_max, rho)
    idx = torch.linspace(0, grid - 1, steps + 1)[:-1].round().long()
    return sig[idx]
