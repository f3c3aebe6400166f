"""The cpu-small checkpoint shipped in checkpoints/ loads and runs."""

from pathlib import Path

import torch

from conftest import make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import FEATURE_PRESETS, make_sample, sample_spec
from flowplan.train.trainer import load_model

SHIPPED = Path(__file__).resolve().parents[2] / "checkpoints" / "cpu-small.pt"


def test_shipped_checkpoint_loads_and_is_small():
    assert SHIPPED.stat().st_size <= 20 * 1024 * 1024
    net = load_model(SHIPPED)
    feat = FEATURE_PRESETS["cpu-small"]
    s = make_sample(make_scenario(seed=4), 0, feat)
    b = collate([{k: getattr(s, k) for k in sample_spec(feat)}])
    with torch.no_grad():
        c, _, _ = net.encode(b)
        v, log_sigma = net.velocity(torch.zeros(1, 6, 80, 4), torch.full((1,), 0.5), c)
    assert torch.isfinite(v).all() and torch.isfinite(log_sigma).all()
    ck = torch.load(SHIPPED, map_location="cpu", weights_only=False)
    assert ck["config"]["preset"] == "cpu-small" and ck["step"] >= 1000
