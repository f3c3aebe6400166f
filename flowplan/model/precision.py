"""Lower-precision copies of a network's layers for inference (the bf16 speed paths of
:mod:`flowplan.planner.backends`)."""

from __future__ import annotations

import copy
import functools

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


#: how many row counts a layer keeps a reordered weight for (the least recently used goes first)
PACKS_KEPT = 8


class PackedWeights(dict):
    """Row count -> a weight reordered by oneDNN for GEMMs with that many rows (at most
    :data:`PACKS_KEPT`, the least recently used dropped first). oneDNN's reordered tensors have
    no storage to copy or pickle: a copy starts empty and reorders again when called."""

    def get_or_pack(self, weight: torch.Tensor, rows: int) -> torch.Tensor:
        packed = self.pop(rows, None)
        if packed is None:
            packed = torch.ops.mkldnn._reorder_linear_weight(weight, rows)
            while len(self) >= PACKS_KEPT:
                del self[next(iter(self))]
        self[rows] = packed  # most recently used last
        return packed

    def __deepcopy__(self, memo) -> "PackedWeights":
        return PackedWeights()

    def __reduce__(self):
        return (PackedWeights, ())


@functools.cache
def packs_on_cpu() -> bool:
    """Whether this PyTorch can reorder weights for oneDNN and multiply with them
    (:class:`PackedWeights`; private ops of PyTorch's own inductor, so probed once on a 2 x 2
    product rather than assumed): where not, every packed path is the plain linear."""
    if not torch.backends.mkldnn.is_available():
        return False
    try:
        w = torch.ones(2, 2, dtype=torch.bfloat16)
        packed = torch.ops.mkldnn._reorder_linear_weight(w, 1)
        y = torch.ops.mkldnn._linear_pointwise(torch.ones(1, 2, dtype=torch.bfloat16), packed, None, "none", [], "")
    except (RuntimeError, AttributeError, NotImplementedError):
        return False
    return bool(torch.equal(y.float(), torch.full((1, 2), 2.0)))


def packed_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, packs: PackedWeights,
                  act: str = "none") -> torch.Tensor:
    """``act(x @ weight^T + bias)`` for bf16 x (..., K) and weight (N, K) on the CPU, as one oneDNN
    call on the weight reordered once per row count -- instead of reordering it on every call as
    ``nn.functional.linear`` does, and, with ``act`` (relu, or gelu as erf) applied to the fp32
    accumulator inside the GEMM, without a second pass over the output. Returns bf16 (..., N)."""
    packed = packs.get_or_pack(weight, x.numel() // x.shape[-1])
    return torch.ops.mkldnn._linear_pointwise(x, packed, bias, act, [], "none" if act == "gelu" else "")


def _activate(y: torch.Tensor, act: str) -> torch.Tensor:
    if act == "relu":
        return torch.relu(y)
    return nn.functional.gelu(y) if act == "gelu" else y


def linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, owner: nn.Module,
           act: str = "none") -> torch.Tensor:
    """``act(nn.functional.linear(x, weight, bias))``; where ``weight`` is bf16 on the CPU and x is
    bf16 or runs under bf16 autocast (an inference copy, :func:`bf16_linear_copy`), outside
    autograd and tracing, as :func:`packed_linear` on weights reordered once, kept on ``owner``."""
    if (weight.dtype == torch.bfloat16 and weight.device.type == "cpu" and x.device.type == "cpu"
            and (x.dtype == torch.bfloat16 or (torch.is_autocast_enabled("cpu")
                                               and torch.get_autocast_dtype("cpu") == torch.bfloat16))
            and not torch.jit.is_tracing() and not (torch.is_grad_enabled() and x.requires_grad)
            and packs_on_cpu()):
        packs = owner.__dict__.get("_packed_weights")
        if packs is None:
            packs = owner.__dict__["_packed_weights"] = PackedWeights()
        return packed_linear(x.to(torch.bfloat16), weight, None if bias is None else bias.to(torch.bfloat16),
                             packs, act)
    return _activate(nn.functional.linear(x, weight, bias), act)


class Bf16Linear(nn.Linear):
    """The nn.Linear of an inference copy whose weights were cast to bf16
    (:func:`bf16_linear_copy`): :func:`linear` on them, with the activation that followed it in
    its ``nn.Sequential`` fused (``act``). Same parameters and state dict as the nn.Linear."""

    act: str = "none"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return linear(x, self.weight, self.bias, self, self.act)


def bf16_linear_copy(module: nn.Module, extra: tuple[str, ...] = (), unfused: tuple[str, ...] = ()) -> nn.Module:
    """An eval-mode copy of ``module`` whose linear layers (and the parameters named in ``extra``)
    hold bf16 weights, cast once, each layer a :class:`Bf16Linear`, and every ReLU or (erf) GELU
    that directly follows one inside an ``nn.Sequential`` fused into it. Under bf16 autocast on
    the CPU it computes what the fp32 module computes under autocast to bf16 rounding (the GEMMs
    on reordered weights accumulate in another order, and a fused activation sees the fp32
    accumulator, not its bf16 rounding); elsewhere exactly that. ``unfused``: the names of
    Sequentials whose layers are also used one by one (their activations stay). Only for
    inference; the original is not changed."""
    out = cast_copy(module, (nn.Linear,), extra=extra)
    for m in out.modules():
        if isinstance(m, nn.Linear):
            m.__class__ = Bf16Linear
    for name, seq in out.named_modules():
        if not isinstance(seq, nn.Sequential) or name.rsplit(".", 1)[-1] in unfused:
            continue
        for i in range(len(seq) - 1):
            nxt = seq[i + 1]
            act = ("relu" if isinstance(nxt, nn.ReLU) or type(nxt).__name__ == "InplaceReLU" else
                   "gelu" if isinstance(nxt, nn.GELU) and nxt.approximate == "none" else None)
            if isinstance(seq[i], Bf16Linear) and seq[i].act == "none" and act:
                seq[i].act = act
                seq[i + 1] = nn.Identity()
    return out


class PackedLinear:
    """``x @ W^T + b`` in bfloat16 on a weight that oneDNN reorders into its blocked layout once
    per row count of x, instead of on every call as ``nn.functional.linear`` does: the paper
    U-Net's batch-1 GEMMs (20-80 rows, 640-5120 deep) ran 1.5-2.5x faster that way on this AMX
    CPU (docs/planner.md). Where the reorder is not available (a device other than the CPU, a
    PyTorch without oneDNN) it is that plain linear. weight (N, K), bias (N,) or None, any float
    dtype (cast to bf16 once); x (..., K) bf16 -> (..., N) bf16. Inference only.

    Each row count keeps its own reordered copy (the weight's size in bf16 each, at most
    :data:`PACKS_KEPT`): a planner sees a handful (K samples x three U-Net lengths)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor | None = None):
        self.weight = weight.detach().to(torch.bfloat16).contiguous()
        self.bias = None if bias is None else bias.detach().to(torch.bfloat16).contiguous()
        self._packs = PackedWeights()
        self.packs = self.weight.device.type == "cpu" and packs_on_cpu()

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        if not self.packs:
            return nn.functional.linear(x, self.weight, self.bias)
        return packed_linear(x, self.weight, self.bias, self._packs)
