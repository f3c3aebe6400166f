"""Checkpoints are data: read once, format and version checked, older layouts migrated,
and a file whose pickle would run code is refused without running it."""

import json
import os
import pickle
from dataclasses import asdict

import numpy as np
import pytest
import torch

from conftest import FEATURES, TINY, make_scenario, tiny_run
from flowplan.checkpoint import (FORMAT, VERSION, build_net, load_checkpoint, resolve, save_checkpoint, shipped,
                                 upgrade_checkpoint)
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.data.features import FEATURE_PRESETS, make_sample, sample_spec
from flowplan.model.config import load_run_config
from flowplan.model.flow import FlowPlannerNet
from flowplan.train.trainer import Trainer


class RunsACommand:
    """Unpickling this calls os.system: what a malicious checkpoint would do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_checkpoint_whose_pickle_runs_a_command_is_refused_and_runs_nothing(tmp_path, tiny):
    marker = tmp_path / "pwned"
    good = torch.load(tiny[0], weights_only=True)
    for name, save, why in (("zip.pt", lambda obj, p: torch.save(obj, p), "refused: .*asks to run code"),
                            ("plain.pt", lambda obj, p: p.write_bytes(pickle.dumps(obj, protocol=2)),
                             "refused: .*asks to run code"),
                            ("proto4.pt", lambda obj, p: p.write_bytes(pickle.dumps(obj)), "cannot read checkpoint")):
        evil = tmp_path / name
        save({**good, "meta": RunsACommand(marker)}, evil)
        with pytest.raises(FlowplanError, match=why) as e:
            load_checkpoint(evil)
        msg = str(e.value)
        assert "\n" not in msg and str(evil) in msg
        assert not marker.exists()
    # the pickle really would run it: proof that the test is not vacuous
    pickle.loads(pickle.dumps(RunsACommand(marker)))
    assert marker.exists()


def test_bad_files_get_one_line_errors(tmp_path, tiny):
    # seeded random files: about 1 in 20 made torch's unpickler raise a bare IndexError before
    # the loader caught every exception (found when os.urandom made this test flaky)
    rng = np.random.default_rng(0)
    cases = {f"random{i}.pt": rng.bytes(1000) for i in range(60)}
    cases.update({"empty.pt": b"", "truncated.pt": tiny[0].read_bytes()[:5000]})
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(FlowplanError, match=f"{name}: cannot read checkpoint") as e:
            load_checkpoint(tmp_path / name)
        assert "\n" not in str(e.value)
    raw = torch.load(tiny[0], weights_only=True)
    torch.save({**raw, "format": "someone-else"}, tmp_path / "other.pt")
    with pytest.raises(FlowplanError, match="not a flowplan checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    torch.save({**raw, "version": VERSION + 1}, tmp_path / "newer.pt")
    with pytest.raises(FlowplanError, match="newer than this flowplan reads"):
        load_checkpoint(tmp_path / "newer.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(FlowplanError, match="not a flowplan checkpoint"):
        load_checkpoint(tmp_path / "list.pt")
    with pytest.raises(FlowplanError, match="no such checkpoint.*shipped model: .*cpu-small"):
        load_checkpoint("nope")


def test_round_trip_keeps_weights_and_metadata(tiny, tmp_path):
    ck = load_checkpoint(tiny[0])
    assert ck.kind == "weights" and ck.method == "flow" and ck.features == FEATURES
    raw = torch.load(tiny[0], weights_only=True)
    assert raw["format"] == FORMAT and raw["version"] == VERSION and isinstance(raw["meta"], str)
    json.loads(raw["meta"])  # metadata is JSON
    again = load_checkpoint(save_checkpoint(ck, tmp_path / "again.pt"))
    assert again.meta["config"] == ck.meta["config"] and again.features == ck.features
    assert all(torch.equal(again.weights[k], v) for k, v in ck.weights.items())


def _v1_weights(net, **extra):
    """A version-1 slim checkpoint as flowplan wrote them before (tuples in the config, no features)."""
    from flowplan.model.config import TrainConfig

    cfg = asdict(TINY)
    cfg.pop("transformer")
    cfg["encoder"]["context"] = "slots"  # the dataclass default of version 1 was "pooled"
    return {"format": "flowplan-weights/1", "model": net.state_dict(),
            "normalizer": {"mode": "step", "count": [1, 1], "mean": np.zeros((2, 80, 4)).tolist(),
                           "std": np.ones((2, 80, 4)).tolist()},
            "config": {"model": cfg, "train": asdict(TrainConfig()), "preset": "cpu-small"}, "step": 7,
            "best_val": 0.5, **extra}


def test_version_1_files_are_migrated(tmp_path):
    torch.manual_seed(0)
    net = FlowPlannerNet(TINY)
    torch.save(_v1_weights(net, sampler={"method": "adaptive", "eta": 0.05, "eps_min": 0.01, "max_nfe": 100}),
               tmp_path / "v1.pt")
    ck = load_checkpoint(tmp_path / "v1.pt")
    assert ck.method == "flow" and ck.step == 7 and ck.sampler["eta"] == 0.05
    assert ck.features == FEATURE_PRESETS["cpu-small"]  # older runs stored none: the preset's
    assert ck.run.model.transformer.basis == 0  # older transformers regressed directly
    built = build_net(ck)
    assert all(torch.equal(built.state_dict()[k], v) for k, v in net.state_dict().items())
    up = upgrade_checkpoint(tmp_path / "v1.pt", tmp_path / "v2.pt")
    assert torch.load(up, weights_only=True)["version"] == VERSION


def test_retired_encoder_layouts_are_refused_with_the_file_named(tmp_path):
    """A version-1 file that names no context was trained with the pooled one, and one with local
    map frames: flowplan builds neither any more, and says so naming the file."""
    torch.manual_seed(0)
    raw = _v1_weights(FlowPlannerNet(TINY))
    del raw["config"]["model"]["encoder"]["context"]
    torch.save(raw, tmp_path / "pooled.pt")
    with pytest.raises(FlowplanError, match="pooled.pt: its encoder pools the context agents"):
        load_checkpoint(tmp_path / "pooled.pt")
    raw = _v1_weights(FlowPlannerNet(TINY))
    raw["config"]["model"]["encoder"]["map_frame"] = "local"
    torch.save(raw, tmp_path / "local.pt")
    with pytest.raises(FlowplanError, match="local.pt: .*map_frame: local"):
        load_checkpoint(tmp_path / "local.pt")


def test_version_1_training_checkpoints_need_trust_to_upgrade(train_cache, tmp_path):
    tr = Trainer(tiny_run("flow", 2), train_cache, tmp_path / "run", progress=False)
    tr.fit()
    st = tr.checkpoint()
    old = {"format": "flowplan-checkpoint/1", "model": st.training["model"], "ema": st.weights,
           "optimizer": st.training["optimizer"], "scheduler": st.training["scheduler"],
           "scaler": st.training["scaler"], "step": 2, "epoch": 0, "pos": 8, "best_val": 1.0,
           "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
           "normalizer": st.meta["normalizer"], "config": st.meta["config"], "features": st.meta["features"]}
    old["config"]["model"]["encoder"]["context"] = "slots"  # version 1 named the per-slot layout
    torch.save(old, tmp_path / "old.pt")
    with pytest.raises(FlowplanError, match="refused"):
        load_checkpoint(tmp_path / "old.pt")  # the numpy RNG state needs the full pickle loader
    with pytest.raises(FlowplanError, match="refused"):
        upgrade_checkpoint(tmp_path / "old.pt", tmp_path / "new.pt")
    upgrade_checkpoint(tmp_path / "old.pt", tmp_path / "new.pt", trust_pickle=True)
    resumed = Trainer(tiny_run("flow", 3), train_cache, tmp_path / "run2", progress=False)
    resumed.load(tmp_path / "new.pt")
    assert resumed.step == 2 and resumed.pos == 8


def test_shipped_models_by_name_load_run_and_are_small():
    ships = shipped()
    assert {"cpu-small", "diffusion-cpu-small", "consistency-cpu-small", "transformer-cpu-small"} <= set(ships)
    for name, path in ships.items():
        assert resolve(name) == path and path.stat().st_size <= 20 * 1024 * 1024
        ck = load_checkpoint(name)
        assert ck.preset == "cpu-small" and ck.step >= 1000 and ck.kind == "weights"
    net = build_net(load_checkpoint("cpu-small"))
    feat = load_checkpoint("cpu-small").features
    s = make_sample(make_scenario(seed=4), 0, feat)
    b = collate([{k: getattr(s, k) for k in sample_spec(feat)}])
    with torch.no_grad():
        c, _, _ = net.encode(b)
        v, log_sigma = net.velocity(torch.zeros(1, 6, 80, 4), torch.full((1,), 0.5), c)
    assert torch.isfinite(v).all() and torch.isfinite(log_sigma).all()
    assert load_checkpoint("cpu-small").sampler["method"] == "adaptive"  # calibrated


def test_retired_training_options_load_as_the_network_they_trained(tmp_path, tiny):
    """A run trained with an option flowplan has since removed, one that changed only the training
    (goal jitter, a loss term), loads as its network; a config file naming one is still an error."""
    raw = torch.load(tiny[0], weights_only=True)
    meta = json.loads(raw["meta"])
    meta["config"]["train"].setdefault("augment", {})["goal_jitter"] = 0.5
    meta["config"]["model"].setdefault("loss", {})["collision"] = 10.0
    torch.save({**raw, "meta": json.dumps(meta)}, tmp_path / "retired.pt")
    ck, ref = load_checkpoint(tmp_path / "retired.pt"), load_checkpoint(tiny[0])
    assert ck.run == ref.run
    assert all(torch.equal(ck.weights[k], v) for k, v in ref.weights.items())
    cfg = tmp_path / "run.yaml"
    cfg.write_text("preset: cpu-small\ntrain: {augment: {goal_jitter: 0.5}}\n")
    with pytest.raises(FlowplanError, match="unknown key"):
        load_run_config(cfg)
