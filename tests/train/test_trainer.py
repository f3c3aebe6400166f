import os
import subprocess
import sys

import pytest
import torch

from conftest import TINY, TINY_ROUTE
from flowplan.checkpoint import build_net, load_checkpoint
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.model.config import AugmentConfig, RunConfig, TrainConfig, load_run_config
from flowplan.train.augment import drop_goal
from flowplan.train.trainer import Trainer, export_weights, lr_factor


@pytest.fixture
def cache(train_cache):
    return train_cache


def cfg(**train):
    kw = dict(batch_size=4, warmup_steps=2, val_every=3, checkpoint_every=3, val_fraction=0.2) | train
    return RunConfig(model=TINY, train=TrainConfig(**kw), preset="cpu-small")


def test_resume_gives_the_same_next_step_loss(cache, tmp_path):
    full = Trainer(cfg(max_steps=6), cache, tmp_path / "a", progress=False)
    losses = [full.train_step()["loss"] for _ in range(6)]
    part = Trainer(cfg(max_steps=6), cache, tmp_path / "b", progress=False)
    part.fit(max_steps=3)  # "killed" after step 3; the next epoch starts at step 3 (10 samples, batch 4)
    resumed = Trainer(cfg(max_steps=6), cache, tmp_path / "b", progress=False)
    resumed.load(tmp_path / "b" / "checkpoints" / "last.pt")
    assert resumed.step == 3
    nxt = [resumed.train_step()["loss"] for _ in range(3)]
    assert nxt == pytest.approx(losses[3:], rel=0, abs=1e-6)


def test_tiny_model_overfits_eight_samples(cache, tmp_path):
    c = cfg(max_steps=300, lr=1e-2, ema_decay=0.9, val_every=10_000, batch_size=8, val_fraction=0.34, grad_clip=10.0)
    tr = Trainer(c, cache, tmp_path / "o", progress=False)
    from flowplan.data.dataset import collate

    batch = collate([tr.train_set[int(i)] for i in tr.train_idx])
    assert batch.batch_size == 8

    def error():  # velocity error at fixed noise and times: memorisable, so it must fall
        with torch.no_grad():
            return tr.model.loss(batch, torch.Generator().manual_seed(3)).error.mean().item()

    first = error()
    for _ in range(300):
        tr.train_step()
    last = error()
    # flow matching keeps an irreducible error near t = 1 (z_0 is barely recoverable there), so the
    # bar is a clear drop, measured 1.54 -> ~0.75 for this seed, not zero
    assert last < 0.6 * first, (first, last)


def test_lr_schedule():
    assert lr_factor(0, 10, 100) == pytest.approx(0.1)
    assert lr_factor(9, 10, 100) == pytest.approx(1.0)
    assert lr_factor(100, 10, 100) == pytest.approx(0.1)


def test_config_unknown_keys(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("preset: cpu-small\nmodel:\n  unet:\n    base: 8\n    colour: red\n")
    with pytest.raises(FlowplanError, match="colour"):
        load_run_config(p)
    p.write_text("preset: paper\nmodel:\n  unet:\n    base: 8\ntrain:\n  lr: 0.01\n")
    c = load_run_config(p)
    assert c.model.unet.base == 8 and c.model.unet.mults == (1, 2, 4) and c.train.lr == 0.01
    assert c.model.encoder.d_model == 256  # the rest of the paper preset is kept


def test_shipped_configs_load_by_name():
    for name in ("cpu-small", "paper"):
        assert load_run_config(name).preset == name
    assert load_run_config("consistency-cpu-small").method == "consistency"


DDP_SCRIPT = """
import sys, torch
from flowplan.model.config import RunConfig, TrainConfig
from flowplan.train.trainer import Trainer
from flowplan.model.config import EncoderConfig, ModelConfig, UNetConfig
m = ModelConfig(encoder=EncoderConfig(d_model=32, layers=1, heads=2, context_dim=32),
                unet=UNetConfig(base=16, mults=(1, 2), time_dim=16, variance_hidden=32, groups=4))
c = RunConfig(model=m, train=TrainConfig(batch_size=4, warmup_steps=2, max_steps=3, val_every=3,
                                         checkpoint_every=3, val_fraction=0.2), preset="cpu-small")
t = Trainer(c, sys.argv[1], sys.argv[2], device="cpu", progress=False)
t.fit()
w = torch.cat([p.detach().flatten() for p in t.model.parameters()])
torch.save(w, f"{sys.argv[2]}/weights-rank{t.rank}.pt")
torch.distributed.destroy_process_group()
"""


def test_ddp_two_gloo_processes(cache, tmp_path):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT)
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port",
                        "29533", str(script), str(cache), str(out)], capture_output=True, text=True, timeout=300,
                       env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    w0, w1 = torch.load(out / "weights-rank0.pt"), torch.load(out / "weights-rank1.pt")
    torch.testing.assert_close(w0, w1, rtol=0, atol=0)  # gradients were averaged across ranks
    assert (out / "checkpoints" / "last.pt").exists() and (out / "train_log.csv").exists()


def test_slim_export_loads_the_ema_weights(cache, tmp_path):
    tr = Trainer(cfg(max_steps=3), cache, tmp_path / "s", progress=False)
    tr.fit()
    slim = export_weights(tmp_path / "s" / "checkpoints" / "last.pt", tmp_path / "model.pt")
    assert slim.stat().st_size < (tmp_path / "s" / "checkpoints" / "last.pt").stat().st_size / 2
    net = build_net(load_checkpoint(slim))
    for a, b in zip(net.state_dict().values(), tr.ema.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert (tmp_path / "s" / "tensorboard").is_dir()


def test_a_goal_free_run_is_validated_without_goals(cache, tmp_path):
    def run(dropout):
        c = RunConfig(model=TINY_ROUTE, preset="cpu-small", train=TrainConfig(
            batch_size=4, warmup_steps=1, max_steps=1, val_fraction=0.25, augment=AugmentConfig(goal_dropout=dropout)))
        return Trainer(c, cache, tmp_path / f"v{dropout}", progress=False)

    free, some = run(1.0), run(0.5)
    some.ema.load_state_dict(free.ema.state_dict())  # the same weights: only the validation's goals differ
    assert free.validate() != some.validate()
    # the goal-free run's validation is the loss on the held-out batches with their goals zeroed
    b = collate([free.val_set[int(i)] for i in free.val_idx[:4]])
    free.ema.eval()
    expect = free.ema(drop_goal(b, 1.0, None), torch.Generator().manual_seed(12345)).total.item()
    assert free.last_val["loss"] == pytest.approx(expect, rel=1e-6)
