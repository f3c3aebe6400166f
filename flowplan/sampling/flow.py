"""Fixed-step Euler / Heun and the variance-adaptive Euler of the paper.

Time convention: t = 0 noise, t = 1 data. A *field* is a callable
``field(z, t, index) -> v`` or ``-> (v, log_sigma)`` where ``z`` is (N, ...)
for the N samples still integrating, ``t`` is (N,) and ``index`` (N,) their
positions in the full batch (so the caller can pick each sample's context).
Every call is one function evaluation (NFE) for each of those N samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from flowplan.paths.flow import expand_time

Field = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], object]


@dataclass(frozen=True)
class SampleResult:
    """z: (B, ...) the integrated samples at t = 1; nfe: (B,) int64 evaluations per
    sample; times: per sample, the (nfe + 1,) float64 times visited (0 ... 1)."""

    z: torch.Tensor
    nfe: torch.Tensor
    times: list[torch.Tensor]


def _velocity(out) -> tuple[torch.Tensor, torch.Tensor | None]:
    if isinstance(out, tuple):
        return out[0], out[1]
    return out, None


def _fixed_steps(field: Field, z0: torch.Tensor, steps: int, heun_step: bool) -> SampleResult:
    """K equal steps of 1 / K from noise: Euler (1 evaluation per step) or Heun (2)."""
    if steps < 1:
        raise ValueError("steps must be >= 1")
    b = z0.shape[0]
    idx = torch.arange(b, device=z0.device)
    z = z0.clone()
    dt = 1.0 / steps
    for k in range(steps):
        t = torch.full((b,), k * dt, device=z0.device, dtype=z0.dtype)
        v, _ = _velocity(field(z, t, idx))
        if heun_step:
            v2, _ = _velocity(field(z + dt * v, t + dt, idx))
            v = 0.5 * (v + v2)
        z = z + dt * v
    grid = torch.linspace(0, 1, steps + 1, dtype=torch.float64)
    per_step = 2 if heun_step else 1
    return SampleResult(z, torch.full((b,), per_step * steps, dtype=torch.int64), [grid.clone() for _ in range(b)])


def euler(field: Field, z0: torch.Tensor, steps: int) -> SampleResult:
    """Euler-K: ``steps`` equal steps of 1 / K."""
    return _fixed_steps(field, z0, steps, heun_step=False)


def heun(field: Field, z0: torch.Tensor, steps: int) -> SampleResult:
    """Heun (explicit trapezoid): 2 evaluations per step."""
    return _fixed_steps(field, z0, steps, heun_step=True)


def adaptive_euler(field: Field, z0: torch.Tensor, *, eta: float = 0.1, eps_min: float = 0.01,
                   max_nfe: int = 200) -> SampleResult:
    """Variance-adaptive Euler (paper eq. step_size): eps_t = clip(eta / sigma, eps_min, 1 - t),
    per sample, with sigma = exp(log_sigma) from the same evaluation as v. Samples that
    reach t = 1 stop; the field is called only for the others. ``max_nfe`` bounds the
    loop (a last step then jumps to t = 1)."""
    if not (eta > 0 and 0 < eps_min <= 1):
        raise ValueError("need eta > 0 and 0 < eps_min <= 1")
    b = z0.shape[0]
    z = z0.clone()
    t = torch.zeros(b, dtype=torch.float64, device=z0.device)
    nfe = torch.zeros(b, dtype=torch.int64)
    times: list[list[float]] = [[0.0] for _ in range(b)]
    active = torch.arange(b, device=z0.device)
    while len(active):
        v, log_sigma = _velocity(field(z[active], t[active].to(z0.dtype), active))
        if log_sigma is None:
            raise ValueError("adaptive_euler needs a field that returns (v, log_sigma)")
        sigma = log_sigma.double().exp()
        eps = torch.minimum(torch.clamp(eta / sigma, min=eps_min), 1.0 - t[active])
        last = nfe[active.cpu()] + 1 >= max_nfe
        eps = torch.where(last.to(eps.device), 1.0 - t[active], eps)
        z[active] = z[active] + expand_time(eps, v) * v
        t[active] = t[active] + eps
        nfe[active.cpu()] += 1
        done = t[active] >= 1.0 - 1e-12
        for i, ti in zip(active.tolist(), t[active].tolist()):
            times[i].append(min(ti, 1.0))
        active = active[~done]
    return SampleResult(z, nfe, [torch.tensor(x, dtype=torch.float64) for x in times])
