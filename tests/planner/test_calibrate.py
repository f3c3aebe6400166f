"""eta calibration: bisection to a target mean NFE, stored in the checkpoint."""

import pytest

from flowplan.checkpoint import load_checkpoint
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
