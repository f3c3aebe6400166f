"""Model shapes, masking, the loss in closed form, one step of learning, save/load."""

import dataclasses
import io

import numpy as np
import pytest
import torch

from conftest import TINY, make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, make_sample, sample_spec
from flowplan.model.config import LossConfig
from flowplan.model.flow import FlowPlannerNet, flow_loss, masked_error

FEAT = FeatureConfig(num_context=8, num_polylines=12)


def batch(n=3, seed=0, feat=FEAT):
    items = []
    for i in range(n):
        s = make_sample(make_scenario(seed=seed + i, num_agents=3 + i), 0, feat)
        items.append({k: getattr(s, k) for k in sample_spec(feat)})
    return collate(items)


@pytest.fixture
def net():
    torch.manual_seed(0)
    return FlowPlannerNet(TINY).eval()


def test_shapes(net):
    b = batch()
    c, tok, valid = net.encode(b)
    assert c.shape == (3, 32) and tok.shape == (3, 8 + 12, 32) and valid.shape == (3, 20)
    z = torch.randn(3, 6, 80, 4)
    v, log_sigma = net.velocity(z, torch.rand(3), c)
    assert v.shape == z.shape and log_sigma.shape == (3,)


@pytest.mark.parametrize("attention", ["full", "knn"])
def test_padding_changes_nothing(attention):
    """Garbage in padded agent / polyline slots leaves every valid output unchanged."""
    torch.manual_seed(0)
    cfg = dataclasses.replace(TINY, encoder=dataclasses.replace(TINY.encoder, attention=attention, k_nearest=4))
    net = FlowPlannerNet(cfg).eval()
    b = batch(2, feat=FeatureConfig(num_context=8, num_polylines=64))
    assert not b.ctx_valid.all() and not b.map_valid.all()
    noisy = dataclasses.replace(
        b,
        ctx_history=torch.where(b.ctx_valid[..., None, None], b.ctx_history, torch.randn_like(b.ctx_history) * 50),
        map_points=torch.where(b.map_valid[..., None, None], b.map_points, torch.randn_like(b.map_points) * 50),
        map_type=torch.where(b.map_valid, b.map_type, torch.full_like(b.map_type, 7)),
    )
    with torch.no_grad():
        c1, t1, v1 = net.encode(b)
        c2, t2, v2 = net.encode(noisy)
    torch.testing.assert_close(c1, c2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(t1[v1], t2[v2], rtol=1e-5, atol=1e-5)


def test_loss_closed_form():
    target = torch.zeros(1, 2, 3, 4)
    v = torch.ones(1, 2, 3, 4)
    valid = torch.tensor([[[True, True, True], [True, False, False]]])
    err = masked_error(target, v, valid)
    assert err.item() == pytest.approx(1.0)  # every valid entry is off by exactly 1
    v2 = v.clone()
    v2[0, 1, 1:] = 100.0  # invalid entries do not count
    assert masked_error(target, v2, valid).item() == pytest.approx(1.0)
    e = torch.tensor([0.5, 2.0])
    ls = torch.log(torch.tensor([1.0, 4.0]))
    coupled = flow_loss(e, ls, LossConfig(variance_coupling="coupled")).item()
    assert coupled == pytest.approx(((0.5 / 2 + 0.0) + (2.0 / 8 + np.log(4.0))) / 2)
    detached = flow_loss(e, ls, LossConfig(variance_coupling="detached")).item()
    assert detached == pytest.approx(coupled + e.mean().item())
    # gradients: coupled weights the velocity error by 1 / sigma, detached does not
    for mode, expect in (("coupled", [0.25, 1 / 16]), ("detached", [0.5, 0.5])):
        ee = e.clone().requires_grad_(True)
        flow_loss(ee, ls, LossConfig(variance_coupling=mode)).backward()
        np.testing.assert_allclose(ee.grad.numpy(), expect, rtol=1e-6)


def test_variance_optimum_is_half_the_error():
    e = torch.tensor([0.8])
    ls = torch.zeros(1, requires_grad=True)
    opt = torch.optim.SGD([ls], lr=0.2)
    for _ in range(300):
        opt.zero_grad()
        flow_loss(e, ls, LossConfig(variance_coupling="coupled")).backward()
        opt.step()
    assert ls.exp().item() == pytest.approx(0.4, rel=1e-3)  # d/dsigma [e / 2 sigma + log sigma] = 0


def test_one_step_lowers_the_loss_on_a_fixed_batch():
    torch.manual_seed(0)
    net = FlowPlannerNet(TINY)
    b = batch(4)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)

    def loss():
        return net.loss(b, generator=torch.Generator().manual_seed(1)).total

    before = loss()
    opt.zero_grad()
    before.backward()
    opt.step()
    assert loss().item() < before.item()


def test_save_load_identical_outputs(net):
    b = batch()
    buf = io.BytesIO()
    torch.save(net.state_dict(), buf)
    other = FlowPlannerNet(TINY).eval()
    buf.seek(0)
    other.load_state_dict(torch.load(buf))
    z = torch.randn(3, 6, 80, 4, generator=torch.Generator().manual_seed(0))
    t = torch.full((3,), 0.3)
    with torch.no_grad():
        a = net.velocity(z, t, net.encode(b)[0])
        c = other.velocity(z, t, other.encode(b)[0])
    torch.testing.assert_close(a[0], c[0], rtol=0, atol=0)
    torch.testing.assert_close(a[1], c[1], rtol=0, atol=0)


def test_goal_replacement_changes_the_context(net):
    b = batch(1)
    with torch.no_grad():
        c1 = net.encode(b)[0]
        c2 = net.encode(b, goal=b.goal + torch.tensor([[0.0, 5.0, 0, 0, 0, 0]]))[0]
    assert not torch.allclose(c1, c2)


@pytest.mark.parametrize("cin,cout,k,stride,b,n", [(256, 256, 5, 1, 1, 4), (512, 256, 1, 1, 2, 8),
                                                   (128, 128, 3, 2, 6, 8), (96, 64, 5, 1, 6, 8)])
def test_conv1d_gemm_path_equals_the_convolution(cin, cout, k, stride, b, n):
    """unet.conv1d's im2col GEMM equals nn.Conv1d where it is taken (every case here is inside
    its gate: the layer's own forward is never called), and the layer itself outside the gate."""
    from flowplan.model import unet

    torch.manual_seed(0)
    layer = torch.nn.Conv1d(cin, cout, k, stride=stride, padding=k // 2)
    x = torch.randn(b, cin, n)
    with torch.no_grad():
        ref = layer(x)

        def refuse(_):
            raise AssertionError("the GEMM path was not taken")

        layer.forward = refuse
        out = unet.conv1d(layer, x)
    assert out.shape == ref.shape
    assert torch.allclose(out, ref, atol=1e-5, rtol=1e-5)
    long = torch.randn(1, cin, 4 * unet.GEMM_MAX_STEPS)
    with pytest.raises(AssertionError, match="not taken"):
        unet.conv1d(layer, long)  # too long for the GEMM: the layer's forward runs


def test_bf16_gemm_velocity_stays_close_and_leaves_the_network_fp32(net):
    from flowplan.planner.backends import TorchBackend, TorchGraphBackend

    torch.manual_seed(2)
    for p in net.unet.out[-1].parameters():  # the zero-initialised output layer: give v a scale
        torch.nn.init.normal_(p, std=0.05)
    z, t, c = torch.randn(2, 6, 80, 4), torch.tensor([0.2, 0.7]), torch.randn(2, 32)
    ref, ref_sigma = TorchBackend(net).velocity(z, t, c)
    for be in (TorchBackend(net, precision="bf16-gemm"), TorchGraphBackend(net, precision="bf16-gemm")):
        v, sigma = be.velocity(z, t, c)
        rel = ((v - ref).norm() / ref.norm()).item()
        assert 1e-5 < rel < 3e-2 and torch.allclose(sigma, ref_sigma, atol=0.05)
    assert all(p.dtype == torch.float32 for p in net.parameters())
    torch.testing.assert_close(TorchBackend(net).velocity(z, t, c)[0], ref)


def test_torch_compile_backend_compiles_the_bf16_unet(net, capsys):
    """The velocity step compiled by torch.compile (~20 s on two cores) computes the eager bf16
    U-Net's v to bf16 rounding, with one graph for every batch of two or more: it says once
    that it compiles, and a batch of 3 after one of 2 compiles nothing new."""
    import torch._dynamo

    from flowplan.planner.backends import TorchBackend, TorchCompileBackend

    torch.manual_seed(3)
    for p in net.unet.out[-1].parameters():
        torch.nn.init.normal_(p, std=0.05)
    be, eager = TorchCompileBackend(net), TorchBackend(net, precision="bf16-gemm")
    for k in (2, 3, 2):
        z, t, c = torch.randn(k, 6, 80, 4), torch.rand(k), torch.randn(k, 32)
        v, sigma = be.velocity(z, t, c)
        assert be._failed is None, be._failed
        if k == 2:
            graphs = torch._dynamo.utils.counters["stats"]["unique_graphs"]
        ref, ref_sigma = eager.velocity(z, t, c)
        assert ((v - ref).norm() / ref.norm()).item() < 1e-2 and torch.allclose(sigma, ref_sigma, atol=1e-3)
    assert torch._dynamo.utils.counters["stats"]["unique_graphs"] == graphs  # batch 3: no new graph
    assert capsys.readouterr().err.count("compiling the velocity step for batches of 2 or more") == 1


def test_torch_compile_backend_takes_bf16_gemm_and_falls_back_when_the_compiler_fails(net):
    from flowplan.core.errors import FlowplanError
    from flowplan.planner.backends import TorchBackend, TorchCompileBackend

    with pytest.raises(FlowplanError, match="precision bf16-gemm"):
        TorchCompileBackend(net, precision="fp32")
    be = TorchCompileBackend(net)

    def no_compiler(*args):
        raise RuntimeError("InvalidCxxCompiler: No working C++ compiler found")

    be._compiled = no_compiler
    z, t, c = torch.randn(1, 6, 80, 4), torch.tensor([0.4]), torch.randn(1, 32)
    with pytest.warns(RuntimeWarning, match="InvalidCxxCompiler.*running it eagerly"):
        v, _ = be.velocity(z, t, c)
    torch.testing.assert_close(v, TorchBackend(net, precision="bf16-gemm").velocity(z, t, c)[0])


def test_torch_compile_precompiles_one_sample_and_batches_up_to_k(net):
    """ScenePlanner.warm_up -> precompile runs the velocity step once for one sample and once
    for K (the graph of every batch from 2 to K, the sizes the adaptive sampler meets), so no
    compile lands in a drive's tick."""
    from flowplan.planner.backends import TorchCompileBackend

    be = TorchCompileBackend(net)
    seen = []

    def fake_compiled(z, t, c):  # stands in for the compiled U-Net: records the sizes asked for
        seen.append((tuple(z.shape), tuple(t.shape), tuple(c.shape)))
        return torch.zeros_like(z), torch.zeros(z.shape[0])

    be._compiled = fake_compiled
    be.precompile((3, 6, 80, 4))
    assert seen == [((b, 6, 80, 4), (b,), (b, 32)) for b in (1, 3)]
    assert be._sizes == {(1, 6, 80, 4), (2, 6, 80, 4)}
    be.precompile((1, 6, 80, 4))
    assert len(seen) == 3 and seen[-1][0][0] == 1
