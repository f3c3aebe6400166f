"""The bf16 inference U-Net (model.unet_bf16) against the fp32 one, and its parts against the
closed forms they stand for: a convolution as one GEMM over windows of channels-last rows,
GroupNorm with FiLM folded in, a linear layer on weights reordered once per row count."""

import copy

import pytest
import torch

from flowplan.model.config import UNetConfig
from flowplan.model.precision import PackedLinear
from flowplan.model.unet import VelocityUNet
from flowplan.model.unet_bf16 import Bf16UNet, _Conv, _group_norm


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return ((a.float() - b.float()).norm() / b.float().norm()).item()


@pytest.mark.parametrize("rows", [[20], [20, 7, 20, 64]])
def test_packed_linear_is_the_bf16_linear(rows):
    """Every row count (a new one gets its own reordered weight, a repeated one reuses it) gives
    the plain bf16 linear's values to bf16 rounding; a deep copy and the unpacked fallback too."""
    torch.manual_seed(0)
    w, b = torch.randn(48, 80), torch.randn(48)
    lin = PackedLinear(w, b)
    assert lin.weight.dtype == torch.bfloat16
    for m in rows:
        x = torch.randn(m, 80).bfloat16()
        ref = torch.nn.functional.linear(x.float(), w.bfloat16().float(), b.bfloat16().float())
        out = lin(x)
        assert out.dtype == torch.bfloat16 and out.shape == (m, 48)
        assert _rel(out, ref) < 8e-3
        torch.testing.assert_close(copy.deepcopy(lin)(x).float(), out.float(), rtol=8e-3, atol=2e-2)
    if lin.packs:
        assert sorted(lin._packs) == sorted(set(rows))
    plain = PackedLinear(w, None)
    plain.packs = False
    x = torch.randn(5, 80).bfloat16()
    assert _rel(plain(x), torch.nn.functional.linear(x.float(), w.bfloat16().float())) < 8e-3


@pytest.mark.parametrize("cin,cout,k,stride,n", [(64, 128, 5, 1, 80), (128, 96, 3, 2, 40), (96, 32, 1, 1, 20),
                                                 (32, 48, 3, 2, 13)])
@pytest.mark.parametrize("batch", [1, 3])
def test_channels_last_convolution_is_the_convolution(cin, cout, k, stride, n, batch):
    """The convolution over windows of rows equals Conv1d on the same bf16-rounded input and
    weights, to the rounding of its bf16 output (a window taken in the wrong order or at the
    wrong stride is off by O(1))."""
    torch.manual_seed(1)
    conv = torch.nn.Conv1d(cin, cout, k, stride=stride, padding=k // 2)
    x = torch.randn(batch, cin, n).bfloat16()
    with torch.no_grad():
        ref = torch.nn.functional.conv1d(x.float(), conv.weight.bfloat16().float(), conv.bias.bfloat16().float(),
                                         stride=stride, padding=k // 2)
        out = _Conv(conv)(x.transpose(1, 2).contiguous())
    assert out.dtype == torch.bfloat16 and out.shape == (batch, ref.shape[2], cout)
    torch.testing.assert_close(out.float().transpose(1, 2), ref, rtol=8e-3, atol=2e-2)


def test_group_norm_with_film_folded_in():
    torch.manual_seed(2)
    norm = torch.nn.GroupNorm(4, 32)
    torch.nn.init.normal_(norm.weight)
    torch.nn.init.normal_(norm.bias)
    h = torch.randn(2, 17, 32) * 3 + 5  # channels-last, an offset the two passes must not lose
    scale, shift = torch.randn(2, 32), torch.randn(2, 32)
    with torch.no_grad():
        ref = norm(h.transpose(1, 2)).transpose(1, 2)
        torch.testing.assert_close(_group_norm(h, norm), ref, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(_group_norm(h, norm, scale, shift), ref * scale[:, None] + shift[:, None],
                                   rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("length,batch", [(80, 1), (80, 3), (25, 2)])
def test_bf16_unet_computes_the_fp32_unet_to_bf16_rounding(length, batch):
    """v and log sigma of the whole network (a length of 25 pools to 13 and 7, so the way up
    interpolates unevenly) against the fp32 U-Net it copies; a later change to that network does
    not reach the copy."""
    torch.manual_seed(3)
    cfg = UNetConfig(base=16, mults=(1, 2, 4), time_dim=16, variance_hidden=32, groups=4)
    net = VelocityUNet(cfg, slots=3, state_dim=4, context_dim=24, length=length).eval()
    torch.nn.init.normal_(net.out[-1].weight, std=0.05)  # the zero-initialised output layer
    fast = Bf16UNet(net)
    z, t, c = torch.randn(batch, 3, length, 4), torch.rand(batch), torch.randn(batch, 24)
    with torch.no_grad():
        v_ref, s_ref = net(z, t, c)
        v, s = fast(z, t, c)
        assert v.dtype == torch.float32 and v.shape == v_ref.shape and s.shape == s_ref.shape
        assert 1e-5 < _rel(v, v_ref) < 3e-2
        torch.testing.assert_close(s, s_ref, rtol=0.02, atol=0.02)
        for p in net.parameters():
            p.add_(1.0)
        torch.testing.assert_close(fast(z, t, c)[0], v)
    assert all(p.dtype == torch.float32 for p in net.parameters())
