"""Windowing and validity rules on a hand-made simulation log."""

import numpy as np

from flowplan.data.sumo.scenes import CURRENT, WINDOW, SceneConfig, choose_egos, window
from flowplan.data.sumo.simulate import SimLog
from flowplan.data.types import ObjectType


def make_log(tracks: dict[int, list[tuple[int, float, float]]], n_steps: int, sdc_ok=None) -> SimLog:
    """tracks: actor -> [(step, x, y)], all cars heading east at 5 m/s."""
    rows = sorted((s, a, x, y) for a, pts in tracks.items() for s, x, y in pts)
    step = np.array([r[0] for r in rows], np.int32)
    a = len(tracks)
    return SimLog(
        name=np.array([f"v{i}" for i in range(a)]), object_type=np.full(a, ObjectType.VEHICLE, np.int8),
        vtype=np.array(["car"] * a), size=np.tile(np.array([[4.5, 1.9, 1.5]], np.float32), (a, 1)),
        sdc_ok=np.ones(a, bool) if sdc_ok is None else np.asarray(sdc_ok),
        step=step, actor=np.array([r[1] for r in rows], np.int32), x=np.array([r[2] for r in rows]),
        y=np.array([r[3] for r in rows]), heading=np.zeros(len(rows), np.float32),
        speed=np.full(len(rows), 5.0, np.float32), lane=np.full(len(rows), -1, np.int32),
        tls_state=np.zeros((n_steps, 0), np.uint8), tls_offset=np.zeros(0, np.int64),
        step_starts=np.searchsorted(step, np.arange(n_steps + 1)).astype(np.int64), teleports=0, num_steps=n_steps,
    )


def straight(y: float, x0: float, steps, skip=()):
    return [(s, x0 + 0.5 * s, y) for s in steps if s not in skip]


def test_window_marks_gaps_invalid():
    n = 120
    log = make_log({0: straight(0, 0, range(n)), 1: straight(3, 0, range(n), skip=range(40, 45))}, n)
    w = window(log, 5)
    assert w.valid.shape == (2, WINDOW)
    assert w.valid[0].all()
    assert not w.valid[1, 35:40].any() and w.valid[1, :35].all()
    np.testing.assert_allclose(w.xy[0, 0], [2.5, 0.0])


def test_teleport_gap_disqualifies_the_sdc():
    n = 100
    log = make_log({0: straight(0, 0, range(n), skip=[50]), 1: straight(3, 0, range(n))}, n)
    w = window(log, 0)
    egos = choose_egos(log, w, SceneConfig(), np.random.default_rng(0), 10)
    assert egos == [1]  # actor 0 has a gap at step 50


def test_neighbour_radius_rule():
    n = 100
    cfg = SceneConfig(stationary_path_m=0.0)
    near = make_log({0: straight(0, 0, range(n)), 1: straight(9.9, 0, range(n))}, n, sdc_ok=[True, False])
    far = make_log({0: straight(0, 0, range(n)), 1: straight(10.1, 0, range(n))}, n, sdc_ok=[True, False])
    assert choose_egos(near, window(near, 0), cfg, np.random.default_rng(0), 10) == [0]
    assert choose_egos(far, window(far, 0), cfg, np.random.default_rng(0), 10) == []


def test_neighbour_must_be_near_now_not_later():
    n = 100
    # actor 1 is 30 m away at the current step and passes the SDC later
    late = [(s, 30.0 - 0.3 * s, 0.5) for s in range(n)]
    log = make_log({0: [(s, 0.0 + 0.01 * s, 0.0) for s in range(n)], 1: late}, n, sdc_ok=[True, False])
    w = window(log, 0)
    assert np.linalg.norm(w.xy[1, CURRENT] - w.xy[0, CURRENT]) > 10
    assert choose_egos(log, w, SceneConfig(stationary_path_m=0.0), np.random.default_rng(0), 10) == []


def test_stationary_budget():
    n = 100
    still = [(s, 0.0, 0.0) for s in range(n)]
    log = make_log({0: still, 1: [(s, 5.0, 3.0) for s in range(n)]}, n)
    w = window(log, 0)
    stats = {}
    assert choose_egos(log, w, SceneConfig(), np.random.default_rng(0), 0, stats) == []
    assert stats == {"eligible": 2, "eligible_stationary": 2}
    assert len(choose_egos(log, w, SceneConfig(), np.random.default_rng(0), 5)) == 2


def test_teleport_jump_becomes_a_gap():
    from flowplan.data.sumo.simulate import _pack

    steps = [0, 1, 2, 3]
    xs = [0.0, 0.5, 300.0, 300.5]  # a vehicle 'teleported' 300 m within one step
    log = _pack({"v0": 0}, [1], ["car"], [(4.0, 1.8, 1.5)], [True], steps, [0] * 4, xs, [0.0] * 4, [90.0] * 4,
                [5.0] * 4, [-1] * 4, ["", "", "", ""], [], 0, 4)
    assert log.step.tolist() == [0, 1, 3]  # the landing step is dropped: a gap, so no window uses the jump


def test_invalid_sumo_values_are_dropped():
    from flowplan.data.sumo.simulate import _pack

    bad = -2.0**30  # libsumo's INVALID_DOUBLE_VALUE
    log = _pack({"p0": 0}, [2], ["ped"], [(0.5, 0.6, 1.75)], [False], [0, 1, 2], [0] * 3, [0.0, bad, 0.2],
                [0.0, bad, 0.0], [90.0] * 3, [1.0, bad, 1.0], [-1] * 3, ["", "", ""], [], 0, 3)
    assert log.step.tolist() == [0, 2] and np.abs(log.x).max() < 1
