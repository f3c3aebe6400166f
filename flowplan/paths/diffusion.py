"""The continuous cosine noise schedule of the diffusion baselines (Nichol & Dhariwal).

Diffusion time tau runs from 1 (pure noise) to 0 (data), the reverse of the
flow time used everywhere else; :func:`flow_time` converts at the network
boundary, and only the diffusion baselines use tau.

    x_tau = sqrt(abar(tau)) x0 + sqrt(1 - abar(tau)) eps,
    abar(tau) = cos^2(pi/2 (tau + s) / (1 + s)) / cos^2(pi/2 s / (1 + s))   (Nichol & Dhariwal)
"""

from __future__ import annotations

import math

import torch

COSINE_S = 0.008


def alpha_bar(tau: torch.Tensor, s: float = COSINE_S) -> torch.Tensor:
    """abar(tau) of the cosine schedule: 1 at tau = 0 (data), 0 at tau = 1 (noise)."""
    tau = tau.double() if isinstance(tau, torch.Tensor) else torch.tensor(tau, dtype=torch.float64)
    f = torch.cos((tau + s) / (1 + s) * math.pi / 2) ** 2
    return (f / math.cos(s / (1 + s) * math.pi / 2) ** 2).clamp(0.0, 1.0)


def tau_of_alpha_bar(abar: torch.Tensor, s: float = COSINE_S) -> torch.Tensor:
    """Inverse of :func:`alpha_bar`: the diffusion time whose abar is ``abar`` (float64)."""
    a = torch.as_tensor(abar, dtype=torch.float64).clamp(0.0, 1.0)
    c = math.cos(s / (1 + s) * math.pi / 2)
    return ((1 + s) * 2 / math.pi * torch.acos((a.sqrt() * c).clamp(-1.0, 1.0)) - s).clamp(0.0, 1.0)


def flow_time(tau: torch.Tensor) -> torch.Tensor:
    """The U-Net's time input (flow convention: 0 noise, 1 data) for diffusion time tau."""
    return 1.0 - tau
