"""The generative planner: shapes, frames, seeds, samplers, goals, precision, errors."""

import numpy as np
import pytest

from conftest import make_scenario
from flowplan.core.errors import FlowplanError
from flowplan.data.features import from_ego_frame
from flowplan.planner import Goal, Planner, SamplerConfig, build_planner, load_planner


def test_plan_shapes_frames_and_bit_identical_seeds(tiny):
    sc = make_scenario(seed=3, offset=(5000.0, -2000.0))
    p1 = load_planner(tiny[0])
    assert isinstance(p1, Planner) and p1.name == "flow-adaptive"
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
    c = load_planner(tiny[0]).plan(sc, num_samples=4, seed=7)
    for other in (b, c):
        for f in ("ego_plan_world", "ego_samples_unrefined_world", "agents_pred_world", "nfe"):
            assert np.array_equal(getattr(a, f), getattr(other, f)), f
    d = p1.plan(sc, num_samples=4, seed=8)
    assert not np.array_equal(a.ego_samples_unrefined_world, d.ego_samples_unrefined_world)


def test_fixed_step_samplers_report_exact_nfe(tiny):
    sc = make_scenario(seed=1)
    for method, steps, nfe in (("euler", 5, 5), ("heun", 3, 6)):
        p = build_planner("flow-adaptive", tiny[0], sampler=SamplerConfig(method=method, steps=steps), qp=None)
        plan = p.plan(sc, num_samples=3, seed=0)
        assert plan.nfe.tolist() == [nfe] * 3
        assert plan.qp_status == ["not_refined"] * 3
        assert np.array_equal(plan.ego_plan_world, plan.ego_plan_unrefined_world)
        assert np.allclose(np.diff(plan.step_times[0]), 1.0 / steps)


def test_goal_replacement(tiny):
    sc = make_scenario(seed=2)
    p = load_planner(tiny[0])
    base = p.plan(sc, seed=0)
    goal = Goal(float(base.origin[0]) + 30.0, float(base.origin[1]) + 6.0, heading=0.2, speed=5.0)
    moved = p.plan(sc, goal=goal, seed=0)
    assert np.allclose(moved.goal_world, [goal.x, goal.y, 0.2])
    assert not np.allclose(moved.goal_ego, base.goal_ego)
    # the QP pulls the refined end into the goal box or says why not
    if moved.qp_status[moved.selected] == "solved":
        assert np.linalg.norm(moved.ego_plan_world[-1] - [goal.x, goal.y]) < \
            np.linalg.norm(moved.ego_plan_unrefined_world[-1] - [goal.x, goal.y]) + 1e-6


def test_unplannable_ego_and_bad_names_are_clear_errors(tiny, tiny_checkpoints):
    sc = make_scenario(seed=0, num_steps=40)  # too short for an 8 s future
    with pytest.raises(FlowplanError, match="scenario_too_short"):
        load_planner(tiny[0]).plan(sc)
    with pytest.raises(FlowplanError, match="no such checkpoint"):
        load_planner("/nonexistent.pt")
    with pytest.raises(FlowplanError, match="unknown method"):
        build_planner("flow-magic", tiny[0])
    with pytest.raises(FlowplanError, match="a diffusion checkpoint; method flow-adaptive needs a flow one"):
        build_planner("flow-adaptive", tiny_checkpoints["diffusion"])
    with pytest.raises(FlowplanError, match="onnx backend runs the flow methods"):
        build_planner("ddim", tiny_checkpoints["diffusion"], backend="onnx")
    with pytest.raises(FlowplanError, match="torch-compile backend runs the flow methods"):
        build_planner("ddim", tiny_checkpoints["diffusion"], backend="torch-compile", precision="bf16-gemm")
    with pytest.raises(FlowplanError, match="use --precision bf16-gemm"):
        build_planner("flow-adaptive", tiny[0], backend="torch-compile", precision="bf16-encoder")
    be = build_planner("flow-adaptive", tiny[0], backend="torch-compile").backend  # its one precision
    assert be.name == "torch-compile" and be.precision == "bf16-gemm"
    with pytest.raises(FlowplanError, match="flow methods only"):
        build_planner("ddim", tiny_checkpoints["diffusion"], sampler=SamplerConfig())


def test_bf16_precision_runs_and_stays_close(tiny):
    sc = make_scenario(seed=5)
    kw = dict(sampler=SamplerConfig(method="euler", steps=3), qp=None)
    ref = build_planner("flow-adaptive", tiny[0], **kw).plan(sc, seed=0)
    for precision in ("bf16", "bf16-encoder", "bf16-gemm"):
        p = build_planner("flow-adaptive", tiny[0], precision=precision, **kw).plan(sc, seed=0)
        assert np.isfinite(p.ego_plan_world).all()
        assert np.abs(p.ego_plan_world - ref.ego_plan_world).max() < 2.0  # metres, bf16 rounding
    with pytest.raises(FlowplanError, match="precision"):
        build_planner("flow-adaptive", tiny[0], precision="fp8")
