"""The straight flow path of rectified flow / flow matching (paper section III-B).

Time convention (everywhere): t = 0 is noise, t = 1 is data; t has shape (B,).

    z_t = (1 - t) z_0 + t z_1,     dz_t/dt = z_1 - z_0   (the regression target)
"""

from __future__ import annotations

import torch


def expand_time(t: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """(B,) -> (B, 1, ..., 1) broadcastable against ``like`` (B, ...), in its dtype."""
    return t.to(like.dtype).view(-1, *([1] * (like.dim() - 1)))


def interpolate(z0: torch.Tensor, z1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """z_t = (1 - t) z_0 + t z_1 for t (B,) and z (B, ...)."""
    tt = expand_time(t, z0)
    return (1 - tt) * z0 + tt * z1


def target_velocity(z0: torch.Tensor, z1: torch.Tensor) -> torch.Tensor:
    """The constant velocity of the straight path, z_1 - z_0."""
    return z1 - z0
