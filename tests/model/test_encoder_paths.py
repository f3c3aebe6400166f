"""The encoder's code paths compute the same function: packed vs dense PointNet pooling, the
key-padding attention vs nn.MultiheadAttention with a full mask, fused vs explicit full
attention, and gathered local (kNN) attention vs full attention restricted to the same
neighbours; at batch 1 the layers on the key tokens alone (local attention in blocks) against
the padded layers."""

import dataclasses

import pytest
import torch

from flowplan.model.config import EncoderConfig
from flowplan.data.dataset import SceneBatch
from flowplan.model.encoder import EncoderLayer, KnnAttention, PointNet, SceneEncoder, knn_blocks


def test_pointnet_dense_equals_packed():
    torch.manual_seed(0)
    pn = PointNet(6, 10, 32, 2).eval()
    x, poly = torch.randn(50, 20, 6), torch.randn(50, 10)
    valid = torch.rand(50, 20) < 0.6
    valid[3] = False  # an empty polyline pools to zeros on both paths
    with torch.no_grad():
        a = pn(x, valid, poly)
        pn.packed = False
        b = pn(x, valid, poly)
    assert torch.allclose(a, b, atol=1e-6) and a[3].abs().max() == 0 and b[3].abs().max() == 0


def _inputs(n=40, b=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    valid = torch.rand(b, n, generator=g) < 0.7
    valid[1, :] = False
    valid[1, :3] = True  # fewer valid tokens than k
    pos = torch.randn(b, n, 2, generator=g) * 20
    return valid, pos


def test_key_padding_attention_equals_multihead_attention_with_a_full_mask():
    """The layer's full attention (one (B, 1, 1, N) key mask) against nn.MultiheadAttention on
    the same parameters with the (B * heads, N, N) mask it replaced; a sample with no valid token
    stays finite (its first token is its only key)."""
    torch.manual_seed(3)
    cfg = EncoderConfig(d_model=32, heads=4, layers=1)
    enc = SceneEncoder(cfg).eval()
    layer = enc.layers[0]
    valid, pos = _inputs(b=3)
    valid[2] = False
    h = torch.randn(3, 40, 32)
    allowed = valid[:, None, :].expand(3, 40, 40).clone()
    allowed[2, :, 0] = True
    mask = torch.zeros(3, 40, 40).masked_fill(~allowed, float("-inf")).repeat_interleave(4, dim=0)
    with torch.no_grad():
        ours = layer._full(layer.norm1(h), enc.attention(valid, pos).keys)
        ref, _ = layer.attn(layer.norm1(h), layer.norm1(h), layer.norm1(h), attn_mask=mask, need_weights=False)
    assert torch.isfinite(ours).all()
    assert torch.allclose(ours, ref, atol=1e-5)


def test_explicit_full_attention_equals_multihead_attention():
    torch.manual_seed(1)
    cfg = EncoderConfig(d_model=32, heads=4, layers=1)
    enc = SceneEncoder(cfg).eval()
    layer = enc.layers[0]
    valid, pos = _inputs()
    h = torch.randn(2, 40, 32)
    with torch.no_grad():
        fused = layer(h, enc.attention(valid, pos))
        layer.explicit = True
        explicit = layer(h, enc.attention(valid, pos))
    assert torch.allclose(fused, explicit, atol=1e-5)


def test_local_attention_equals_full_attention_on_the_same_neighbours():
    torch.manual_seed(2)
    cfg = EncoderConfig(d_model=32, heads=4, layers=1, attention="knn", k_nearest=8)
    enc = SceneEncoder(cfg).eval()
    layer: EncoderLayer = enc.layers[0]
    valid, pos = _inputs()
    att = enc.attention(valid, pos)
    idx, ok = att.idx, att.ok
    assert isinstance(att, KnnAttention) and idx.shape == (2, 40, 8)
    # every query keeps at least one neighbour; row 1 has only 3 valid tokens to choose from
    assert ok.any(-1).all() and ok[1].sum(-1).max() == 3
    allowed = torch.zeros(2, 40, 40, dtype=torch.bool).scatter(2, idx, ok)
    h = torch.randn(2, 40, 32)
    with torch.no_grad():
        local = layer._local(layer.norm1(h), idx, ok)
        full = layer._full_explicit(layer.norm1(h), (allowed[:, None].float() - 1.0) * 1e30)
    assert torch.allclose(local, full, atol=1e-5)


def _scene_batch(num_context=8, num_polylines=64, seed=0, empty=False):
    """One synthetic sample with padded agent and polyline slots (B = 1, a planner's batch)."""
    from conftest import make_scenario
    from flowplan.data.dataset import collate
    from flowplan.data.features import FeatureConfig, make_sample, sample_spec

    feat = FeatureConfig(num_context=num_context, num_polylines=num_polylines)
    s = make_sample(make_scenario(seed=seed, num_agents=4), 0, feat)
    b = collate([{k: getattr(s, k) for k in sample_spec(feat)}])
    if empty:  # no valid token at all: the first token is every query's only key
        b = dataclasses.replace(b, ctx_valid=torch.zeros_like(b.ctx_valid), map_valid=torch.zeros_like(b.map_valid))
    return b


@pytest.mark.parametrize("attention,k,route", [("full", 8, False), ("knn", 8, False), ("knn", 200, False),
                                               ("full", 8, True), ("knn", 200, True)])
@pytest.mark.parametrize("empty", [False, True])
def test_compacted_layers_equal_the_padded_ones(attention, k, route, empty, monkeypatch):
    """At batch 1 in inference the layers run on the key tokens alone (local attention in blocks,
    k = 200 more than there are tokens); the context and every token equal the padded layers'.
    (Both find neighbours the same way here: the blocks' grid search, exact in float64, and
    the padded path's float32 distance matrix order near-ties ~1e-6 m apart differently; the
    grid search is checked against exact distances below.)"""
    import flowplan.model.encoder as encoder_module

    monkeypatch.setattr(encoder_module, "nearest",
                        lambda pos, k: torch.cdist(pos[None], pos[None])[0].topk(k, dim=-1, largest=False).indices)
    torch.manual_seed(5)
    cfg = EncoderConfig(d_model=32, heads=4, layers=2, attention=attention, k_nearest=k, route=route)
    enc = SceneEncoder(cfg).eval()
    enc.knn_block = 8  # several blocks even on this small scene
    b = _scene_batch(empty=empty)
    assert not b.map_valid.all()
    with torch.no_grad():
        c1, t1, v1 = enc(b)
        assert enc._compacts(v1)
        enc._compacts = lambda valid: False
        c2, t2, v2 = enc(b)
    assert torch.isfinite(c1).all()
    torch.testing.assert_close(c1, c2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(t1, t2, rtol=1e-5, atol=1e-5)


def _plain_python(module, monkeypatch, *names):
    """Run the named numba kernels of ``module`` as the plain Python functions they compile (what
    a machine without numba runs)."""
    for name in names:
        fn = getattr(module, name)
        monkeypatch.setattr(module, name, getattr(fn, "py_func", fn))


@pytest.mark.parametrize("compiled", [True, False])
def test_nearest_is_the_exact_k_nearest_with_ties_to_the_lower_index(compiled, monkeypatch):
    """The neighbours (the grid search, compiled or as plain Python) are those of exact (float64)
    distances; among tokens tied at the k-th distance (duplicated positions, a regular grid,
    points on a line) the lower indices -- also for a scene 1e-7 m wide 100 km out, one far
    longer than wide, and a single token."""
    import numpy as np

    import flowplan.model.encoder as encoder_module

    if not compiled:
        _plain_python(encoder_module, monkeypatch, "_nearest_exact")
    g = torch.Generator().manual_seed(3)
    grid = torch.stack(torch.meshgrid(torch.arange(6.0), torch.arange(6.0), indexing="ij"), -1).reshape(-1, 2)
    line = torch.stack([torch.arange(50.0), torch.zeros(50)], -1)
    cases = (torch.randn(300, 2, generator=g) * 40, torch.cat([grid, grid[:10]]), grid, line,
             torch.randn(100, 2, generator=g, dtype=torch.float64) * 1e-7 + 1e5,
             torch.randn(600, 2, generator=g) * torch.tensor([300.0, 0.5]), torch.zeros(1, 2), torch.zeros(5, 2))
    for pos in cases:
        for k in (1, 5, 16):
            if k > len(pos):
                continue
            got = encoder_module.nearest(pos, k)
            p = pos.double().numpy()
            d = ((p[:, None] - p[None]) ** 2).sum(-1)
            ref = np.lexsort((np.broadcast_to(np.arange(len(p)), d.shape), d), axis=1)[:, :k]  # by distance, then index
            assert got.shape == (len(p), k) and got.dtype == torch.long
            assert all(set(a) == set(b) for a, b in zip(got.tolist(), ref.tolist()))
    with pytest.raises(ValueError, match="k = 3 neighbours of 2"):
        encoder_module.nearest(torch.zeros(2, 2), 3)


@pytest.mark.parametrize("compiled", [True, False])
def test_knn_blocks_keep_each_query_to_its_own_neighbours(compiled, monkeypatch):
    """Each query's unmasked keys are its own k nearest, with the kernels that build the blocks
    compiled or as plain Python."""
    import flowplan.model.encoder as encoder_module

    if not compiled:
        _plain_python(encoder_module, monkeypatch, "_nearest_exact", "_block_keys")
    g = torch.Generator().manual_seed(1)
    pos = torch.randn(150, 2, generator=g) * 30
    order, queries, keys, bias = knn_blocks(pos, 12, block=32)
    assert sorted(order.tolist()) == list(range(150)) and queries.shape == (5, 32)
    assert torch.equal(queries.reshape(-1)[:150], order)
    nearest = torch.cdist(pos, pos).topk(12, largest=False).indices
    for blk in range(5):
        for j, q in enumerate(queries[blk].tolist()):
            allowed = keys[blk][bias[blk, 0, j] == 0]
            assert sorted(allowed.tolist()) == sorted(nearest[q].tolist())
    assert keys.shape[1] < 150  # a block needs far fewer keys than the scene has tokens


def test_traced_compacted_encoder_follows_the_valid_count():
    """Full attention compacts inside a traced graph too (the torch-graph backend): traced on one
    sample, it still computes another with a different number of valid tokens exactly."""
    torch.manual_seed(6)
    enc = SceneEncoder(EncoderConfig(d_model=32, heads=4, layers=2)).eval()
    a, b = _scene_batch(seed=0), _scene_batch(seed=3, num_polylines=64)
    b = dataclasses.replace(b, map_valid=b.map_valid & (torch.arange(64) < 20))
    assert int(a.map_valid.sum()) != int(b.map_valid.sum())

    class Wrap(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.enc = enc

        def forward(self, *t):
            return self.enc(SceneBatch(*t))[0]

    fields = [getattr(a, f.name) for f in dataclasses.fields(SceneBatch)]
    with torch.no_grad():
        graph = torch.jit.trace(Wrap(), tuple(fields), check_trace=False)
        out = graph(*[getattr(b, f.name) for f in dataclasses.fields(SceneBatch)])
        ref = enc(b)[0]
    torch.testing.assert_close(out, ref, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("attention", ["full", "knn"])
def test_bf16_linear_weights_compute_what_autocast_computes(attention, monkeypatch):
    """The encoder with its linear weights cast to bf16 once computes, under bf16 autocast, the
    context of the fp32 encoder under autocast (which casts them every call): bit for bit where
    its GEMMs are plain ones, to bf16 rounding on weights reordered for oneDNN with ReLU / GELU
    fused (the PointNets' ``post`` ReLU, whose first layer runs outside its Sequential, kept);
    the original keeps fp32 weights."""
    import flowplan.model.precision as precision
    from flowplan.model.encoder import PointNet, bf16_linear_weights

    torch.manual_seed(7)
    enc = SceneEncoder(EncoderConfig(d_model=32, heads=4, layers=2, attention=attention, k_nearest=8)).eval()
    low = bf16_linear_weights(enc)
    b = _scene_batch()
    with torch.no_grad():
        exact = enc(b)[0]
        with torch.autocast("cpu", dtype=torch.bfloat16):
            ref, out = enc(b)[0], low(b)[0]
            monkeypatch.setattr(precision, "packs_on_cpu", lambda: False)
            plain = low(b)[0]
    assert torch.equal(ref, plain) and torch.isfinite(out).all()
    rel = ((out.float() - ref.float()).norm() / ref.float().norm()).item()
    assert rel < 3e-2 and rel <= 3 * ((ref.float() - exact).norm() / exact.norm()).item() + 1e-3
    assert all(p.dtype == torch.float32 for p in enc.parameters())
    assert low.layers[0].attn.in_proj_weight.dtype == torch.bfloat16
    assert low.layers[0].norm1.weight.dtype == torch.float32
    linears = [m for m in low.modules() if isinstance(m, torch.nn.Linear)]
    assert all(isinstance(m, precision.Bf16Linear) for m in linears)
    assert {m.act for m in linears} == {"none", "relu", "gelu"}
    for pn in (m for m in low.modules() if isinstance(m, PointNet)):
        assert pn.post[0].act == "none" and type(pn.post[1]).__name__ == "InplaceReLU"


def test_packed_weights_keep_the_recent_row_counts():
    """A layer keeps reordered weights for its PACKS_KEPT most recently used row counts; a copy
    or a pickle of a module holding them starts without any."""
    import copy
    import pickle

    from flowplan.model import precision

    if not precision.packs_on_cpu():
        pytest.skip("this PyTorch has no oneDNN")
    lin = precision.bf16_linear_copy(torch.nn.Sequential(torch.nn.Linear(16, 8), torch.nn.ReLU()))
    assert isinstance(lin[1], torch.nn.Identity) and lin[0].act == "relu"
    x = torch.randn(40, 16)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        for rows in list(range(1, precision.PACKS_KEPT + 3)) + [3]:
            y = lin(x[:rows])
            assert y.dtype == torch.bfloat16 and (y >= 0).all()
        packs = lin[0].__dict__["_packed_weights"]
        assert list(packs) == list(range(4, precision.PACKS_KEPT + 3)) + [3]
        for other in (copy.deepcopy(lin), pickle.loads(pickle.dumps(lin))):
            assert len(other[0].__dict__["_packed_weights"]) == 0
            torch.testing.assert_close(other(x[:5]), lin(x[:5]))


@pytest.mark.parametrize("attention", ["full", "knn"])
@pytest.mark.parametrize("empty", [False, True])
def test_row_buckets_change_nothing(attention, empty, monkeypatch):
    """Rounding the GEMMs' row counts up (row_bucket: zero tokens after the key tokens, repeats of
    a polyline's last point in the PointNets) computes the same context and tokens: the padding
    is never a key and never the maximum of a pool. Forced here in fp32, where it is otherwise off."""
    import flowplan.model.encoder as encoder_module
    from flowplan.model.precision import row_bucket

    torch.manual_seed(11)
    cfg = EncoderConfig(d_model=32, heads=4, layers=2, attention=attention, k_nearest=8)
    enc = SceneEncoder(cfg).eval()
    enc.knn_block = 8
    b = _scene_batch(empty=empty)
    assert row_bucket(torch.zeros(1)) == 1  # fp32 on the CPU: no rounding
    with torch.no_grad():
        c1, t1, _ = enc(b)
        monkeypatch.setattr(encoder_module, "row_bucket", lambda x: 64)
        c2, t2, _ = enc(b)
    torch.testing.assert_close(c1, c2, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(t1, t2, rtol=1e-5, atol=1e-5)


def test_row_buckets_under_bf16_autocast():
    """Under bf16 autocast on the CPU the rounding is on (64 rows) and the context stays that of
    the unrounded encoder to bf16's precision."""
    import flowplan.model.precision as precision

    torch.manual_seed(12)
    enc = SceneEncoder(EncoderConfig(d_model=32, heads=4, layers=2, attention="knn", k_nearest=8)).eval()
    b = _scene_batch()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        assert precision.row_bucket(torch.zeros(1)) == precision.ROW_BUCKET == 64
        c1 = enc(b)[0].float()
        old, precision.ROW_BUCKET = precision.ROW_BUCKET, 1
        try:
            c2 = enc(b)[0].float()
        finally:
            precision.ROW_BUCKET = old
    torch.testing.assert_close(c1, c2, rtol=5e-2, atol=5e-2)


def test_bf16_relu_through_the_int16_view_is_relu():
    from flowplan.model.encoder import relu_

    g = torch.Generator().manual_seed(4)
    x = (torch.randn(1000, 64, generator=g) * 10).to(torch.bfloat16)
    x[0, :4] = torch.tensor([0.0, -0.0, float("inf"), float("-inf")])
    ref = torch.relu(x)
    out = relu_(x.clone())
    assert torch.equal(out, ref) and out.dtype == torch.bfloat16
    w = torch.randn(8, requires_grad=True)  # under autograd: the ordinary ReLU
    relu_(w * 1.0).sum().backward()
    assert torch.equal(w.grad, (w > 0).float())
