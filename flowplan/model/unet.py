"""Velocity field v_theta(z_t, t | c) and variance head sigma_phi (paper section IV-A).

A 1-D temporal U-Net over the joint trajectory: the 1 + N_o agents x 4 state
channels are the input channels, the Tf = 80 future steps the length (docs/design.md
section 9 measured agents-as-channels 3-4x faster than agents-as-batch). Each
residual block is FiLM-conditioned on [sinusoidal time embedding, c]. The
variance head is an MLP on the time-pooled bottleneck and returns log sigma,
from the same forward pass (no extra NFE).
"""

from __future__ import annotations

import math

import torch
from torch import nn

from flowplan.model.config import UNetConfig


def time_embedding(t: torch.Tensor, dim: int) -> torch.Tensor:
    """(B,) flow time in [0, 1] -> (B, dim) sinusoidal features."""
    half = dim // 2
    freqs = torch.exp(-math.log(10_000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = (t.float()[:, None] * 1000.0) * freqs[None]
    return torch.cat([torch.sin(args), torch.cos(args)], dim=-1)


#: a convolution runs as one GEMM over its im2col columns when its output has at most this many
#: steps and this many rows (batch x steps) and each output reads at least GEMM_MIN_K inputs
GEMM_MAX_STEPS, GEMM_MAX_ROWS, GEMM_MIN_K = 8, 48, 384


def conv1d(layer: nn.Conv1d, x: torch.Tensor) -> torch.Tensor:
    """``layer(x)``, computed as x's im2col columns (B * L_out, C_in * k) times the weight where
    the output is short: PyTorch's CPU convolution multiplies the weight with each sample's
    columns separately, with L_out as the GEMM's narrow side -- at the U-Net's coarse levels
    (4-8 steps, 256-512 channels) 2-4x slower than one x @ W^T over the whole batch (docs/planner.md).
    Same values to float rounding (~1e-6 relative). (The bf16 inference path is
    :class:`~flowplan.model.unet_bf16.Bf16UNet`.)"""
    b, cin, n = x.shape
    k, stride, pad = layer.kernel_size[0], layer.stride[0], layer.padding[0]
    lout = (n + 2 * pad - k) // stride + 1
    plain = layer.groups == 1 and layer.dilation[0] == 1 and layer.padding_mode == "zeros"
    if (lout > GEMM_MAX_STEPS or b * lout > GEMM_MAX_ROWS or cin * k < GEMM_MIN_K or not plain
            or torch.onnx.is_in_onnx_export()):  # an exported graph keeps Conv: its runtime picks the kernel
        return layer(x)
    return _gemm(layer, x, lout)


def _gemm(layer: nn.Conv1d, x: torch.Tensor, lout: int) -> torch.Tensor:
    """The convolution ``layer`` (zero padding, no dilation or groups) of x (B, C_in, L) as one GEMM."""
    b, cin, _ = x.shape
    k, stride, pad = layer.kernel_size[0], layer.stride[0], layer.padding[0]
    if k == 1 and stride == 1 and pad == 0:
        cols = x.transpose(1, 2)  # (B, L, C)
    else:
        cols = nn.functional.pad(x, (pad, pad)).unfold(2, k, stride).transpose(1, 2)  # (B, L_out, C, k)
    out = nn.functional.linear(cols.reshape(b * lout, cin * k), layer.weight.reshape(layer.out_channels, -1), layer.bias)
    return out.view(b, lout, -1).transpose(1, 2)


class ResBlock(nn.Module):
    """Conv-GroupNorm-SiLU x 2 with FiLM (scale, shift) from the condition."""

    def __init__(self, cin: int, cout: int, cond: int, kernel: int, groups: int):
        super().__init__()
        pad = kernel // 2
        self.conv1 = nn.Conv1d(cin, cout, kernel, padding=pad)
        self.norm1 = nn.GroupNorm(min(groups, cout), cout)
        self.conv2 = nn.Conv1d(cout, cout, kernel, padding=pad)
        self.norm2 = nn.GroupNorm(min(groups, cout), cout)
        self.film = nn.Linear(cond, 2 * cout)
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h = self.act(self.norm1(conv1d(self.conv1, x)))
        scale, shift = self.film(cond)[..., None].chunk(2, dim=1)
        h = self.norm2(conv1d(self.conv2, h)) * (1 + scale) + shift
        return self.act(h) + (conv1d(self.skip, x) if isinstance(self.skip, nn.Conv1d) else x)


class VelocityUNet(nn.Module):
    """(z (B, S, Tf, D), t (B,), c (B, C)) -> (v (B, S, Tf, D), log_sigma (B,))."""

    def __init__(self, cfg: UNetConfig, slots: int, state_dim: int, context_dim: int, length: int):
        super().__init__()
        self.cfg = cfg
        ch = slots * state_dim
        cond = cfg.time_dim + context_dim
        self.cond = nn.Sequential(nn.Linear(cond, cond), nn.SiLU(), nn.Linear(cond, cond))
        widths = [cfg.base * m for m in cfg.mults]
        self.inp = nn.Conv1d(ch, widths[0], cfg.kernel, padding=cfg.kernel // 2)
        self.down = nn.ModuleList()
        self.pool = nn.ModuleList()
        w_in = widths[0]
        for i, w in enumerate(widths):
            blocks = nn.ModuleList([ResBlock(w_in if j == 0 else w, w, cond, cfg.kernel, cfg.groups)
                                    for j in range(cfg.blocks_per_level)])
            self.down.append(blocks)
            self.pool.append(nn.Conv1d(w, w, 3, stride=2, padding=1) if i < len(widths) - 1 else nn.Identity())
            w_in = w
        self.mid = nn.ModuleList([ResBlock(w_in, w_in, cond, cfg.kernel, cfg.groups) for _ in range(2)])
        self.up = nn.ModuleList()
        for i, w in reversed(list(enumerate(widths))):
            blocks = nn.ModuleList([ResBlock(w_in + w if j == 0 else w, w, cond, cfg.kernel, cfg.groups)
                                    for j in range(cfg.blocks_per_level)])
            self.up.append(blocks)
            w_in = w
        self.out = nn.Sequential(nn.GroupNorm(min(cfg.groups, w_in), w_in), nn.SiLU(),
                                 nn.Conv1d(w_in, ch, cfg.kernel, padding=cfg.kernel // 2))
        nn.init.zeros_(self.out[-1].weight)
        nn.init.zeros_(self.out[-1].bias)
        v_in = widths[-1] + cond
        dims = [v_in] + [cfg.variance_hidden] * (cfg.variance_layers - 1) + [1]
        layers: list[nn.Module] = []
        for k, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
            layers.append(nn.Linear(a, b))
            if k < len(dims) - 2:
                layers.append(nn.SiLU())
        self.variance = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, s, tf, d = z.shape
        cond = self.cond(torch.cat([time_embedding(t, self.cfg.time_dim).to(c.dtype), c], dim=-1))
        x = conv1d(self.inp, z.permute(0, 1, 3, 2).reshape(b, s * d, tf))
        skips, lengths = [], []
        for blocks, pool in zip(self.down, self.pool):
            for blk in blocks:
                x = blk(x, cond)
            skips.append(x)
            lengths.append(x.shape[-1])
            x = conv1d(pool, x) if isinstance(pool, nn.Conv1d) else x
        for blk in self.mid:
            x = blk(x, cond)
        log_sigma = self.variance(torch.cat([x.mean(-1), cond], dim=-1)).squeeze(-1)
        for blocks, skip, n in zip(self.up, reversed(skips), reversed(lengths)):
            if x.shape[-1] != n:
                x = nn.functional.interpolate(x, size=n, mode="nearest")
            x = torch.cat([x, skip], dim=1)
            for blk in blocks:
                x = blk(x, cond)
        v = conv1d(self.out[2], self.out[1](self.out[0](x))).reshape(b, s, d, tf).permute(0, 1, 3, 2)
        return v, log_sigma
