"""Baseline networks: losses, the WTA rule, training and loading through the common trainer."""

import pytest
import torch

from conftest import TINY
from flowplan.checkpoint import build_net, load_checkpoint
from flowplan.model.baselines import ConsistencyNet, DiffusionNet, TransformerNet, wta_loss
from flowplan.model.config import RunConfig, TrainConfig
from flowplan.train.trainer import Trainer, export_weights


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
def test_each_baseline_trains_and_reloads(method, train_cache, tmp_path):
    cfg = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=3, val_every=3,
                                                  checkpoint_every=3, val_fraction=0.2), preset="cpu-small",
                    method=method)
    tr = Trainer(cfg, train_cache, tmp_path / "run", progress=False)
    out = tr.fit()
    assert torch.isfinite(torch.tensor(out["loss"]))
    slim = export_weights(tmp_path / "run" / "checkpoints" / "last.pt", tmp_path / "w.pt")
    net = build_net(load_checkpoint(slim))
    assert type(net) is {"diffusion": DiffusionNet, "consistency": ConsistencyNet,
                         "transformer": TransformerNet}[method]


def test_encoder_can_start_from_another_checkpoint(train_cache, tmp_path):
    base = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=2, val_every=2,
                                                   checkpoint_every=2, val_fraction=0.2), preset="cpu-small")
    Trainer(base, train_cache, tmp_path / "flow", progress=False).fit()
    tr = Trainer(RunConfig(model=TINY, train=base.train, method="transformer"), train_cache, tmp_path / "tf",
                 progress=False)
    n, fresh = tr.init_from(tmp_path / "flow" / "checkpoints" / "last.pt")
    src = load_checkpoint(tmp_path / "flow" / "checkpoints" / "last.pt").weights
    assert n > 0 and torch.equal(tr.model.state_dict()["encoder.goal.0.weight"], src["encoder.goal.0.weight"])
    assert any(k.startswith("queries") for k in fresh) and not any(k.startswith("encoder.") for k in fresh)
    # scope "all": the consistency model takes the diffusion model's U-Net too
    Trainer(RunConfig(model=TINY, train=base.train, method="diffusion"), train_cache, tmp_path / "dm", progress=False).fit()
    cm = Trainer(RunConfig(model=TINY, train=base.train, method="consistency"), train_cache, tmp_path / "cm",
                 progress=False)
    n, fresh = cm.init_from(tmp_path / "dm" / "checkpoints" / "last.pt", "all")
    dm = load_checkpoint(tmp_path / "dm" / "checkpoints" / "last.pt").weights
    assert fresh == [] and all(torch.equal(v, dm[k]) for k, v in cm.model.state_dict().items())


def test_consistency_model_from_diffusion_weights_is_that_denoiser():
    """Same weights: f(x, sigma) = c_skip x + (1 - c_skip) D(x / sqrt(1 + sigma^2), tau(sigma)), the
    VP/VE change of variables with abar = 1 / (1 + sigma^2), so consistency tuning starts at the denoiser."""
    from flowplan.paths.consistency import boundary_scales
    from flowplan.paths.diffusion import tau_of_alpha_bar

    torch.manual_seed(0)
    dm = DiffusionNet(TINY)
    cm = ConsistencyNet(TINY)
    cm.load_state_dict(dm.state_dict())
    dm.eval(), cm.eval()
    x = torch.randn(3, 1 + TINY.num_agents, TINY.future, TINY.state_dim)
    c = torch.randn(3, TINY.encoder.context_dim)
    sigma = torch.tensor([0.002, 0.5, 40.0], dtype=torch.float64)
    with torch.no_grad():
        f = cm.consistency_fn(x, sigma, c)
        d = dm.denoise(x / (1 + sigma**2).sqrt().float().view(-1, 1, 1, 1), tau_of_alpha_bar(1 / (1 + sigma**2)).float(), c)
    c_skip = boundary_scales(sigma, 0.002, 0.02)[0].float().view(-1, 1, 1, 1)
    assert torch.allclose(f, c_skip * x + (1 - c_skip) * d, atol=1e-5)
    assert torch.allclose(f[0], x[0])  # the boundary condition


def test_spline_head_is_smooth_and_exact_at_the_end():
    from flowplan.paths.spline import bspline_basis

    b = bspline_basis(16, 80)
    assert b.shape == (80, 16) and torch.allclose(b.sum(1), torch.ones(80, dtype=torch.float64))
    assert torch.all(b >= 0) and torch.equal(b[-1], torch.eye(16, dtype=torch.float64)[-1])
    # a cubic B-spline reproduces any cubic polynomial exactly (least squares on the basis)
    t = torch.arange(1, 81, dtype=torch.float64) / 80
    y = 3 * t**3 - 2 * t**2 + t - 0.5
    coef = torch.linalg.lstsq(b, y[:, None]).solution
    assert torch.allclose(b @ coef, y[:, None], atol=1e-9)
    with pytest.raises(ValueError):
        bspline_basis(3, 80)


def test_transformer_wta_in_metres_picks_the_mode_nearest_in_metres(train_cache):
    """Per-step normalisation makes a 0.3 m error at 0.1 s (std 0.05 m) count more than 5 m at 8 s
    (std 20 m): the normalised WTA picks the mode that is exact early and 5 m off late; the metric
    one picks the mode 0.3 m off everywhere, as minADE would."""
    from dataclasses import replace

    import numpy as np

    from flowplan.data.dataset import CacheDataset, collate
    from flowplan.data.normalize import Normalizer
    from flowplan.model.config import TransformerConfig

    ds = CacheDataset(train_cache)
    batch = collate([ds[0]])
    std = np.broadcast_to(np.linspace(0.05, 20.0, TINY.future)[None, :, None], (2, TINY.future, 4)).copy()
    norm = Normalizer(np.zeros((2, TINY.future, 4)), std)
    target = torch.where(batch.target_valid[..., None], batch.target, torch.zeros_like(batch.target))
    late = target.clone()
    late[..., TINY.future // 2:, :] += 5.0
    near = target + 0.3
    best = {}
    for space in ("normalized", "metric"):
        cfg = replace(TINY, transformer=TransformerConfig(modes=2, loss_space=space))
        net = TransformerNet(cfg, norm)
        traj = norm.normalize(torch.stack([late, near], 1).float()).float()  # (1, 2, S, Tf, 4), the net's normaliser
        _, b, _ = net.wta(traj, torch.zeros(1, 2), batch)
        best[space] = int(b[0])
    assert best == {"normalized": 0, "metric": 1}
