"""DDPM (ancestral) and DDIM samplers on the cosine schedule of
:mod:`flowplan.paths.diffusion`.

A *denoiser* is ``denoise(x, tau, index) -> x0_hat`` (the baselines predict the
clean sample x0, see :class:`flowplan.model.baselines.DiffusionNet`); tau is
diffusion time (1 noise, 0 data). Every call is one NFE.
"""

from __future__ import annotations

import math
from typing import Callable

import torch

from flowplan.paths.diffusion import alpha_bar
from flowplan.sampling.flow import SampleResult

Denoiser = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def _run(denoise: Denoiser, x_t: torch.Tensor, steps: int, eta: float, generator, noise=None) -> SampleResult:
    if steps < 1:
        raise ValueError("steps must be >= 1")
    b = x_t.shape[0]
    idx = torch.arange(b, device=x_t.device)
    taus = torch.linspace(1.0, 0.0, steps + 1, dtype=torch.float64)
    x = x_t.clone()
    for k in range(steps):
        t, s = taus[k], taus[k + 1]
        x0 = denoise(x, torch.full((b,), float(t), dtype=x.dtype, device=x.device), idx)
        at, as_ = alpha_bar(t), alpha_bar(s)
        eps = (x - math.sqrt(float(at)) * x0) / math.sqrt(max(1.0 - float(at), 1e-12))
        if float(as_) >= 1.0:  # the last step lands on the data: x = x0
            x = x0
            continue
        var = (1 - as_) / (1 - at) * (1 - at / as_) if float(at) < 1 else torch.tensor(0.0, dtype=torch.float64)
        sigma = eta * math.sqrt(max(float(var), 0.0))
        z = noise[k] if noise is not None else torch.randn(x.shape, generator=generator, device=x.device,
                                                            dtype=x.dtype)
        x = math.sqrt(float(as_)) * x0 + math.sqrt(max(1.0 - float(as_) - sigma**2, 0.0)) * eps + sigma * z
    grid = taus.clone()
    return SampleResult(x, torch.full((b,), steps, dtype=torch.int64), [1.0 - grid for _ in range(b)])


def ddpm(denoise: Denoiser, x_t: torch.Tensor, steps: int, generator: torch.Generator | None = None,
         noise=None) -> SampleResult:
    """Ancestral DDPM sampling in ``steps`` steps from tau = 1: each step draws from the
    posterior q(x_s | x_t, x0_hat). ``noise``: optional list of per-step noise tensors."""
    return _run(denoise, x_t, steps, 1.0, generator, noise)


def ddim(denoise: Denoiser, x_t: torch.Tensor, steps: int = 4, eta: float = 0.0,
         generator: torch.Generator | None = None, noise=None) -> SampleResult:
    """DDIM (Song et al.): deterministic for eta = 0; eta = 1 is DDPM."""
    return _run(denoise, x_t, steps, eta, generator, noise)


def posterior_mean(x_t: torch.Tensor, x0: torch.Tensor, t: float, s: float) -> torch.Tensor:
    """DDPM's posterior mean E[x_s | x_t, x0] (the path DDPM follows with its noise removed)."""
    at, as_ = float(alpha_bar(t)), float(alpha_bar(s))
    a_ts = at / as_
    c0 = math.sqrt(as_) * (1 - a_ts) / (1 - at)
    ct = math.sqrt(a_ts) * (1 - as_) / (1 - at)
    return c0 * x0 + ct * x_t
