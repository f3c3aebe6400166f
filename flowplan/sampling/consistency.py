"""Multistep consistency-model sampling (Song et al. 2023) on the Karras levels of
:mod:`flowplan.paths.consistency`.

A *consistency function* is ``f(x, sigma, index) -> x0_hat`` with the boundary
condition f(x, sigma_min) = x built in (:func:`~flowplan.paths.consistency.boundary_scales`).
Every call is one NFE.
"""

from __future__ import annotations

import math
from typing import Callable

import torch

from flowplan.paths.consistency import flow_time
from flowplan.paths.diffusion import COSINE_S
from flowplan.sampling.flow import SampleResult

ConsistencyFn = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]


def consistency_sample(f: ConsistencyFn, z: torch.Tensor, sigmas: torch.Tensor, sigma_min: float = 0.002,
                       generator: torch.Generator | None = None, schedule_s: float = COSINE_S) -> SampleResult:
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
    times = flow_time(torch.cat([sigmas, torch.tensor([sigma_min], dtype=torch.float64)]), schedule_s)
    return SampleResult(x0, torch.full((b,), len(sigmas), dtype=torch.int64), [times.clone() for _ in range(b)])
