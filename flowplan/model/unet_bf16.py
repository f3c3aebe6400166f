"""The velocity U-Net for inference with bf16 convolutions, laid out for small batches on a CPU.

:class:`Bf16UNet` computes what :class:`~flowplan.model.unet.VelocityUNet` computes, from a
copy of its weights, with the same rounding points as running its convolutions as bf16 GEMMs
(each convolution's input rounded to bf16, its product accumulated in fp32 and rounded to bf16),
the FiLM projections rounded the same way, and everything else in fp32. Three things make it
faster at batch 1-6 (docs/planner.md):

- activations stay channels-last, (B, L, C): a convolution's im2col columns are then windows of
  contiguous rows, gathered by one cheap copy, and its GEMM's output is already the next layer's
  layout -- the channels-first path spent ~25 % of a call in strided copies and transposes;
- every GEMM reuses a weight reordered once for oneDNN (:class:`~flowplan.model.precision.PackedLinear`);
- the FiLM projections of all residual blocks are one bf16 GEMV per call, not fourteen in fp32
  (23.6 MB of weights read per call, now 11.8; the error in v did not move, 1.66e-2 -> 1.67e-2).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from flowplan.model.precision import PackedLinear
from flowplan.model.unet import ResBlock, VelocityUNet, time_embedding


class _Conv:
    """A Conv1d (zero padding, no dilation or groups) on channels-last bf16 input (B, L, C_in)
    -> (B, L_out, C_out) bf16, as one GEMM over windows of rows: output step l reads input rows
    l * stride - pad ... + k - 1, so its columns are k x C_in consecutive values of the padded
    input, and the weight is stored in that (k, C_in) order. ``packed``: reorder the weight for
    oneDNN (:class:`~flowplan.model.precision.PackedLinear`), else plain bf16 GEMMs."""

    def __init__(self, conv: nn.Conv1d, packed: bool = True):
        if conv.groups != 1 or conv.dilation[0] != 1 or conv.padding_mode != "zeros":
            raise ValueError("Bf16UNet: a convolution with groups, dilation or non-zero padding")
        self.k, self.stride, self.pad = conv.kernel_size[0], conv.stride[0], conv.padding[0]
        w = conv.weight.detach()  # (C_out, C_in, k)
        self.linear = PackedLinear(w.permute(0, 2, 1).reshape(w.shape[0], -1), conv.bias)
        self.linear.packs &= packed

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        if self.k == 1 and self.stride == 1 and self.pad == 0:
            return self.linear(x)
        xp = nn.functional.pad(x, (0, 0, self.pad, self.pad)) if self.pad else x
        lout = (n + 2 * self.pad - self.k) // self.stride + 1
        cols = xp.as_strided((b, lout, self.k * c), (xp.stride(0), self.stride * c, 1))
        return self.linear(cols.reshape(b * lout, self.k * c)).view(b, lout, -1)


def _group_norm(h: torch.Tensor, norm: nn.GroupNorm, scale: torch.Tensor | None = None,
                shift: torch.Tensor | None = None) -> torch.Tensor:
    """GroupNorm of channels-last h (B, L, C), in fp32, then ``* scale + shift`` (B, C) if given
    (FiLM, with scale = 1 + the block's scale), folded into one multiply-add. Two passes (mean,
    then the mean square of the deviations), as stable as GroupNorm's own; ``torch.var_mean``
    over these two dimensions took 4x as long."""
    h = h.float()
    b, n, c = h.shape
    g = norm.num_groups
    dev = h.view(b, n, g, c // g)
    dev = dev - dev.mean((1, 3), keepdim=True)
    a = norm.weight.view(1, 1, g, -1) * (dev.square().mean((1, 3), keepdim=True) + norm.eps).rsqrt()
    off = norm.bias.view(1, 1, g, -1)
    if scale is not None:
        s = scale.view(b, 1, g, -1)
        a, off = a * s, torch.addcmul(shift.view(b, 1, g, -1), off, s)
    return torch.addcmul(off, dev, a).view(b, n, c)


class _Block:
    """:class:`~flowplan.model.unet.ResBlock` on channels-last fp32 x; its FiLM (scale, shift)
    come precomputed (the U-Net's one FiLM GEMV)."""

    def __init__(self, blk: ResBlock, packed: bool):
        self.conv1, self.conv2 = _Conv(blk.conv1, packed), _Conv(blk.conv2, packed)
        self.norm1, self.norm2 = blk.norm1, blk.norm2
        self.skip = _Conv(blk.skip, packed) if isinstance(blk.skip, nn.Conv1d) else None
        self.width = blk.conv1.out_channels

    def __call__(self, x: torch.Tensor, scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
        low = x.to(torch.bfloat16)
        h = nn.functional.silu(_group_norm(self.conv1(low), self.norm1), inplace=True)
        h = _group_norm(self.conv2(h.to(torch.bfloat16)), self.norm2, scale, shift)
        skip = self.skip(low).float() if self.skip is not None else x
        return nn.functional.silu(h, inplace=True).add_(skip)


class Bf16UNet(nn.Module):
    """(z (B, S, Tf, D), t (B,), c (B, C)) -> (v (B, S, Tf, D), log_sigma (B,)), as the
    :class:`~flowplan.model.unet.VelocityUNet` it is built from (a copy: later changes to that
    network do not reach it). Inference only; the relative error in v against the fp32 U-Net is
    that of bf16 convolutions (~1.5 %, tests/model/test_unet_bf16.py). ``packed=False``: plain
    bf16 GEMMs, for a compiler that reorders the weights itself (the torch-compile backend)."""

    def __init__(self, unet: VelocityUNet, packed: bool = True):
        super().__init__()
        src = copy.deepcopy(unet).eval().requires_grad_(False)
        self.cfg = src.cfg
        self.cond, self.variance = src.cond, src.variance  # fp32, as in the source
        self.out_norm = src.out[0]
        self.inp, self.out_conv = _Conv(src.inp, packed), _Conv(src.out[2], packed)
        self.down = [[_Block(b, packed) for b in blocks] for blocks in src.down]
        self.pool = [_Conv(p, packed) if isinstance(p, nn.Conv1d) else None for p in src.pool]
        self.mid = [_Block(b, packed) for b in src.mid]
        self.up = [[_Block(b, packed) for b in blocks] for blocks in src.up]
        # every block's FiLM as one (sum of 2 x width, cond) bf16 projection, in the order forward runs them
        films = [b.film for blocks in src.down for b in blocks] + [b.film for b in src.mid] + \
                [b.film for blocks in src.up for b in blocks]
        self.film = PackedLinear(torch.cat([f.weight for f in films]), torch.cat([f.bias for f in films]))
        self.film.packs &= packed
        self._widths = [b.width for b in self._blocks()]

    def _blocks(self) -> list[_Block]:
        return [b for blocks in self.down for b in blocks] + self.mid + [b for blocks in self.up for b in blocks]

    @torch.no_grad()
    def forward(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, s, tf, d = z.shape
        cond = self.cond(torch.cat([time_embedding(t, self.cfg.time_dim).to(c.dtype), c], dim=-1))
        # (1 + scale, shift) of each block, in forward order
        film = iter(self.film(cond.to(torch.bfloat16)).float().split([w for w in self._widths for _ in (0, 1)], dim=1))
        films = [(next(film) + 1.0, next(film)) for _ in self._widths]
        k = 0

        def run(blk: _Block, x: torch.Tensor) -> torch.Tensor:
            nonlocal k
            k += 1
            return blk(x, *films[k - 1])

        x = self.inp(z.permute(0, 2, 1, 3).reshape(b, tf, s * d).to(torch.bfloat16)).float()
        skips = []
        for blocks, pool in zip(self.down, self.pool):
            for blk in blocks:
                x = run(blk, x)
            skips.append(x)
            if pool is not None:
                x = pool(x.to(torch.bfloat16)).float()
        for blk in self.mid:
            x = run(blk, x)
        log_sigma = self.variance(torch.cat([x.mean(1), cond], dim=-1)).squeeze(-1)
        for blocks, skip in zip(self.up, reversed(skips)):
            n = skip.shape[1]
            if x.shape[1] != n:  # F.interpolate's "nearest": source step floor(i * L_in / n)
                src = (torch.arange(n, device=x.device, dtype=torch.float32) * (x.shape[1] / n)).floor().long()
                x = x.index_select(1, src.clamp_max(x.shape[1] - 1))
            x = torch.cat([x, skip], dim=2)
            for blk in blocks:
                x = run(blk, x)
        h = nn.functional.silu(_group_norm(x, self.out_norm), inplace=True)
        v = self.out_conv(h.to(torch.bfloat16)).float().view(b, tf, s, d).permute(0, 2, 1, 3)
        return v, log_sigma
