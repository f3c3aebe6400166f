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


#: the multiple to which :func:`row_bucket` rounds a bf16 GEMM's row count on the CPU
ROW_BUCKET = 64


def row_bucket(x: torch.Tensor) -> int:
    """The multiple to which the row count of the GEMMs that ``x`` feeds should be rounded up:
    :data:`ROW_BUCKET` where they run in bfloat16 on the CPU (``x`` bf16, or bf16 autocast on),
    else 1. oneDNN compiles a bf16 GEMM kernel for every new shape -- ~4 ms for a 700 x 256 x
    768 product that then takes 0.4 ms (fp32 through MKL has no such cost) -- and the number of
    valid tokens or points changes from tick to tick, so without rounding nearly every tick paid
    it (docs/planner.md). Not while tracing: a trace fixes its shapes anyway."""
    if x.device.type != "cpu" or torch.jit.is_tracing():
        return 1
    bf16 = x.dtype == torch.bfloat16 or (torch.is_autocast_enabled("cpu")
                                         and torch.get_autocast_dtype("cpu") == torch.bfloat16)
    return ROW_BUCKET if bf16 else 1
