"""PIQP as the referee of our interior-point solver: one linearised pass of the refinement QP
(all rows, no working set), built from the refiner's own pattern and solved by a library.
PIQP is a dev dependency (pip install -e .[dev]); flowplan itself never imports it."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from flowplan.refine import QPRefiner
from flowplan.refine import qp as qpm


def first_pass(q: QPRefiner, ref: np.ndarray, goal: np.ndarray | None = None,
               velocity: np.ndarray | None = None, obstacles: qpm.Obstacles | None = None) -> tuple:
    """(c, G (CSC, the pass's values), h_l, h_u) of the first pass of ``q.refine(ref, 0, goal,
    velocity=velocity, obstacles=obstacles)`` with the current point at the origin."""
    nan2 = np.full(2, np.nan)
    ref = np.ascontiguousarray(ref, np.float64)
    g = nan2 if goal is None else np.asarray(goal, np.float64)
    v = nan2 if velocity is None else np.asarray(velocity, np.float64)
    valid, st = qpm._prepare(ref, np.zeros(2), g, goal is not None, np.array([v[0], v[1], 0.0]), q._prm, q._pat,
                             q._obstacles(obstacles))
    assert valid
    vals, h_l, h_u = q._pat.csc_const.copy(), np.empty(q.m), np.empty(q.m)
    qpm._linearise(st.Q, st.E, st.u.copy(), st, q._prm, q._pat, vals, h_l, h_u)
    G = qpm._row_pattern(q.T, q.n, q.clear)[0]
    G.data[:] = vals
    return st.c, G, h_l, h_u


def quadratic(q: QPRefiner) -> sp.csc_matrix:
    """The refinement's P (n, n), upper triangle."""
    return qpm._cost(q.cfg, q.T, q.n)[0]


def piqp_solve(q: QPRefiner, c, G, h_l, h_u) -> np.ndarray:
    """PIQP's answer (n,) of min 1/2 x'Px + c'x s.t. h_l <= Gx <= h_u, slacks >= 0."""
    import piqp

    x_l = np.full(q.n, -np.inf)
    x_l[2 * q.T:] = 0.0
    s = piqp.SparseSolver()
    s.settings.eps_abs = s.settings.eps_rel = q.cfg.eps
    s.settings.verbose = False
    s.setup(quadratic(q), c, None, None, G, h_l, h_u, x_l, np.full(q.n, np.inf))
    assert s.solve() == piqp.PIQP_SOLVED
    return np.array(s.result.x)


def ours_solve(q: QPRefiner, c, G, h_l, h_u) -> np.ndarray:
    """Our solver's answer (n,) of the same problem, all rows, started cold."""
    x, status, _, _ = qpm.solve_two_sided(q._band, c, G.data, h_l, h_u, np.ones(q.m, bool), np.zeros(q.n),
                                         np.zeros((0, 2)), 0.0)
    assert status == qpm.ipm_SOLVED
    return x
