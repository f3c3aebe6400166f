"""The encoder's alternative code paths compute the same function: packed vs dense
PointNet pooling, the key-padding attention vs nn.MultiheadAttention with a full mask,
fused vs explicit full attention, and gathered local (kNN) attention vs full attention
restricted to the same neighbours."""

import torch

from flowplan.model.config import EncoderConfig
from flowplan.model.encoder import EncoderLayer, PointNet, SceneEncoder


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


def test_inference_knn_mask_equals_the_gathered_attention():
    """In eval the kNN layers attend through one (B, 1, N, N) mask of the same neighbours; in
    training through the gather: the same function."""
    torch.manual_seed(4)
    cfg = EncoderConfig(d_model=32, heads=4, layers=2, attention="knn", k_nearest=8)
    enc = SceneEncoder(cfg).eval()
    valid, pos = _inputs(b=3)
    valid[2] = False  # no valid token: every query falls back to itself
    att = enc.attention(valid, pos)
    assert len(att) == 4 and att[3].shape == (3, 1, 40, 40)
    h = torch.randn(3, 40, 32)
    with torch.no_grad():
        masked = [layer(h, att) for layer in enc.layers]
        gathered = [layer(h, att[:3]) for layer in enc.layers]
    for a, b in zip(masked, gathered):
        assert torch.isfinite(a).all() and torch.allclose(a, b, atol=1e-5)
    enc.train()
    assert len(enc.attention(valid, pos)) == 3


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
        ours = layer._full(layer.norm1(h), enc.attention(valid, pos)[1])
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
    kind, idx, ok = enc.attention(valid, pos)[:3]
    assert kind == "knn" and idx.shape == (2, 40, 8)
    # every query keeps at least one neighbour; row 1 has only 3 valid tokens to choose from
    assert ok.any(-1).all() and ok[1].sum(-1).max() == 3
    allowed = torch.zeros(2, 40, 40, dtype=torch.bool).scatter(2, idx, ok)
    h = torch.randn(2, 40, 32)
    with torch.no_grad():
        local = layer._local(layer.norm1(h), idx, ok)
        full = layer._full_explicit(layer.norm1(h), (allowed[:, None].float() - 1.0) * 1e30)
    assert torch.allclose(local, full, atol=1e-5)
