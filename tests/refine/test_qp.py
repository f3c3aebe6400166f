"""QP refinement: constraints hold after refinement, feasible plans are kept,
degenerate references (standing still, U-turn) do not fail, failures never raise."""

import numpy as np
import pytest

from flowplan.refine import QPConfig, QPRefiner, violations
from flowplan.refine import qp as qpm
from flowplan.refine.qp import _gauss_weights, _smooth

T = 80


def paper_qp(**kw) -> QPConfig:
    """The mechanics tested here (limits, passes, linearisation) at the paper's limits, without
    the comfort term (tested on its own below)."""
    return QPConfig(**{"a_lim": 6.0, "w_lim": 0.3, "accel_lim": None, "lat_lim": None, "w_jerk": 0.0, **kw})
DT = 0.1
TIME = np.arange(1, T + 1) * DT


def wiggly(seed=0, speed=10.0):
    rng = np.random.default_rng(seed)
    return np.stack([speed * TIME, 0.3 * np.sin(3 * TIME)], 1) + rng.normal(0, 0.05, (T, 2))




def test_constraints_hold_after_two_passes():
    ref = wiggly()
    cfg = paper_qp()
    before = violations(np.vstack([np.zeros(2), ref]), DT, cfg.a_lim, cfg.w_lim)
    assert before.acc_max > 10 and before.omega_max > 1  # the noisy plan is far outside the limits
    res = QPRefiner(cfg, T).refine(ref, np.zeros(2), goal=ref[-1])
    assert res.status == "solved" and res.passes == 2
    assert res.after.acc_max < 0.01 and res.after.omega_max < 0.01
    # the same numbers as measured independently on the returned path
    assert violations(np.vstack([np.zeros(2), res.positions]), DT, cfg.a_lim, cfg.w_lim) == res.after
    # goal box holds (goal = the plan's own end, radius 1 m)
    assert np.all(np.abs(res.positions[-1] - ref[-1]) <= cfg.goal_radius + 1e-6)
    assert np.abs(res.positions - ref).max() < 0.5


def test_single_pass_leaves_residual_violation_second_pass_removes_it():
    # linearised around the raw plan, as in the paper
    ref = wiggly(1)
    one = QPRefiner(paper_qp(passes=1, smooth_start=0), T).refine(ref, np.zeros(2), goal=ref[-1])
    two = QPRefiner(paper_qp(passes=2, smooth_start=0), T).refine(ref, np.zeros(2), goal=ref[-1])
    assert one.after.acc_max > 0.1
    assert two.after.acc_max < 0.1 * one.after.acc_max


def test_smoothed_linearisation_point_rescues_a_jittery_plan():
    # 30 cm of step-to-step jitter (what an under-trained model emits): around the raw plan the
    # linearised rows point every which way; around its low-pass filter one pass nearly suffices
    rng = np.random.default_rng(5)
    ref = np.stack([10 * TIME, np.zeros(T)], 1) + rng.normal(0, 0.3, (T, 2))
    raw = QPRefiner(paper_qp(passes=2, smooth_start=0), T).refine(ref, np.zeros(2), goal=ref[-1])
    smooth = QPRefiner(paper_qp(passes=2), T).refine(ref, np.zeros(2), goal=ref[-1])
    assert smooth.after.acc_mean < 0.1 * raw.after.acc_mean
    assert smooth.after.acc_mean < 0.05 * smooth.before.acc_mean


def test_feasible_smooth_plan_is_left_almost_unchanged():
    # gentle arc: 8 m/s, yaw rate 0.1 rad/s, slight acceleration -- inside every limit, goal at its end
    w, v0, acc = 0.1, 8.0, 0.5
    t = np.arange(T + 1) * DT
    s = v0 * t + 0.5 * acc * t**2
    ang = w * t
    # integrate heading along the arc length numerically (fine grid)
    fine = np.linspace(0, t[-1], 8001)
    sf = v0 * fine + 0.5 * acc * fine**2
    hx, hy = np.cos(w * fine), np.sin(w * fine)
    ds = np.diff(sf)
    xs = np.concatenate([[0], np.cumsum(hx[:-1] * ds)])
    ys = np.concatenate([[0], np.cumsum(hy[:-1] * ds)])
    p = np.stack([np.interp(t, fine, xs), np.interp(t, fine, ys)], 1)
    assert len(ang) == len(s)
    ref = p[1:]
    res = QPRefiner(paper_qp(), T).refine(ref, p[0], goal=ref[-1])
    assert res.ok and res.before.acc_max == 0 and res.before.omega_max == 0
    assert np.abs(res.positions - ref).max() < 1e-4


def test_stationary_ego_is_fine():
    ref = np.zeros((T, 2)) + np.array([3.0, -2.0])
    res = QPRefiner(paper_qp(), T).refine(ref, np.array([3.0, -2.0]), goal=np.array([3.0, -2.0]), heading=1.0)
    assert res.status == "solved"
    assert np.abs(res.positions - ref).max() < 1e-5
    # creeping start from rest: low-speed rows use the heading now, no NaN
    t = TIME
    creep = np.stack([0.5 * 0.3 * t**2, np.zeros(T)], 1)
    res = QPRefiner(paper_qp(), T).refine(creep, np.zeros(2), goal=creep[-1])
    assert res.ok and np.isfinite(res.positions).all()


def u_turn(speed=4.0, radius=6.0):
    """Half circle at constant speed, then straight back: yaw rate speed / radius."""
    s = np.arange(T + 1) * DT * speed
    half = np.pi * radius
    ang = np.minimum(s, half) / radius
    p = radius * np.stack([np.sin(ang), 1 - np.cos(ang)], 1)
    back = np.maximum(s - half, 0.0)
    p[:, 0] -= back
    return p


def test_u_turn_reference_does_not_fail():
    # 4 m/s on a 6 m radius: 0.67 rad/s, more than twice the limit -- infeasible to track, so
    # the slacks carry it; the refined path must stay finite and bend the violation down
    p = u_turn()
    res = QPRefiner(paper_qp(), T).refine(p[1:], p[0], goal=p[-1])
    assert res.ok and np.isfinite(res.positions).all()
    assert res.after.omega_mean < 0.8 * res.before.omega_mean
    assert res.after.acc_mean <= res.before.acc_mean + 0.01
    # and a U-turn that stops half-way (abrupt stop: the reference stands still afterwards)
    q = p.copy()
    q[45:] = q[45]
    res = QPRefiner(paper_qp(), T).refine(q[1:], q[0], goal=q[-1])
    assert res.ok and np.isfinite(res.positions).all()
    assert res.after.acc_mean < 0.2 * res.before.acc_mean
    assert res.after.omega_mean < res.before.omega_mean


def test_line_search_never_raises_the_true_merit():
    q = QPRefiner(paper_qp(), T)
    fallback = np.array([1.0, 0.0])
    p = u_turn()
    stop = p.copy()
    stop[45:] = stop[45]
    for path in (p, stop, np.vstack([np.zeros(2), wiggly(3)])):
        res = q.refine(path[1:], path[0], goal=path[-1])
        rel = path - path[0]
        out = np.vstack([np.zeros(2), res.positions - path[0]])
        assert q.merit(out, rel, rel[-1], fallback) <= q.merit(rel, rel, rel[-1], fallback) + 1e-9


def test_bad_input_and_failed_solve_return_the_plan_with_a_status():
    ref = wiggly()
    bad = ref.copy()
    bad[10, 0] = np.nan
    res = QPRefiner(paper_qp(), T).refine(bad, np.zeros(2))
    assert res.status == "invalid_input" and np.array_equal(res.positions, bad, equal_nan=True)
    starved = QPRefiner(paper_qp(max_iter=1), T).refine(ref, np.zeros(2), goal=ref[-1])
    assert starved.status.startswith("failed") and np.array_equal(starved.positions, ref)
    with pytest.raises(ValueError):
        QPRefiner(paper_qp(), T).refine(ref[:10], np.zeros(2))


def test_world_coordinates_far_from_origin_match_local():
    ref = wiggly(2)
    off = np.array([4.0e5, -3.0e6])
    q = QPRefiner(paper_qp(), T)
    a = q.refine(ref, np.zeros(2), goal=ref[-1])
    b = q.refine(ref + off, off, goal=ref[-1] + off)
    assert np.abs((b.positions - off) - a.positions).max() < 1e-6


def test_comfort_term_removes_jerk_and_continues_the_current_velocity():
    # 10 m/s with a speed zig-zag of +-1 m/s every 0.3 s: jerk far above nuPlan's 8.37 m/s^3
    speed = 10.0 + np.where((np.arange(T) // 3) % 2 == 0, 1.0, -1.0)
    ref = np.stack([np.cumsum(speed) * DT, np.zeros(T)], 1)
    jerk = lambda p: np.linalg.norm(np.diff(np.vstack([np.zeros(2), p]), n=3, axis=0), axis=1) / DT**3  # noqa: E731
    plain = QPRefiner(QPConfig(w_jerk=0.0), T).refine(ref, np.zeros(2), goal=ref[-1])
    comfy = QPRefiner(QPConfig(), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))
    p90 = lambda p: np.percentile(jerk(p), 90)  # noqa: E731
    assert p90(ref) > 100 and p90(plain.positions) > 3 * 8.37  # without the jerk term, spikes stay
    assert p90(comfy.positions) < 8.37 and np.median(jerk(comfy.positions)) < 4.0 and comfy.ok
    assert abs(comfy.positions[0, 0] / DT - 10.0) < 0.5  # the first step continues 10 m/s
    # a stale first step in the plan (it starts at 5 m/s) is pulled to the ego's real speed
    slow = ref.copy()
    slow[0, 0] = 0.5
    tied = QPRefiner(QPConfig(), T).refine(slow, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))
    free = QPRefiner(QPConfig(), T).refine(slow, np.zeros(2), goal=ref[-1])
    assert abs(tied.positions[0, 0] / DT - 10.0) < abs(free.positions[0, 0] / DT - 10.0)


def test_unconstrained_optimum_is_returned_when_it_meets_every_limit():
    # a gentle plan with a small speed zig-zag: the comfort term smooths it, and the smoothed path
    # is inside every limit, so no solver runs -- and the answer is the solver's, to its accuracy
    speed = 10.0 + np.where((np.arange(T) // 3) % 2 == 0, 0.05, -0.05)
    ref = np.stack([np.cumsum(speed) * DT, 0.01 * TIME**2], 1)
    v = np.array([10.0, 0.0])
    fast = QPRefiner(QPConfig(), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=v)
    slow = QPRefiner(QPConfig(unconstrained_first=False), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=v)
    assert fast.status == "solved" and fast.passes == 0 and slow.passes >= 1
    assert np.abs(fast.positions - slow.positions).max() < 1e-5
    # closed form: the gradient of the cost vanishes at the returned deviations (P d + c = 0)
    cfg = QPConfig()
    d = fast.positions - ref
    D = np.eye(T) - np.eye(T, k=-1)  # d_1, d_2 - d_1, ...
    J = np.zeros((T, T + 3))  # jerk rows over [p_-2, p_-1, p_0, p_1 .. p_T]
    for k in range(T):
        J[k, k:k + 4] = np.array([-1.0, 3.0, -3.0, 1.0]) / DT**3
    Jf, Jv = J[:, :3], J[:, 3:]
    track = np.diag(np.r_[np.ones(T - 1), 0.0])  # the goal is the plan's own end: no terminal pull
    Pa = 2 * (cfg.w_track * track + cfg.w_terminal * np.diag(np.r_[np.zeros(T - 1), 1.0]) + cfg.w_smooth * D.T @ D
              + cfg.w_jerk * Jv.T @ Jv)
    ghost = np.array([-2 * v * DT, -v * DT, np.zeros(2)])
    grad = Pa @ d + 2 * cfg.w_jerk * Jv.T @ (Jf @ ghost + Jv @ ref)
    assert np.abs(grad).max() < 1e-6 * np.abs(2 * cfg.w_jerk * Jv.T @ (Jf @ ghost + Jv @ ref)).max()
    # a plan outside the limits is not short-cut: the solver runs and the limits hold
    hard = QPRefiner(paper_qp(), T).refine(wiggly(), np.zeros(2), goal=wiggly()[-1])
    assert hard.passes >= 1 and hard.after.acc_max < 0.01


def _heading_steps(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per interior point: the central velocity's component along the car's held heading and
    across it (the heading: the last forward direction of travel faster than 0.5 m/s, turning at
    most the yaw-rate limit per step, else +x)."""
    from flowplan.refine.kinematics import car_directions

    v = (path[2:] - path[:-2]) / (2 * DT)
    u = car_directions(v, np.linalg.norm(v, axis=1) >= 0.5, np.array([1.0, 0.0]), 0.95 * 0.95 * DT)
    prev = np.vstack([[1.0, 0.0], u[:-1]])
    return (v * prev).sum(1), np.abs(prev[:, 0] * v[:, 1] - prev[:, 1] * v[:, 0])


def test_nonholonomic_rows_stop_reversing_sliding_and_turning_on_the_spot():
    from flowplan.core.comfort import comfort

    cfg = QPConfig()
    q = QPRefiner(cfg, T)
    # 1. braking from 4 m/s towards a goal 1.3 m ahead: the plan overshoots and backs up to it
    t = np.arange(1, T + 1) * DT
    s = np.where(t < 1.6, 4 * t - 1.25 * t**2, 3.2 - 0.6 * np.minimum(t - 1.6, 3.2))
    back = np.stack([s, np.zeros(T)], 1)
    raw_ahead, _ = _heading_steps(np.vstack([np.zeros(2), back]))
    assert raw_ahead.min() < -0.5  # the reference reverses at 0.6 m/s
    res = q.refine(back, np.zeros(2), goal=np.array([1.3, 0.0]), velocity=np.array([4.0, 0.0]))
    path = np.vstack([np.zeros(2), res.positions])
    ahead, side = _heading_steps(path)
    assert res.ok and ahead.min() >= -cfg.creep - 1e-5  # stops instead of backing up
    # 2. standing ego, plan pulls away sideways at 60 degrees to its heading
    d = np.array([np.cos(1.05), np.sin(1.05)])
    away = (0.5 * 1.0 * t**2)[:, None] * d
    res = q.refine(away, np.zeros(2), goal=away[-1], velocity=np.zeros(2))
    path = np.vstack([np.zeros(2), res.positions])
    ahead, side = _heading_steps(path)
    cone = lambda ahead, side: (side - np.tan(0.95 * 0.95 * DT) * np.maximum(ahead, 0) - cfg.creep).max()  # noqa: E731
    # the rows hold around each pass's linearisation point: two passes leave 0.13 m/s of the
    # reference's 0.46 m/s slide outside the cone (a third pass, passes=3, removes the rest)
    assert res.ok and cone(ahead, side) < 0.2 and cone(*_heading_steps(np.vstack([np.zeros(2), away]))) > 0.4
    assert comfort(path).ok, comfort(path).failed  # no heading jump: yaw rate and yaw accel within nuPlan's bounds
    free = QPRefiner(QPConfig(nonholonomic=False), T).refine(away, np.zeros(2), goal=away[-1], velocity=np.zeros(2))
    assert not comfort(np.vstack([np.zeros(2), free.positions])).ok  # without the rows it slides off sideways


def test_a_reference_that_reverses_fast_is_not_followed_backwards():
    """A plan at 10 m/s that brakes at 8 m/s^2 and keeps going, backwards, to a goal 176 m
    behind: the full QP step stops the car, but scores worse on the merit (the tracking cost of
    staying far from the reference outweighs the reversal's penalty), so the line search used to
    keep a half step that reversed at 27 m/s. The non-holonomic rows come first in the line
    search now: the plan stops and never goes back faster than the creep."""
    cfg = QPConfig()
    t = np.arange(1, T + 1) * DT
    for lateral in (0.0, 0.1):
        ref = np.stack([10 * t - 4 * t**2, lateral * t], 1)
        res = QPRefiner(cfg, T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))
        ahead, _ = _heading_steps(np.vstack([np.zeros(2), res.positions]))
        assert res.ok and res.passes >= 1
        assert ahead.min() >= -cfg.creep - 0.01 and res.positions[:, 0].min() > 0


def test_working_set_gives_the_all_rows_optimum():
    """The working set grown from the rows near their bound ends at the optimum of a solve that
    starts with every row (a hint of all rows: one round per pass)."""
    q = QPRefiner(QPConfig(unconstrained_first=False), T)
    for ref, vel in ((wiggly(), None), (u_turn()[1:], np.array([4.0, 0.0]))):
        a = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=vel, rows_hint=np.ones(q.m, bool))
        b = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=vel)
        assert a.ok and b.ok and b.passes >= 1 and a.solves == a.passes
        assert np.abs(a.positions - b.positions).max() < 1e-4


def test_shift_rows_moves_each_block_on_and_keeps_the_goal_rows():
    q = QPRefiner(QPConfig(), T)
    R = q.R
    rows = np.zeros(q.m, bool)
    rows[[0, 5, R + R - 1, 3 * R + 2, 6 * R + 1, q.m - 1]] = True
    moved = q.shift_rows(rows, 2)
    assert set(np.flatnonzero(moved)) == {3, R + R - 3, 3 * R, q.m - 1}  # row 0 and point 2 of block 6 fall off
    assert np.array_equal(q.shift_rows(rows, 0), rows)
    assert set(np.flatnonzero(q.shift_rows(rows, R))) == {q.m - 1}
    with pytest.raises(ValueError, match="rows must be"):
        q.shift_rows(rows[:-1], 1)


def test_a_rows_hint_changes_the_rounds_not_the_answer():
    """Seeded with the rows its own solve ended with, a one-pass plan takes one solve (the
    optimum over those rows meets every row: a superset changes nothing) and gives the same
    optimum; seeded with every row, or with rows moved far on, the same optimum."""
    ref = wiggly(seed=0, speed=10.0)
    q = QPRefiner(paper_qp(unconstrained_first=False, passes=1), T)
    base = q.refine(ref, np.zeros(2), goal=ref[-1])
    rows = base.rows
    assert base.ok and rows is not None and base.solves == 3  # the plain start needed two more rounds
    for hint in (rows, np.ones(q.m, bool), q.shift_rows(rows, 30)):
        r = q.refine(ref, np.zeros(2), goal=ref[-1], rows_hint=hint)
        assert r.ok and np.abs(r.positions - base.positions).max() < 1e-5
        if hint is rows:
            assert r.solves == 1


def test_margin_keeps_the_smoothed_acceleration_inside_the_comfort_bound():
    from flowplan.core.comfort import comfort, COMFORT_BOUNDS

    # speeds up from 2 to 5.5 m/s at 3.5 m/s^2, then cruises: the QP caps the speeding up below
    # nuPlan's 2.40 and reaches the same end by cruising a little faster
    t = np.arange(1, T + 1) * DT
    ref = np.stack([np.where(t < 1, 2 * t + 1.75 * t**2, 3.75 + 5.5 * (t - 1)), np.zeros(T)], 1)
    up = COMFORT_BOUNDS["lon_accel"][1]
    peak = {}
    for m in (0.0, 0.05):
        res = QPRefiner(QPConfig(margin=m), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([2.0, 0.0]))
        peak[m] = comfort(np.vstack([np.zeros(2), res.positions])).lon_accel_max
    assert abs(peak[0.0] - up) < 1e-6 and abs(peak[0.05] - 0.95 * up) < 1e-6  # held at (1 - margin) x the bound


def test_golden_seeded_plans():
    """Three seeded noisy plans (two brake into reverse, towards goals 83 and 40 m behind, which
    the non-holonomic rows refuse: with the curvature bound they stop instead of turning round
    on the spot): statuses, passes, three refined points and the final working set's size."""
    t = np.arange(1, T + 1) * DT
    rng = np.random.default_rng(4)
    refs = [np.stack([v * t - a * t**2, 0.3 * t**2], 1) + rng.normal(0, 0.05, (T, 2))
            for v, a in ((12.0, 3.0), (8.0, 0.5), (3.0, 1.0))]
    golden = [([[0.851284886, 0.140052933], [0.681765395, 0.25129633], [0.455739406, 0.399620859]], 435),
              ([[6.087628634, 0.23662917], [24.109553882, 4.802426658], [32.018277025, 19.140523762]], 15),
              ([[1.45570055, 0.320606022], [1.274400341, 0.411392505], [1.032666729, 0.532441149]], 338)]
    q = QPRefiner(QPConfig(), T)
    for ref, (points, n_rows) in zip(refs, golden):
        r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([5.0, 0.0]))
        assert r.status == "solved" and r.passes == 2 and int(r.rows.sum()) == n_rows
        np.testing.assert_allclose(r.positions[[9, 39, 79]], points, atol=1e-6)


def test_the_start_filter_keeps_lines_and_the_first_point_and_averages_noise():
    """The Gaussian start filter (mirrored ends): a straight line at constant speed comes out
    unchanged, the first point is kept, and white noise about a line loses most of its
    variance; its taps sum to one."""
    w = _gauss_weights(3.0)
    assert len(w) == 19 and abs(w.sum() - 1.0) < 1e-15 and np.allclose(w, w[::-1])
    line = np.stack([np.linspace(0, 40, 81), np.linspace(5, -3, 81)], 1)
    np.testing.assert_allclose(_smooth(line, w), line, atol=1e-12)
    noisy = line + np.random.default_rng(0).normal(0, 0.1, line.shape)
    out = _smooth(noisy, w)
    assert np.array_equal(out[0], noisy[0])
    assert np.var(out[10:-10] - line[10:-10]) < 0.1 * np.var(noisy[10:-10] - line[10:-10])


def test_strided_or_integer_inputs_reuse_the_compiled_passes():
    """A planner hands the QP strided views (the x, y of its (K, T, 4) states) and may hand
    integer or list inputs: each is converted once, so the compiled set-up and passes keep
    the one variant the warm-up compiled (a second one would compile inside a drive)."""
    q = QPRefiner(QPConfig(), T)
    q.refine(wiggly(seed=0, speed=10.0), np.zeros(2))  # compiled (or loaded) here, contiguous
    before = (len(qpm._prepare.signatures), len(qpm._passes.signatures), len(qpm._refine.signatures))
    states = np.zeros((2, T, 4))
    states[..., :2] = wiggly(seed=2, speed=8.0) + np.random.default_rng(1).normal(0, 0.05, (T, 2))
    r = q.refine(states[1, :, :2], [0, 0], goal=states[1, -1, :2], velocity=[8, 0], rows_hint=np.ones(q.m, int))
    assert r.status == "solved"
    if hasattr(qpm._prepare, "signatures"):  # compiled by numba
        assert (len(qpm._prepare.signatures), len(qpm._passes.signatures), len(qpm._refine.signatures)) == before


# ----------------------------------------------------------------------------- clearance rows
def _car(x: float | np.ndarray, y: float = 0.0, size=(4.5, 2.0)) -> qpm.Obstacles:
    """A car box at x (scalar: standing; (T,): moving) and y, heading +x, as the QP's obstacles;
    the ego 4.8 x 2 m."""
    xy = np.zeros((1, T, 2))
    xy[0, :, 0], xy[0, :, 1] = x, y
    return qpm.discs_of_boxes(xy, np.zeros((1, T)), np.array([size[0]]), np.array([size[1]]), np.ones((1, T), bool),
                              (4.8, 2.0))


def test_clearance_rows_stop_the_plan_behind_a_standing_car():
    ref = np.stack([10 * TIME, 0 * TIME], 1)  # 10 m/s straight through a car standing at 40 m
    cfg = QPConfig(clearance=1.0)
    r = QPRefiner(cfg, T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]), obstacles=_car(40.0))
    assert r.ok
    # the ego's front stays behind the car's rear disc by the clearance (discs: 3 of radius
    # hypot(0.75, 1) = 1.25 m, the rear one centred 1.5 m behind the car's centre)
    limit = 40.0 - 1.5 - 1.25 - 2.4 - cfg.clearance
    assert r.positions[:, 0].max() <= limit + 5e-3 and r.positions[:, 0].max() > limit - 0.5
    assert np.diff(r.positions[:, 0]).min() >= -1e-3  # no reversing
    assert r.after.acc_max < 1e-6  # within the braking limit


def test_clearance_rows_leave_alone_what_is_beside_behind_or_absent():
    ref = np.stack([10 * TIME, 0 * TIME], 1)
    plain = QPRefiner(QPConfig(), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))
    q = QPRefiner(QPConfig(clearance=1.0), T)
    for obstacles in (None, _car(10 * TIME + 5, y=3.5), _car(8 * TIME - 10)):  # none, the next lane, slower behind
        r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]), obstacles=obstacles)
        assert np.array_equal(r.positions, plain.positions)
    for seed in range(3):  # with no obstacle the clearance QP is the plain QP, bit for bit
        ref = wiggly(seed)
        assert np.array_equal(q.refine(ref, np.zeros(2), goal=ref[-1]).positions,
                              QPRefiner(QPConfig(), T).refine(ref, np.zeros(2), goal=ref[-1]).positions)
    with pytest.raises(ValueError, match="obstacles"):
        q.refine(ref, np.zeros(2), obstacles=qpm.Obstacles(np.zeros((T - 1, 3, 2)), np.ones(3), np.ones((T - 1, 3), bool),
                                                           np.array([4.8, 2.0])))


def test_clearance_rows_follow_a_slower_leader_and_yield_to_a_crossing_pedestrian():
    ref = np.stack([10 * TIME, 0 * TIME], 1)
    q = QPRefiner(QPConfig(clearance=1.0), T)
    lead = 20 + 5 * TIME  # 5 m/s, 20 m ahead
    r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]), obstacles=_car(lead))
    gap = lead - r.positions[:, 0]
    assert gap.min() >= 1.5 + 1.25 + 2.4 + 1.0 - 1e-3  # never closer than the clearance behind it
    # a pedestrian (0.5 m) crossing 30 m ahead from y = -4 to 4 at 1 m/s, on the ego's way for t = 2.5 .. 5.5 s
    xy = np.zeros((1, T, 2))
    xy[0, :, 0], xy[0, :, 1] = 30.0, -4.0 + TIME
    ped = qpm.discs_of_boxes(xy, np.full((1, T), np.pi / 2), np.array([0.5]), np.array([0.5]), np.ones((1, T), bool),
                             (4.8, 2.0))
    r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]), obstacles=ped)
    on_way = np.abs(xy[0, :, 1]) < 1.0 + qpm._cover(0.5, 0.5)[1]  # (the limit fades out over the margin beyond)
    assert on_way.any() and (r.positions[on_way, 0] <= 30.0 - 2.4 - 1.0 + 1e-3).all()
    assert r.positions[-1, 0] > 30.0  # and goes on once it has crossed


def test_shift_rows_moves_the_clearance_rows_on():
    q = QPRefiner(QPConfig(clearance=1.0), T)
    g = 7 * (T - 1)
    rows = np.zeros(q.m, bool)
    rows[[g + 1, g + 4, g + 4 + 2, q.m - 1]] = True  # a goal row, clearance rows of points 1, 3 and T
    assert set(np.flatnonzero(q.shift_rows(rows, 2))) == {g + 1, g + 4, q.m - 3}


def _curvatures(path: np.ndarray, min_speed: float = 0.5) -> np.ndarray:
    """|heading change| / distance between consecutive central velocities faster than min_speed."""
    v = (path[2:] - path[:-2]) / (2 * DT)
    speed = np.linalg.norm(v, axis=1)
    h = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    moving = (speed[1:] >= min_speed) & (speed[:-1] >= min_speed)
    return (np.abs(np.diff(h)) / (0.5 * (speed[1:] + speed[:-1]) * DT))[moving]


def test_the_plan_turns_no_sharper_than_the_car_steers():
    """From a stand, a reference that turns 90 degrees to the right on a 1-m radius within its
    first 3 s (curvature 1 1/m, beyond the 0.3 the car steers): the refined plan's curvature
    stays near the bound, so it turns wider; without the bound it keeps the sharp turn."""
    t = np.arange(1, T + 1) * DT
    s = 0.25 * t**2  # 0.5 m/s^2 from a stand
    arc = np.minimum(s, np.pi / 2)  # 1-m radius: arc length = angle
    ref = np.stack([np.sin(arc), -(1 - np.cos(arc)) - np.maximum(s - np.pi / 2, 0)], 1)
    assert _curvatures(np.vstack([np.zeros(2), ref])).max() > 0.9
    cfg = QPConfig()
    res = QPRefiner(cfg, T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.zeros(2))
    path = np.vstack([np.zeros(2), res.positions])
    assert res.ok
    assert _curvatures(path).max() < 1.2 * cfg.max_curvature  # the rows hold around each pass's linearisation
    free = QPRefiner(QPConfig(max_curvature=None), T).refine(ref, np.zeros(2), goal=ref[-1], velocity=np.zeros(2))
    assert _curvatures(np.vstack([np.zeros(2), free.positions])).max() > 2 * cfg.max_curvature
