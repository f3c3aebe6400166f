"""Consistency-model sampling on a Karras noise schedule (Song et al. 2023).

Noise level sigma runs from sigma_max (noise) to sigma_min (data); the network
sees the flow-convention time of :func:`flow_time` (0 at sigma_max, 1 at
sigma_min), converted only here and at the network boundary. A *consistency
function* is ``f(x, sigma, index) -> x0_hat`` with the boundary condition
f(x, sigma_min) = x built in (:func:`boundary_scales`). Every call is one NFE.
"""

from __future__ import annotations

import math
from typing import Callable

import torch

from flowplan.sampling.flow import SampleResult

ConsistencyFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def karras_sigmas(n: int, sigma_min: float = 0.002, sigma_max: float = 80.0, rho: float = 7.0) -> torch.Tensor:
    """(n,) descending: sigma_i = (smax^(1/rho) + i / (n - 1) (smin^(1/rho) - smax^(1/rho)))^rho."""
    if n < 2:
        raise ValueError("need n >= 2")
    i = torch.arange(n, dtype=torch.float64)
    a, b = sigma_max ** (1 / rho), sigma_min ** (1 / rho)
    return (a + i / (n - 1) * (b - a)) ** rho


def flow_time(sigma: torch.Tensor, sigma_min: float = 0.002, sigma_max: float = 80.0) -> torch.Tensor:
    """Network time for noise level sigma: log-linear, 0 at sigma_max, 1 at sigma_min."""
    s = torch.as_tensor(sigma, dtype=torch.float64).clamp(sigma_min, sigma_max)
    return 1.0 - (torch.log(s) - math.log(sigma_min)) / (math.log(sigma_max) - math.log(sigma_min))


def boundary_scales(sigma: torch.Tensor, sigma_min: float = 0.002, sigma_data: float = 1.0):
    """(c_skip, c_out, c_in) with c_skip(sigma_min) = 1, c_out(sigma_min) = 0, so that
    f = c_skip x + c_out F(c_in x) is the identity at sigma_min."""
    s = torch.as_tensor(sigma, dtype=torch.float64)
    c_skip = sigma_data**2 / ((s - sigma_min) ** 2 + sigma_data**2)
    c_out = sigma_data * (s - sigma_min) / torch.sqrt(sigma_data**2 + s**2)
    c_in = 1.0 / torch.sqrt(s**2 + sigma_data**2)
    return c_skip, c_out, c_in


def sampling_sigmas(steps: int = 4, sigma_min: float = 0.002, sigma_max: float = 80.0, rho: float = 7.0,
                    grid: int = 40) -> torch.Tensor:
    """The ``steps`` noise levels of multistep sampling: evenly spaced indices of a
    ``grid``-point Karras schedule, starting at sigma_max (80, 16.8, 2.24, 0.18 for 4 of 40)."""
    sig = karras_sigmas(grid, sigma_min, sigma_max, rho)
    idx = torch.linspace(0, grid - 1, steps + 1)[:-1].round().long()
    return sig[idx]


def consistency_sample(f: ConsistencyFn, z: torch.Tensor, sigmas: torch.Tensor, sigma_min: float = 0.002,
                       generator: torch.Generator | None = None) -> SampleResult:
    """Multistep consistency sampling: x = sigma_0 z, x0 = f(x, sigma_0); then for each later
    sigma: x = x0 + sqrt(sigma^2 - sigma_min^2) z', x0 = f(x, sigma)."""
    b = z.shape[0]
    idx = torch.arange(b, device=z.device)
    x = float(sigmas[0]) * z
    x0 = f(x, torch.full((b,), float(sigmas[0]), dtype=z.dtype, device=z.device), idx)
    for s in sigmas[1:]:
        n = torch.randn(z.shape, generator=generator, device=z.device, dtype=z.dtype)
        x = x0 + math.sqrt(max(float(s) ** 2 - sigma_min**2, 0.0)) * n
        x0 = f(x, torch.full((b,), float(s), dtype=z.dtype, device=z.device), idx)
    times = flow_time(torch.cat([sigmas, torch.tensor([sigma_min], dtype=torch.float64)]))
    return SampleResult(x0, torch.full((b,), len(sigmas), dtype=torch.int64), [times.clone() for _ in range(b)])
