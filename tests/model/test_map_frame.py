"""The polyline frames of ``map_frame="local"``: closed-form frames, map tokens that do not
depend on the ego frame, and given tokens that reproduce the encoder's own."""

import dataclasses
import math

import pytest
import torch

from conftest import make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, make_sample, sample_spec
from flowplan.model.config import EncoderConfig
from flowplan.model.encoder import SceneEncoder, map_frames, polyline_ends, to_polyline_frame

FEAT = FeatureConfig(num_context=8, num_polylines=24)


def _batch(n=2):
    items = []
    for i in range(n):
        s = make_sample(make_scenario(seed=10 + i, num_agents=3 + i), 0, FEAT)
        items.append({k: getattr(s, k) for k in sample_spec(FEAT)})
    return collate(items)


def test_map_frames_in_closed_form():
    a = 0.6
    u = torch.tensor([math.cos(a), math.sin(a)])
    pts = torch.zeros(1, 3, 4, 2)
    pts[0, 0, :3] = torch.tensor([5.0, -2.0]) + torch.arange(3.0)[:, None] * u  # a 2 m segment along a
    pts[0, 1, :1] = torch.tensor([1.0, 1.0])  # one point: no direction
    valid = torch.zeros(1, 3, 4, dtype=torch.bool)
    valid[0, 0, :3] = valid[0, 1, 0] = True
    origin, heading = map_frames(pts, valid)
    assert torch.allclose(origin[0, 0], torch.tensor([5.0, -2.0]) + u, atol=1e-6)
    assert torch.allclose(heading[0, 0], u, atol=1e-6)
    assert heading[0, 1].tolist() == [1.0, 0.0] and origin[0, 1].tolist() == [1.0, 1.0]
    assert heading[0, 2].tolist() == [1.0, 0.0] and origin[0, 2].tolist() == [0.0, 0.0]  # empty slot
    first, last = polyline_ends(pts, valid)
    assert torch.equal(first[0, 0], pts[0, 0, 0]) and torch.equal(last[0, 0], pts[0, 0, 2])
    assert first[0, 1].tolist() == last[0, 1].tolist() == [1.0, 1.0] and last[0, 2].tolist() == [0.0, 0.0]
    # in its own frame the segment lies on the x axis, centred, pointing along +x
    feat = torch.cat([pts, u.expand(1, 3, 4, 2), pts], -1)
    local = to_polyline_frame(feat, origin, heading)[0, 0, :3]
    assert torch.allclose(local[:, 0:2], torch.tensor([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]), atol=1e-6)
    assert torch.allclose(local[:, 2:4], torch.tensor([1.0, 0.0]).expand(3, 2), atol=1e-6)


@pytest.mark.parametrize("attention,detail", [("full", 0), ("knn", 0), ("full", 8)])
def test_local_map_tokens_do_not_depend_on_the_ego_frame(attention, detail):
    """Moving and turning the whole map leaves the local-frame tokens (but not the ego-frame
    ones) unchanged; the encoder given its own tokens computes the same context."""
    torch.manual_seed(0)
    b = _batch()
    a = 1.1
    rot = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    moved = dataclasses.replace(b, map_points=(b.map_points @ rot.T + torch.tensor([17.0, -4.0]))
                                * b.map_points_valid[..., None])
    assert b.map_points_valid.sum() > 50
    for frame in ("local", "ego"):
        enc = SceneEncoder(EncoderConfig(d_model=32, heads=2, attention=attention, k_nearest=8,
                                         map_frame=frame, map_detail=detail if frame == "local" else 0)).eval()
        with torch.no_grad():
            t0, t1 = enc.map_tokens(b), enc.map_tokens(moved)
            gap = (t0 - t1).abs().max().item()
            if frame == "local":
                assert gap < 1e-4 * t0.abs().max().item()
                c, tok, _ = enc(b)
                c2, tok2, _ = enc(b, map_tokens=t0)
                assert torch.equal(c, c2) and torch.equal(tok, tok2)
            else:
                assert gap > 1e-2


def test_unknown_map_frame_is_an_error():
    with pytest.raises(ValueError, match="map_frame"):
        SceneEncoder(EncoderConfig(map_frame="world"))
