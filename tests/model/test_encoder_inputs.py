"""What the encoder reads under its options: the route (route tokens) and the ego's history."""

from __future__ import annotations

import dataclasses

import torch

from conftest import FEATURES, make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import make_sample
from flowplan.model.config import EncoderConfig
from flowplan.model.encoder import SceneEncoder


def batch():
    s = make_sample(make_scenario(seed=2), 0, FEATURES)
    return collate([s.arrays()])


def context(enc, b):
    with torch.no_grad():
        return enc(b)[0]


def test_the_route_changes_the_context_only_where_the_encoder_reads_it():
    torch.manual_seed(0)
    b = batch()
    assert b.route_valid.any()
    moved = dataclasses.replace(b, route=b.route + torch.tensor([0.0, 3.0]))
    gone = dataclasses.replace(b, route_valid=torch.zeros_like(b.route_valid))
    plain = SceneEncoder(EncoderConfig(d_model=32, heads=2, layers=1, context_dim=32)).eval()
    torch.testing.assert_close(context(plain, b), context(plain, moved))
    routed = SceneEncoder(EncoderConfig(d_model=32, heads=2, layers=1, context_dim=32, route=True)).eval()
    c = context(routed, b)
    assert (c - context(routed, moved)).abs().max() > 1e-4
    assert (c - context(routed, gone)).abs().max() > 1e-4
    c_tok = routed(b)[1]
    assert c_tok.shape[1] == b.ctx_valid.shape[1] + b.map_valid.shape[1] + -(-b.route_valid.shape[1] // 16)


def test_current_ego_history_ignores_the_ego_past():
    torch.manual_seed(1)
    b = batch()
    past = b.ctx_history.clone()
    past[:, 0, :-1, :2] += 5.0  # another past, the same present
    other = dataclasses.replace(b, ctx_history=past)
    full = SceneEncoder(EncoderConfig(d_model=32, heads=2, layers=1, context_dim=32)).eval()
    assert (context(full, b) - context(full, other)).abs().max() > 1e-4
    now = SceneEncoder(EncoderConfig(d_model=32, heads=2, layers=1, context_dim=32, ego_history="current")).eval()
    torch.testing.assert_close(context(now, b), context(now, other))
