"""Lower-precision copies of a network's layers for inference (the bf16 speed paths of
:mod:`flowplan.planner.backends`)."""

from __future__ import annotations

import copy

import torch
from torch import nn


def cast_copy(module: nn.Module, kinds: tuple[type, ...], dtype: torch.dtype = torch.bfloat16,
              extra: tuple[str, ...] = ()) -> nn.Module:
    """An eval-mode copy of ``module`` whose submodules of ``kinds`` hold their weight and bias in
    ``dtype`` (cast once, frozen), and whose parameters named in ``extra`` (on any submodule)
    too; every other parameter keeps its dtype. The original is not changed."""
    out = copy.deepcopy(module).eval()
    for m in out.modules():
        names = (("weight", "bias") if isinstance(m, kinds) else ()) + extra
        for name in names:
            p = getattr(m, name, None)
            if isinstance(p, nn.Parameter):
                setattr(m, name, nn.Parameter(p.detach().to(dtype), requires_grad=False))
    return out
