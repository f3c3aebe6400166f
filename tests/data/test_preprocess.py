import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from conftest import make_scenario
from flowplan.cli.main import main
from flowplan.data.dataset import CacheDataset, collate
from flowplan.data.features import FeatureConfig, make_sample
from flowplan.data.normalize import Normalizer
from flowplan.data.preprocess import plan_units, preprocess
from flowplan.data.womd import write_scenarios
from flowplan.core.errors import FlowplanError

SMALL = FeatureConfig(num_context=8, num_polylines=16)


@pytest.fixture
def inputs(tmp_path):
    d = tmp_path / "in"
    write_scenarios(d / "a.tfrecord", [make_scenario(seed=i, num_agents=3 + i % 3) for i in range(7)])
    write_scenarios(d / "b.tfrecord", [make_scenario(seed=10 + i) for i in range(3)])
    return d


def tree_digest(root):
    h = {}
    for dirpath, _, files in os.walk(root):
        for f in files:
            p = os.path.join(dirpath, f)
            h[os.path.relpath(p, root)] = hashlib.sha256(open(p, "rb").read()).hexdigest()
    return h


def test_cache_round_trip_and_splits(inputs, tmp_path):
    summary = preprocess([inputs], tmp_path / "c", SMALL, ego_mode="tracks_to_predict", records_per_unit=4,
                         progress=False)
    assert summary["samples"] == 20 and summary["shards"] == 3  # 10 scenarios x (SDC + 1 ttp vehicle)
    ds = CacheDataset(tmp_path / "c")
    assert len(ds) == 20
    assert len(CacheDataset(tmp_path / "c", "interactive")) + len(CacheDataset(tmp_path / "c", "non_interactive")) == 20
    expected = make_sample(make_scenario(seed=0, num_agents=3), 0, SMALL)
    item = ds[0]
    for name, value in item.items():
        np.testing.assert_array_equal(value, getattr(expected, name), err_msg=name)
    # ... and as a Sample, with the id, ego track and split the shard recorded
    sample = ds.sample(0)
    assert (sample.scenario_id, sample.ego_track, sample.interactive) == (
        expected.scenario_id, expected.ego_track, expected.interactive)
    np.testing.assert_array_equal(sample.ego_future, expected.ego_future)
    batch = collate([ds[i] for i in range(4)])
    assert batch.target.shape == (4, 6, 80, 4) and batch.target_valid.shape == (4, 6, 80)
    assert batch.map_type.dtype == torch.int64 and batch.map_point_features().shape == (4, 16, 20, 6)
    assert not batch.target_valid[:, 1:][~batch.agents_valid].any()


def test_normalizer_is_exactly_invertible(inputs, tmp_path):
    preprocess([inputs], tmp_path / "c", SMALL, progress=False)
    norm = Normalizer.load(tmp_path / "c" / "stats.json")
    assert norm.mean.shape == (2, 80, 4) and (norm.std > 0).all()
    x = np.random.default_rng(0).normal(size=(3, 6, 80, 4)) * 20
    np.testing.assert_allclose(norm.denormalize(norm.normalize(x)), x, rtol=0, atol=1e-12)
    t = torch.from_numpy(x)
    assert torch.allclose(norm.denormalize(norm.normalize(t)), t, atol=1e-12)
    # closed form: fitted on the ego futures alone, normalised ego futures have mean 0 and std 1 per step
    ds = CacheDataset(tmp_path / "c")
    ego = np.stack([ds[i]["ego_future"] for i in range(len(ds))]).astype(np.float64)
    z = norm.normalize_ego(ego)
    np.testing.assert_allclose(z.mean(0)[:, :2], 0, atol=1e-4)
    std = z.std(0)[:, 0]
    np.testing.assert_allclose(std[norm.std[0, :, 0] > 0.05 + 1e-9], 1, atol=1e-4)


def test_shard_option_splits_units(inputs):
    all_units = plan_units([inputs], 2)
    parts = [plan_units([inputs], 2, (i, 3)) for i in range(3)]
    assert sorted(u.name for p in parts for u in p) == sorted(u.name for u in all_units)
    with pytest.raises(FlowplanError):
        plan_units([inputs], 2, (3, 3))


def test_settings_change_needs_new_cache(inputs, tmp_path):
    preprocess([inputs], tmp_path / "c", SMALL, progress=False)
    with pytest.raises(FlowplanError, match="other settings"):
        preprocess([inputs], tmp_path / "c", FeatureConfig(), progress=False)


def test_bad_record_stops_or_is_counted(inputs, tmp_path, capsys):
    bad = inputs / "c.tfrecord"
    data = bytearray((inputs / "b.tfrecord").read_bytes())
    data[300] ^= 0xFF
    bad.write_bytes(bytes(data))
    rc = main(["preprocess", "--in", str(inputs), "--out", str(tmp_path / "c"), "--quiet", "--workers", "1"])
    assert rc == 2 and "c.tfrecord: record 0: data CRC mismatch" in capsys.readouterr().err
    rc = main(["preprocess", "--in", str(inputs), "--out", str(tmp_path / "d"), "--quiet", "--skip-bad"])
    assert rc == 0 and "bad records skipped: data_crc 1" in capsys.readouterr().out


def _run(inputs, out, extra=()):
    cmd = [sys.executable, "-m", "flowplan.cli.main", "preprocess", "--in", str(inputs), "--out", str(out),
           "--quiet", "--workers", "1", "--records-per-unit", "1", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_kill_9_then_resume_gives_identical_cache(tmp_path):
    inputs = tmp_path / "in"
    write_scenarios(inputs / "many.tfrecord", [make_scenario(seed=i) for i in range(120)])
    ref = tmp_path / "ref"
    assert _run(inputs, ref).wait(timeout=300) == 0
    total = len(list((ref / "shards").iterdir()))
    killed_mid_run = False
    for _ in range(3):
        out = tmp_path / f"killed{_}"
        proc = _run(inputs, out)
        deadline = time.time() + 120
        while time.time() < deadline and proc.poll() is None:
            done = [d for d in (out / "shards").glob("*") if not d.name.startswith(".")] if (out / "shards").exists() else []
            if len(done) >= 3:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.005)
        proc.wait(timeout=60)
        finished = [d for d in (out / "shards").iterdir() if not d.name.startswith(".")]
        # simulate the worst case too: a half-written shard left behind by a dead process
        (out / "shards" / f".x.tmp-{socket.gethostname()}-999999").mkdir()
        if proc.returncode == -signal.SIGKILL and len(finished) < total:
            killed_mid_run = True
            break
    assert killed_mid_run, "could not kill the run before it finished"
    assert _run(inputs, out).wait(timeout=300) == 0
    assert tree_digest(out) == tree_digest(ref)
    assert json.loads((out / "summary.json").read_text())["samples"] == 120


def test_a_cache_of_another_format_is_refused_with_the_fix(train_cache, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(train_cache, old)
    meta = json.loads((old / "meta.json").read_text())
    meta["format"] = "flowplan-cache/1"  # before samples held the route
    (old / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(FlowplanError, match="rebuild it with flowplan preprocess"):
        CacheDataset(old)
    assert len(CacheDataset(train_cache)) > 0
