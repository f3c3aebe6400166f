"""The banded interior-point solver (flowplan.refine.ipm): its factorisation against dense
linear algebra, closed-form optima with hard and soft rows, the refinement QP against the referee PIQP, and
an infeasible problem that ends with a status instead of an answer."""

import numpy as np
import pytest

from flowplan.refine import QPConfig, QPRefiner, ipm
from flowplan.refine import qp as qpm
import referee  # tests/refine/referee.py


def _band(A: np.ndarray, p: int) -> np.ndarray:
    """Lower band (layout of ipm: B[i, k] = A[i, i - k]) of a symmetric matrix."""
    n = len(A)
    B = np.zeros((n, p + 1))
    for k in range(p + 1):
        B[k:, k] = np.diagonal(A, -k)
    return B


def test_banded_cholesky_solves_like_dense_algebra():
    rng = np.random.default_rng(0)
    n, p = 40, 5
    S = rng.normal(size=(n, n))
    A = np.where(np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= p, S + S.T, 0.0)
    A += np.diag(np.abs(A).sum(1) + 1.0)  # diagonally dominant, band p: SPD
    L, inv_diag = np.zeros((n, p + 1)), np.zeros(n)
    assert ipm._factor(_band(A, p), L, inv_diag)
    r = rng.normal(size=n)
    out = np.empty(n)
    ipm._solve_factored(L, inv_diag, r, out)
    np.testing.assert_allclose(out, np.linalg.solve(A, r), rtol=1e-12, atol=1e-12)
    Lfull = np.zeros((n, n))
    for k in range(p + 1):
        Lfull[np.arange(k, n), np.arange(n - k)] = L[k:, k]
    np.testing.assert_allclose(Lfull, np.linalg.cholesky(A), atol=1e-12)
    hx = np.empty(n)
    ipm._band_matvec(_band(A, p), r, hx)
    np.testing.assert_allclose(hx, A @ r, atol=1e-12)
    assert not ipm._factor(_band(-A, p), L, inv_diag)  # not positive definite: reported, not NaN


def _solve(H, q, rows, b, w=None, soft=None, x0=None, lam0=None, delta=0.0, lam=False):
    """The kernel on a tiny problem: rows as dense (m, n) coefficient arrays; (x, s, status,
    iterations), and the multipliers with ``lam``. ``delta`` > 0: warm from x0, lam0."""
    H = np.asarray(H, float)
    n = len(H)
    rows = np.atleast_2d(np.asarray(rows, float))
    cols = np.tile(np.arange(n), (len(rows), 1))
    m = len(rows)
    soft = np.zeros(m, bool) if soft is None else np.asarray(soft, bool)
    w = np.zeros(m) if w is None else np.asarray(w, float)
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, float)
    lam0 = np.zeros(m) if lam0 is None else np.asarray(lam0, float)
    out = ipm.solve_banded_qp(_band(H, n - 1), np.asarray(q, float), ipm.Rows(cols, rows, np.asarray(b, float), w, soft),
                              1e-12, 100, x0, lam0, delta)
    return out if lam else out[:4]


@pytest.mark.parametrize("w, x_opt, s_opt", [(None, 1.0, 0.0), (1.0, 2.0, 1.0), (5.0, 1.0, 0.0)])
def test_hard_and_soft_rows_in_closed_form(w, x_opt, s_opt):
    # min x^2 / 2 - 3 x  s.t.  x <= 1 (+ s, at w per unit): the unconstrained optimum x = 3 pays a
    # marginal cost of 3 - x; a slack at w = 1 is cheaper from x = 2 on, at w = 5 never
    soft = None if w is None else [True]
    x, s, status, _ = _solve([[1.0]], [-3.0], [[1.0]], [1.0], None if w is None else [w], soft)
    assert status == ipm.SOLVED
    assert abs(x[0] - x_opt) < 1e-9 and abs(s[0] - s_opt) < 1e-9


def test_two_variables_with_an_active_and_an_idle_row():
    # min |x - (2, 1)|^2 s.t. x0 + x1 <= 2 (binds: projection onto the line), x0 - x1 <= 5 (idle)
    H = 2 * np.eye(2)
    q = -2 * np.array([2.0, 1.0])
    x, _, status, _ = _solve(H, q, [[1.0, 1.0], [1.0, -1.0]], [2.0, 5.0])
    assert status == ipm.SOLVED
    np.testing.assert_allclose(x, [1.5, 0.5], atol=1e-9)


def test_zero_coefficients_anywhere_in_a_row_change_nothing():
    """The kernel skips a row's zero coefficients (the padding of rows with fewer variables): a
    zero between two variables, a row of zeros only (0 <= 1, hard or soft) and the same rows
    without their zero columns give the same optimum, the closed-form projection."""
    # min |x - (2, 5, 1)|^2 s.t. x0 + x2 <= 2 (binds), x1 <= 9 (idle), 0 <= 1 (both kinds)
    H, q = 2 * np.eye(3), -2 * np.array([2.0, 5.0, 1.0])
    rows = [[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    x, s, status, _ = _solve(H, q, rows, [2.0, 9.0, 1.0, 1.0], [0.0, 0.0, 0.0, 3.0], [False, False, False, True])
    assert status == ipm.SOLVED
    np.testing.assert_allclose(x, [1.5, 5.0, 0.5], atol=1e-9)
    assert abs(s[3]) < 1e-9
    x2, _, status2, _ = _solve(H, q, rows[:2], [2.0, 9.0])
    assert status2 == ipm.SOLVED
    np.testing.assert_allclose(x, x2, atol=1e-9)


def test_a_warm_start_reaches_the_same_optimum_from_any_guess():
    """The warm start (delta > 0) from the answer itself, from a perturbed problem's answer and
    from a guess that violates every row: the closed-form optimum each time, with the KKT
    multipliers; from the answer it takes fewer iterations than cold."""
    # min |x - (2, 1)|^2  s.t.  x0 + x1 <= 2 (hard), x0 - x1 <= 5 (idle), x0 <= 1.2 + s at w = 0.5 per
    # unit (soft). Holding x0 at 1.2 would need lam2 = 1.2 > w, so the slack is used: lam2 = 0.5, and
    # 2 (x0 - 2) + lam0 + 0.5 = 0, 2 (x1 - 1) + lam0 = 0, x0 + x1 = 2  ->  x = (1.375, 0.625), lam0 = 0.75
    H, q = 2 * np.eye(2), -2 * np.array([2.0, 1.0])
    rows, b, w, soft = [[1.0, 1.0], [1.0, -1.0], [1.0, 0.0]], [2.0, 5.0, 1.2], [0.0, 0.0, 0.5], [False, False, True]
    x_opt, lam_opt = np.array([1.375, 0.625]), np.array([0.75, 0.0, 0.5])
    x, s, status, cold_iters, lam = _solve(H, q, rows, b, w, soft, lam=True)
    assert status == ipm.SOLVED
    np.testing.assert_allclose(x, x_opt, atol=1e-9)
    np.testing.assert_allclose(lam, lam_opt, atol=1e-8)
    assert abs(s[2] - 0.175) < 1e-9
    guesses = [(x, lam), (x + 0.05, lam * 1.3), (np.array([5.0, 5.0]), np.zeros(3))]
    for k, (x0, lam0) in enumerate(guesses):
        for delta in (0.01, 0.1):
            xw, sw, st, iters, lw = _solve(H, q, rows, b, w, soft, x0=x0, lam0=lam0, delta=delta, lam=True)
            assert st == ipm.SOLVED
            np.testing.assert_allclose(xw, x_opt, atol=1e-9)
            np.testing.assert_allclose(lw, lam_opt, atol=1e-8)
            assert abs(sw[2] - 0.175) < 1e-9
            if k == 0:
                assert iters < cold_iters


def test_the_second_pass_warm_start_keeps_the_plans_to_the_tolerance():
    """The refinement's second pass (and later working-set rounds) start from the last solve's
    answer: against every solve started cold, the same statuses and passes, plans within 1e-5 m,
    and fewer interior-point iterations in all."""
    warm, cold = QPRefiner(QPConfig()), QPRefiner(QPConfig())
    cold._band = cold._band._replace(warm_delta=0.0)  # every solve cold
    two_pass = iters_warm = iters_cold = 0
    for ref in _plans(12, seed=3):
        a, b = warm.refine(ref, np.zeros(2), goal=ref[-1]), cold.refine(ref, np.zeros(2), goal=ref[-1])
        assert a.status == b.status == "solved" and a.passes == b.passes
        assert np.abs(a.positions - b.positions).max() < 1e-5
        two_pass += a.passes == 2
        iters_warm, iters_cold = iters_warm + a.iterations, iters_cold + b.iterations
    assert two_pass >= 3
    assert iters_warm < 0.85 * iters_cold  # 254 against 316 when written


def test_infeasible_hard_rows_end_with_a_status():
    x, _, status, iters = _solve([[1.0]], [0.0], [[1.0], [-1.0]], [-1.0, -1.0])  # x <= -1 and x >= 1
    assert status != ipm.SOLVED and iters <= 100


def _plans(n, seed=0, T=80, dt=0.1):
    """Noisy curved plans that break the limits (5 cm per point), some braking to a stop."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, T + 1) * dt
    out = []
    for i in range(n):
        v0, acc, yaw = rng.uniform(1, 15), rng.uniform(-3, 1.5), rng.uniform(-0.3, 0.3)
        speed = np.maximum(v0 + acc * t, 0)
        heading = yaw * t
        p = np.stack([np.cumsum(np.cos(heading) * speed * dt), np.cumsum(np.sin(heading) * speed * dt)], 1)
        out.append(p + rng.normal(0, 0.05, (T, 2)))
    return out


def test_one_pass_is_as_optimal_as_piqp_on_all_rows():
    """One linearised QP (all rows, no working set), ours against the referee PIQP: both
    feasible to 1e-6, an objective no worse than PIQP's (at its 1e-6 accuracy) and the same point
    to 1e-3 m. (The cost is only 2-strongly convex against ~1e3 in value: a relative gap of 1e-12
    already leaves ~1e-5 m in x, so the objective, not x, is what two solvers can agree on.)"""
    pytest.importorskip("piqp", reason="PIQP is the referee of the dev extras (pip install -e .[dev])")
    for nonholonomic, clearance in ((True, None), (False, None), (True, 1.0)):
        q = QPRefiner(QPConfig(unconstrained_first=False, passes=1, smooth_start=0.0, nonholonomic=nonholonomic,
                               clearance=clearance))
        P = referee.quadratic(q).toarray()
        P = P + P.T - np.diag(np.diag(P))
        for ref in _plans(6, seed=1):
            # with clearance rows: a car standing on the plan 60 % of the way along it
            xy = np.broadcast_to(ref[int(0.6 * len(ref))], (1, len(ref), 2))
            car = qpm.discs_of_boxes(xy, np.zeros((1, len(ref))), np.array([4.5]), np.array([2.0]),
                                     np.ones((1, len(ref)), bool), (4.8, 2.0))
            c, G, h_l, h_u = referee.first_pass(q, ref, goal=ref[-1], obstacles=car)
            xa, xb = referee.ours_solve(q, c, G, h_l, h_u), referee.piqp_solve(q, c, G, h_l, h_u)
            for x in (xa, xb):  # both feasible, with the slacks they report
                assert np.all(G @ x <= h_u + 1e-6) and np.all(G @ x >= h_l - 1e-6) and np.all(x[160:] >= -1e-9)
            fa, fb = (0.5 * x @ P @ x + c @ x for x in (xa, xb))
            assert fa <= fb + 1e-8 * abs(fb)
            assert np.abs(xa[:160] - xb[:160]).max() < 1e-3


def test_one_pass_refinement_is_the_referees_step():
    """A one-pass refinement around the raw plan (the paper's QP) whose full step the line search
    takes: the plan is the reference plus PIQP's answer of that pass, to 1e-3 m (the two solvers agree on
    the objective to 1e-8; on x to what the weakly convex cost leaves, above: up to 2e-3 m on
    one of these plans, where ours has the lower objective; the working set and the all-rows
    solve agree to 1e-4 m)."""
    pytest.importorskip("piqp", reason="PIQP is the referee of the dev extras (pip install -e .[dev])")
    q = QPRefiner(QPConfig(unconstrained_first=False, passes=1, smooth_start=0.0))
    P = referee.quadratic(q)
    P = (P + P.T).toarray() - np.diag(P.diagonal())
    checked = 0
    for ref in _plans(8, seed=4):
        r = q.refine(ref, np.zeros(2), goal=ref[-1])
        c, G, h_l, h_u = referee.first_pass(q, ref, goal=ref[-1])
        x = referee.piqp_solve(q, c, G, h_l, h_u)
        step = np.stack([x[:q.T], x[q.T:2 * q.T]], 1)
        if r.status == "solved" and np.abs(r.positions - (ref + step)).max() < 1e-2:  # the full step taken
            ours = referee.ours_solve(q, c, G, h_l, h_u)
            assert np.abs(r.positions - (ref + np.stack([ours[:q.T], ours[q.T:2 * q.T]], 1))).max() < 1e-4
            f_ours, f_piqp = (0.5 * z @ (P @ z) + c @ z for z in (ours, x))
            assert f_ours <= f_piqp + 1e-8 * abs(f_piqp)
            checked += 1
    assert checked >= 4


_PLAIN = """
import sys, json, warnings
sys.modules["numba"] = None  # as on an image without numba
warnings.simplefilter("ignore", RuntimeWarning)
import numpy as np
from flowplan.core import jit
from flowplan.refine import QPConfig, QPRefiner
t = np.arange(1, 13) * 0.1
ref = np.stack([8 * t - 6 * t**2, 0.3 * t**2], 1) + np.random.default_rng(0).normal(0, 0.03, (12, 2))
out = {"compiled": jit.COMPILED}
for nh in (True, False):
    q = QPRefiner(QPConfig(nonholonomic=nh), horizon=12)
    r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([8.0, 0]))
    out[str(nh)] = [r.status, r.positions.tolist()]
print(json.dumps(out))
"""


def test_the_kernels_run_as_plain_python_without_numba():
    """Without numba (core.jit's stand-in) the same kernels run as plain Python: the same plans,
    with and without the non-holonomic rows (rows bounded on both sides), as compiled here."""
    import json
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _PLAIN], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    plain = json.loads(res.stdout.strip().splitlines()[-1])
    assert plain["compiled"] is False
    t = np.arange(1, 13) * 0.1
    ref = np.stack([8 * t - 6 * t**2, 0.3 * t**2], 1) + np.random.default_rng(0).normal(0, 0.03, (12, 2))
    for nh in (True, False):
        q = QPRefiner(QPConfig(nonholonomic=nh), horizon=12)
        r = q.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([8.0, 0]))
        assert plain[str(nh)][0] == r.status
        np.testing.assert_allclose(np.array(plain[str(nh)][1]), r.positions, atol=1e-9)
