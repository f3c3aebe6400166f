"""eta calibration: bisection to a target mean NFE, stored in the checkpoint."""

import copy

import pytest

from flowplan.checkpoint import load_checkpoint, save_checkpoint
from flowplan.core.errors import FlowplanError
from flowplan.planner import build_planner
from flowplan.planner.calibrate import calibrate_eta, write_calibration


def test_calibration_hits_the_target_and_is_stored(tiny, tmp_path):
    p = build_planner("flow-adaptive-noqp", tiny[0])
    cal = calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=16)
    assert abs(cal.mean_nfe - 4) <= 1.0
    # NFE falls as eta grows along the bisection's trials
    trials = sorted(cal.trials)
    assert trials[0][1] >= trials[-1][1]
    ck = tmp_path / "cal.pt"
    ck.write_bytes(tiny[0].read_bytes())
    write_calibration(ck, cal)
    assert load_checkpoint(ck).sampler["eta"] == pytest.approx(cal.eta)
    assert build_planner("flow-adaptive", ck).generator.sampler.eta == pytest.approx(cal.eta)


def _goal_free(src, dst):
    """A copy of the route checkpoint ``src`` marked as trained without goals (goal dropout 1)."""
    ck = load_checkpoint(src)
    config = copy.deepcopy(ck.meta["config"])
    config["train"]["augment"]["goal_dropout"] = 1.0
    return save_checkpoint(ck.with_meta(config=config), dst)


def test_a_goal_free_checkpoint_calibrates_from_the_route_and_refuses_goals(tiny_checkpoints, tiny, tmp_path):
    route = tiny_checkpoints["flow-route"]
    free = _goal_free(route, tmp_path / "free.pt")
    p = build_planner("flow-adaptive-route-only", free, qp=None)
    seen, encode = [], p.backend.encode
    p.backend.encode = lambda inputs, goal: seen.append(goal.abs().sum().item()) or encode(inputs, goal)
    calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=2)
    assert seen and all(s > 0 for s in seen)  # the cache's goals
    seen.clear()
    calibrate_eta(p, tiny[1], target_nfe=4, samples=8, iterations=2, goal=False)
    assert seen and all(s == 0 for s in seen)  # the route alone: the all-zero goal vector
    with pytest.raises(FlowplanError, match="trained without goals"):
        build_planner("flow-adaptive", free)
    build_planner("flow-adaptive", route)  # trained with and without: both methods plan
    build_planner("flow-adaptive-route-only", route)
