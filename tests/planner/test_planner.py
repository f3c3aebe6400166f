"""Planner API, ONNX export parity, calibration and the plan/export/bench commands."""

import json

import numpy as np
import pytest
import torch

from conftest import REPO, make_scenario, shared_file
from flowplan.cli.main import main
from flowplan.data.features import FeatureConfig, from_ego_frame
from flowplan.data.preprocess import preprocess
from flowplan.data.womd import write_scenarios
from flowplan.errors import FlowplanError
from flowplan.export import export_onnx
from flowplan.planner import FlowPlanner, Goal, SamplerConfig
from flowplan.planner.bench import format_table, random_sample
from flowplan.planner.calibrate import calibrate_eta, write_calibration
from flowplan.train.trainer import RunConfig, TrainConfig, Trainer, export_weights

from train.test_trainer import TINY  # noqa: E402  (tests/ is on the path through conftest)

FEATURES = FeatureConfig(num_context=8, num_polylines=16)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny model trained for a few steps on synthetic scenes: (slim checkpoint, cache, tfrecord)."""
    root = tmp_path_factory.mktemp("planner")
    write_scenarios(root / "in.tfrecord", [make_scenario(seed=i, num_agents=3 + i % 3) for i in range(8)])
    preprocess([root / "in.tfrecord"], root / "cache", FEATURES, progress=False)
    cfg = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=4, val_every=4,
                                                  checkpoint_every=4, val_fraction=0.25), preset="cpu-small")
    Trainer(cfg, root / "cache", root / "run", progress=False).fit()
    slim = export_weights(root / "run" / "checkpoints" / "last.pt", root / "tiny.pt")
    return slim, root / "cache", root / "in.tfrecord"


def test_checkpoint_carries_the_training_feature_layout(tiny):
    ck = torch.load(tiny[0], weights_only=False)
    assert ck["features"]["num_polylines"] == 16
    assert FlowPlanner.from_checkpoint(tiny[0]).features == FEATURES


def test_plan_shapes_frames_and_bit_identical_seeds(tiny):
    sc = make_scenario(seed=3, offset=(5000.0, -2000.0))
    p1 = FlowPlanner.from_checkpoint(tiny[0])
    a = p1.plan(sc, num_samples=4, seed=7)
    assert a.ego_plan_world.shape == (80, 2) and a.ego_samples_world.shape == (4, 80, 2)
    assert a.agents_pred_world.shape == (4, 5, 80, 2) and a.agents_pred_ego.shape == (4, 5, 80, 4)
    assert len(a.qp_status) == 4 and all(s.startswith("solved") or s.startswith("failed") for s in a.qp_status)
    assert np.allclose(from_ego_frame(a.ego_plan_ego, a.origin), a.ego_plan_world)
    assert np.allclose(a.ego_samples_world[a.selected], a.ego_plan_world)
    assert set(a.timings_ms) == {"features", "encode", "sample", "qp", "total"}
    # same seed, a second planner and a second call after other work: identical bits
    p1.plan(sc, num_samples=2, seed=1)
    b = p1.plan(sc, num_samples=4, seed=7)
    c = FlowPlanner.from_checkpoint(tiny[0]).plan(sc, num_samples=4, seed=7)
    for other in (b, c):
        for f in ("ego_plan_world", "ego_samples_unrefined_world", "agents_pred_world", "nfe"):
            assert np.array_equal(getattr(a, f), getattr(other, f)), f
    d = p1.plan(sc, num_samples=4, seed=8)
    assert not np.array_equal(a.ego_samples_unrefined_world, d.ego_samples_unrefined_world)


def test_fixed_step_samplers_report_exact_nfe(tiny):
    sc = make_scenario(seed=1)
    for method, steps, nfe in (("euler", 5, 5), ("heun", 3, 6)):
        p = FlowPlanner.from_checkpoint(tiny[0], sampler=SamplerConfig(method=method, steps=steps), qp=None)
        plan = p.plan(sc, num_samples=3, seed=0)
        assert plan.nfe.tolist() == [nfe] * 3
        assert plan.qp_status == ["not_refined"] * 3
        assert np.array_equal(plan.ego_plan_world, plan.ego_plan_unrefined_world)
        assert np.allclose(np.diff(plan.step_times[0]), 1.0 / steps)


def test_goal_replacement(tiny):
    sc = make_scenario(seed=2)
    p = FlowPlanner.from_checkpoint(tiny[0])
    base = p.plan(sc, seed=0)
    goal = Goal(float(base.origin[0]) + 30.0, float(base.origin[1]) + 6.0, heading=0.2, speed=5.0)
    moved = p.plan(sc, goal=goal, seed=0)
    assert np.allclose(moved.goal_world, [goal.x, goal.y, 0.2])
    assert not np.allclose(moved.goal_ego, base.goal_ego)
    # the QP pulls the refined end into the goal box (1 m per axis) or says why not
    if moved.qp_status[moved.selected] == "solved":
        assert np.linalg.norm(moved.ego_plan_world[-1] - [goal.x, goal.y]) < \
            np.linalg.norm(moved.ego_plan_unrefined_world[-1] - [goal.x, goal.y]) + 1e-6


def test_unplannable_ego_is_a_clear_error(tiny):
    sc = make_scenario(seed=0, num_steps=40)  # too short for an 8 s future
    with pytest.raises(FlowplanError, match="scenario_too_short"):
        FlowPlanner.from_checkpoint(tiny[0]).plan(sc)
    with pytest.raises(FlowplanError, match="no such checkpoint"):
        FlowPlanner.from_checkpoint("/nonexistent.pt")


def test_onnx_export_parity_and_backend(tiny, tmp_path):
    out = export_onnx(tiny[0], tmp_path / "onnx")
    meta = json.loads((out / "meta.json").read_text())
    par = meta["parity"]
    assert par["c"] <= 1e-4 * max(1.0, par["c_scale"]) and par["v"] <= 1e-4 * max(1.0, par["v_scale"])
    assert par["log_sigma"] < 1e-4
    sc = make_scenario(seed=4)
    t = FlowPlanner.from_checkpoint(tiny[0], sampler=SamplerConfig(method="euler", steps=4))
    o = FlowPlanner.from_checkpoint(out, backend="onnx", sampler=SamplerConfig(method="euler", steps=4))
    pt, po = t.plan(sc, num_samples=2, seed=3), o.plan(sc, num_samples=2, seed=3)
    assert np.abs(pt.ego_samples_unrefined_world - po.ego_samples_unrefined_world).max() < 1e-3
    assert np.abs(pt.agents_pred_world - po.agents_pred_world).max() < 1e-3
    with pytest.raises(FlowplanError, match="backend='onnx'"):
        FlowPlanner.from_checkpoint(out, backend="torch")


def test_calibration_hits_the_target_and_is_stored(tiny, tmp_path):
    p = FlowPlanner.from_checkpoint(tiny[0], qp=None)
    cal = calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=16)
    assert abs(cal.mean_nfe - 4) <= 1.0
    # NFE falls as eta grows along the bisection's trials
    trials = sorted(cal.trials)
    assert trials[0][1] >= trials[-1][1]
    ck = tmp_path / "cal.pt"
    ck.write_bytes(tiny[0].read_bytes())
    write_calibration(ck, cal)
    assert FlowPlanner.from_checkpoint(ck).sampler.eta == pytest.approx(cal.eta)


def test_plan_cli_writes_json_list_and_png(tiny, tmp_path, capsys):
    out = tmp_path / "plans.json"
    rc = main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--samples", "2", "--out", str(out),
               "--png", str(tmp_path / "p.png")])
    assert rc == 0
    body = json.loads(out.read_text())
    assert isinstance(body, list) and len(body) == 8
    for key in ("scenario_id", "ego_plan_world", "ego_plan_unrefined_world", "agents_pred_world", "nfe",
                "qp_status", "timings_ms"):
        assert key in body[0]
    assert len(list(tmp_path.glob("p_*.png"))) == 8
    rc = main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--index", "1", "--goal", "10,2",
               "--out", str(out)])
    assert rc == 0 and isinstance(json.loads(out.read_text()), dict)
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--goal", "oops", "--out", str(out)]) == 2
    assert "--goal" in capsys.readouterr().err
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--index", "99", "--out", str(out)]) == 2


def test_bench_table_from_a_tiny_checkpoint(tiny):
    from flowplan.planner.bench import bench

    res = bench(checkpoint=tiny[0], backends=("torch", "onnx"), samples=2, repeats=2, warmup=1)
    assert {(r["backend"], r["samples"]) for r in res["rows"]} == {("torch", 1), ("torch", 2), ("onnx", 1),
                                                                   ("onnx", 2)}
    table = format_table(res)
    assert "| onnx | 2 |" in table and "speed-up" in table


def test_random_sample_matches_the_feature_layout():
    s = random_sample(FEATURES)
    assert s.map_points.shape == (16, 20, 2) and s.ctx_history.shape == (8, 10, 8)


def test_shipped_checkpoint_plans_a_real_womd_scenario(tmp_path):
    path = shared_file("motion_data_one_scenario.tfrecord")
    ckpt = REPO / "checkpoints" / "cpu-small.pt"
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    assert main(["plan", str(path), "--checkpoint", str(ckpt), "--samples", "3", "--out", str(out),
                 "--png", str(png)]) == 0
    body = json.loads(out.read_text())
    assert np.asarray(body["ego_plan_world"]).shape == (80, 2)
    assert png.stat().st_size > 10_000


def test_bf16_precision_runs_and_stays_close(tiny):
    sc = make_scenario(seed=5)
    kw = dict(sampler=SamplerConfig(method="euler", steps=3), qp=None)
    ref = FlowPlanner.from_checkpoint(tiny[0], **kw).plan(sc, seed=0)
    for precision in ("bf16", "bf16-encoder"):
        p = FlowPlanner.from_checkpoint(tiny[0], precision=precision, **kw).plan(sc, seed=0)
        assert np.isfinite(p.ego_plan_world).all()
        assert np.abs(p.ego_plan_world - ref.ego_plan_world).max() < 2.0  # metres, bf16 rounding
    with pytest.raises(FlowplanError, match="precision"):
        FlowPlanner.from_checkpoint(tiny[0], precision="fp8")


@pytest.mark.parametrize("method,variants", [("diffusion", ("ddpm-10", "ddpm-20", "ddim")),
                                             ("consistency", ("consistency-guided",)),
                                             ("transformer", ("transformer",))])
def test_baseline_planners_plan_and_are_evaluated(method, variants, tiny, tmp_path):
    from flowplan.eval.harness import evaluate
    from flowplan.planner.baselines import load_planner

    cfg = RunConfig(model=TINY, train=TrainConfig(batch_size=4, warmup_steps=1, max_steps=2, val_every=2,
                                                  checkpoint_every=2, val_fraction=0.25), preset="cpu-small",
                    method=method)
    Trainer(cfg, tiny[1], tmp_path / "run", progress=False).fit()
    ck = export_weights(tmp_path / "run" / "checkpoints" / "last.pt", tmp_path / f"{method}.pt")
    sc = make_scenario(seed=6)
    expect_nfe = {"ddpm-10": 10, "ddpm-20": 20, "ddim": 4, "consistency-guided": 4, "transformer": 0}
    for v in variants:
        planner = load_planner(ck, v if method == "diffusion" else None)
        a = planner.plan(sc, num_samples=3, seed=1)
        b = planner.plan(sc, num_samples=3, seed=1)
        assert a.nfe.tolist() == [expect_nfe[v]] * 3
        assert np.isfinite(a.ego_plan_world).all() and a.agents_pred_world.shape == (3, 5, 80, 2)
        assert np.array_equal(a.ego_plan_world, b.ego_plan_world)  # seeded: identical
    rep = evaluate([tiny[1]], list(variants), tmp_path / "ev", checkpoints={"flow": str(tiny[0]), method: str(ck)},
                   samples=2, max_scenes=2)
    assert all(rep["methods"][v]["status"] == "done" for v in variants)
    args = ["--variant", variants[-1]] if method == "diffusion" else []
    assert main(["plan", str(tiny[2]), "--checkpoint", str(ck), "--index", "0", "--out", str(tmp_path / "p.json"),
                 *args]) == 0
    from flowplan.planner.bench import bench

    res = bench(checkpoint=ck, backends=("torch", "onnx"), samples=1, repeats=1, warmup=0,
                variant=variants[0] if method == "diffusion" else None)
    assert [r["backend"] for r in res["rows"]] == ["torch"]  # baselines: torch only
    want = {"ddpm-10": "ddpm", "consistency-guided": "consistency", "transformer": "transformer"}[variants[0]]
    assert res["sampler"]["method"] == want and f"sampler {want}-" in format_table(res)
