"""Baseline networks: losses, the WTA rule, training and loading through the common trainer."""

import pytest
import torch

from flowplan.model.baselines import ConsistencyNet, DiffusionNet, TransformerNet, wta_loss
from flowplan.train.trainer import RunConfig, TrainConfig, Trainer, export_weights, load_model

from train.test_trainer import TINY, cache  # noqa: F401


def test_wta_loss_picks_the_nearest_mode():
    target = torch.zeros(2, 3, 10, 4)
    valid = torch.ones(2, 3, 10, dtype=torch.bool)
    pred = torch.stack([torch.full((3, 10, 4), v) for v in (2.0, 0.5, -1.0)])[None].repeat(2, 1, 1, 1, 1)
    pred[1, 2] = 0.1  # scene 1: mode 2 is nearest
    scores = torch.zeros(2, 3)
    loss, best, reg = wta_loss(pred, target, valid, scores, score_weight=0.1)
    assert best.tolist() == [1, 2]
    assert reg.tolist() == pytest.approx([0.25, 0.01])
    # invalid entries do not count: make mode 0 perfect only where valid... and mask the rest
    valid2 = valid.clone()
    valid2[:, 1:] = False
    pred2 = pred.clone()
    pred2[:, 0, 0] = 0.0
    _, best2, _ = wta_loss(pred2, target, valid2, scores, 0.1)
    assert best2.tolist() == [0, 0]


@pytest.mark.parametrize("method", ["diffusion", "consistency", "transformer"])
def test_each_baseline_trains_and_reloads(method, cache, tmp_path):  # noqa: F811
    cfg = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=3, val_every=3,
                                                  checkpoint_every=3, val_fraction=0.2), preset="cpu-small",
                    method=method)
    tr = Trainer(cfg, cache, tmp_path / "run", progress=False)
    out = tr.fit()
    assert torch.isfinite(torch.tensor(out["loss"]))
    slim = export_weights(tmp_path / "run" / "checkpoints" / "last.pt", tmp_path / "w.pt")
    net = load_model(slim)
    assert type(net) is {"diffusion": DiffusionNet, "consistency": ConsistencyNet,
                         "transformer": TransformerNet}[method]


def test_encoder_can_start_from_another_checkpoint(cache, tmp_path):  # noqa: F811
    base = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=2, val_every=2,
                                                   checkpoint_every=2, val_fraction=0.2), preset="cpu-small")
    Trainer(base, cache, tmp_path / "flow", progress=False).fit()
    tr = Trainer(RunConfig(model=TINY, train=base.train, method="transformer"), cache, tmp_path / "tf",
                 progress=False)
    n = tr.init_from(tmp_path / "flow" / "checkpoints" / "last.pt")
    src = torch.load(tmp_path / "flow" / "checkpoints" / "last.pt", weights_only=False)["ema"]
    assert n > 0 and torch.equal(tr.model.state_dict()["encoder.goal.0.weight"], src["encoder.goal.0.weight"])
