"""QP refinement of the ego plan (paper section IV-C, DESIGN.md section 4).

The decision variables are the *deviations* d_k = p_k - p^ref_k of the planned
points p_1 .. p_T from the flow output (p_0, the current position, is fixed and
not a variable), plus the slacks. In deviations every cost term and constraint
is centred at zero, which keeps the problem well scaled (with absolute
positions a solver can report "solved" at 1e-3 relative accuracy while the
limits are visibly violated).

    min   w_track sum_{k<T} |d_k|^2 + w_T |p_T - g|^2 + w_smooth sum_{k<=T} |d_k - d_{k-1}|^2
          + w_jerk sum_{k=1..T} |j_k|^2
          + w_acc sum s_acc + w_omega sum s_omega + w_goal (s_gx + s_gy)
    s.t.  |alpha_lin_k| <= a_lim + s_acc_k,  |omega_lin_k| <= w_lim + s_omega_k,
          |p_T - g| <= r + s_g  (per axis),   s >= 0

(d_0 = 0; the smoothing term is the paper's reference-centred velocity
smoothing, here including the last step.) The comfort term (not in the paper) is the
squared jerk j_k = (p_k - 3 p_{k-1} + 3 p_{k-2} - p_{k-3}) / dt^3 of the *absolute* path,
extended backwards by two points at the ego's current velocity (p_{-1} = p_0 - v_0 dt,
p_{-2} = p_0 - 2 v_0 dt): the plan's first steps then continue the current motion instead of
jumping to the sampled speed, and the speed profile has no zig-zag left for the comfort
bounds to catch. Without a current velocity the backward points follow the reference's
first step (no tie). alpha and omega use the central
differences of :mod:`flowplan.refine.kinematics` and are linearised around a
path Q: pass 1 around the flow output -- or around its Gaussian low-pass filter
when that scores better on the merit below (on the shipped checkpoint's jittery
plans this took the mean acceleration violation after one pass from 77 to
1.3 m/s^2 and the ADE from 4.4 to 2.4 m) -- pass 2 around the pass-1 solution (one
pass leaves the true nonlinear limits violated by up to ~1-2 m/s^2; the second
brings it near zero). Each pass's step is accepted by backtracking on the true
nonlinear merit (the objective with the slacks replaced by the real
violations): far from the linearisation point the rows can promise what the
real alpha/omega do not deliver (a U-turn reference, infeasible at the yaw-rate
limit, was otherwise "refined" into zig-zags with 2-8 rad/s spikes). The sparsity pattern of the constraint matrix is fixed
(each alpha/omega row touches three points), so a solver is set up once per
horizon and only its values change between calls.

Exact short cut (``unconstrained_first``, not in the paper): the cost is the same fixed
quadratic for every plan, so its minimiser with zero slacks is one precomputed linear map of
the linear term (~20 us). When that path already meets every true (nonlinear) limit and the
goal box, no feasible point costs less -- the slack terms are >= 0 -- so it is the QP's optimum
and no solver runs (~0.15 ms in all). On the shipped model's demo plans it holds for 46 % of
them with the non-holonomic rows below (83 % without them), agreeing with PIQP to 4e-8 m.

Non-holonomic rows (``nonholonomic``, not in the paper; hard, no slack): the path carries the
heading of a car that only drives forwards (:func:`~flowplan.refine.kinematics.car_directions`:
its last forward direction of travel, turning at most ``heading_step`` per point, held while it
stands or creeps), and each central velocity v_k may neither point backwards against the
previous point's heading u_{k-1} (v_k . u_{k-1} >= -creep) nor leave the cone of
``heading_step`` around it (|v_k x u_{k-1}| <= tan(heading_step) v_k . u_{k-1} + creep): no
reversing towards a goal behind the stopping point, no sideways creep, no turn on the spot.
The rows are linear around the linearisation path's headings. Each pass is solved by
constraint generation (``working_set``): with the rows near their bound, then with each row the
answer violates added, until none is -- the same optimum as with all 557 rows, at ~100.

Low speed: where the linearisation path moves slower than ``min_speed``,
alpha and omega are ill-posed (omega = a_lat / |v| divides by ~0). There both
rows become exact linear rows in the acceleration along the car's direction u (with the
non-holonomic rows its held heading; in the paper's QP the nearest moving direction, or the
heading now) and across it, n:
|a . u| <= a_lim and |a . n| <= w_lim * min_speed -- the lateral acceleration a
car within the yaw-rate limit can have at that speed. (Dropping the yaw-rate
row instead let the solution swing sideways wherever the reference stands
still: a U-turn test reached 26 rad/s.) A failed or infeasible solve, or a non-finite input,
returns the unrefined plan with a status; :meth:`QPRefiner.refine` never raises
for numerical trouble.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import piqp
import scipy.sparse as sp

from flowplan.core.constants import DT, PAPER_LIMITS, VEHICLE_LIMITS
from flowplan.core.jit import COMPILED, njit
from flowplan.refine import ipm
from flowplan.refine.ipm import SOLVED as ipm_SOLVED, solve_two_sided
from flowplan.refine.kinematics import (Violations, _car_directions, _fill_directions, car_directions,
                                         fill_directions, violations)

SOLVERS = ("ipm", "piqp", "osqp", "clarabel")
_WIDE = 1e3  # m/s: the bound of a row that does not apply at a point
#: how far (in each row's units) a warm start of the interior-point solver moves the last answer's
#: row values and multipliers into the interior (:func:`~flowplan.refine.ipm.solve_banded_qp`):
#: 0.01-0.1 took the same ~11 iterations on the second passes of model plans (cold: ~16)
WARM_DELTA = 0.03
_WARMED: set[str] = set()  # the solvers whose refinement this process has run once (QPRefiner._warm_up)

#: summed excess (m/s, over the plan's rows, beyond their ``creep``) of the non-holonomic rows
#: above which the line search puts them first: a path that really reverses or slides. Below it
#: the plain merit decides (the rows are linearised with the heading held, so a step meets them
#: only approximately, and a small excess is a linearisation's, not a reversal)
NONHOLONOMIC_FIRST = 1.0
# outcomes of _passes_ipm
_SOLVED, _NO_PASS, _FIRST_PASS = 0, 1, 2
# positions in QPRefiner._params, the scalars of the compiled merit
(_P_DT, _P_ACCEL_UP, _P_BRAKE, _P_W_KEEP, _P_LAT_KEEP, _P_MIN_SPEED, _P_NONHOLONOMIC, _P_HEADING_STEP, _P_TAN_STEP,
 _P_CREEP, _P_GOAL_RADIUS, _P_W_TRACK, _P_W_TERMINAL, _P_W_SMOOTH, _P_W_JERK, _P_W_ACC, _P_W_OMEGA, _P_W_GOAL) = range(18)


@dataclass(frozen=True)
class QPConfig:
    """Weights, limits and solver settings of the refinement (units: m, s, rad)."""

    dt: float = DT
    w_track: float = 1.0
    w_terminal: float = 1.0  # w_T: quadratic pull of p_T to the goal
    w_smooth: float = 10.0
    w_acc: float = 100.0  # linear slack penalties (exact penalties above the multipliers)
    w_omega: float = 100.0
    w_goal: float = 100.0
    #: m/s^2 on braking (and on speeding up unless ``accel_lim``), rad/s on |yaw rate|, m/s^2 on
    #: speeding up, m/s^2 on |lateral acceleration| (None: none); see core.constants.VEHICLE_LIMITS
    a_lim: float = VEHICLE_LIMITS["default"].a_lim
    w_lim: float = VEHICLE_LIMITS["default"].w_lim
    accel_lim: float | None = VEHICLE_LIMITS["default"].accel_lim
    lat_lim: float | None = VEHICLE_LIMITS["default"].lat_lim
    #: the share of each limit above kept free: the QP holds a plan to (1 - margin) x the limits,
    #: because the comfort metric judges Savitzky-Golay-smoothed signals, which overshoot the
    #: QP's central differences by a few per cent at a bound (2.45 for a 2.40 m/s^2 row)
    margin: float = 0.05
    #: weight of the squared jerk (m/s^3) of the absolute path (0: the paper's QP, no comfort term)
    w_jerk: float = 0.05
    #: non-holonomic rows (not in the paper): each velocity v_k stays within ``heading_step`` rad
    #: (None: (1 - margin) w_lim dt, 0.09 rad by default) of the heading the car had at the
    #: previous point u_{k-1} (the last forward direction of travel, held while it stands or
    #: creeps, else the heading now) and never points backwards against it, to a tolerance of
    #: ``creep`` m/s. A car cannot slide sideways, turn on the spot or reverse; plans that did
    #: made the comfort metric's heading jump by up to 3 rad/s
    nonholonomic: bool = True
    heading_step: float | None = None  # None: the yaw-rate limit over one step, less the margin
    creep: float = 0.05
    goal_radius: float = 0.1  # r, metres per axis (the paper's r = 0.1 m, section V-B)
    min_speed: float = PAPER_LIMITS.min_speed  # m/s: below it alpha/omega rows bound the acceleration along/across the car
    #: 1 = the paper's single linearisation; 2 = re-linearised at the first solution (unless that
    #: pass's full step already met every true limit)
    passes: int = 2
    #: optional bound (metres per coordinate) on how far a pass may move the path from its
    #: linearisation point. Off by default: the merit line search already rejects steps the
    #: linearisation over-promises, and a bound stops the goal box from pulling a far plan in
    trust_radius: float | None = None
    #: std (in steps) of the Gaussian filter whose output the first pass is linearised around,
    #: when its merit is lower than the raw plan's (0: linearise around the raw plan, as the paper)
    smooth_start: float = 3.0
    #: first try the unconstrained minimiser of the cost (one fixed linear map, ~20 us) and return it
    #: when it meets every true limit: it is then the QP's exact optimum and no solver runs
    unconstrained_first: bool = True
    #: solve each pass by constraint generation (ours and PIQP): start from the rows near their bound,
    #: add the ones the answer violates; the same optimum as with all rows, at a fraction of them
    working_set: bool = True
    #: "ipm": ours (refine.ipm), the default where numba compiles it (core.jit), else "piqp";
    #: "osqp" and "clarabel" need the dev extras (pip install -e .[dev])
    solver: str = "ipm" if COMPILED else "piqp"
    eps: float = 1e-6  # absolute/relative accuracy asked of the solver
    max_iter: int = 200


QP_PRESETS = {
    "default": QPConfig(),
    "fast": QPConfig(passes=1),  # one pass around the filtered plan: ~half the time, a little less exact
    # the paper's single linearisation around the raw plan, its limits, no comfort term
    "paper": QPConfig(passes=1, smooth_start=0.0, unconstrained_first=False, nonholonomic=False, margin=0.0,
                      solver="osqp", a_lim=PAPER_LIMITS.a_lim, w_lim=PAPER_LIMITS.w_lim,
                      accel_lim=None, lat_lim=None, w_jerk=0.0),
}


@dataclass(frozen=True)
class RefineResult:
    """positions (T, 2) refined plan (the input where the solve failed); status
    "solved" | "solved_first_pass" (pass 2 failed, pass 1 kept) | "invalid_input" |
    "failed: ..."; passes actually solved (a pass whose step does not lower the true merit
    ends the loop and moves nothing; 0 with "solved": the unconstrained optimum met every limit,
    no solver ran); solve_ms wall time of the refinement;
    before/after the :class:`~flowplan.refine.kinematics.Violations` of the input and the output
    (None for an invalid input), computed when first read: planning never reads them, and they
    cost ~0.2 ms per plan."""

    positions: np.ndarray
    status: str
    passes: int
    solve_ms: float
    #: (path before (T + 1, 2), path after, dt, a_lim, w_lim, min_speed, heading) or None
    _paths: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.status.startswith("solved")

    def _violations(self, which: int) -> Violations | None:
        if self._paths is None:
            return None
        path, (dt, a_lim, w_lim, min_speed, heading) = self._paths[which], self._paths[2:]
        return violations(path, dt, a_lim, w_lim, min_speed=min_speed, fallback_heading=heading)

    @cached_property
    def before(self) -> Violations | None:
        return self._violations(0)

    @cached_property
    def after(self) -> Violations | None:
        return self._violations(1)


# ---------------------------------------------------------------------------------- solvers
class _Backend:
    """Set up once with the fixed pattern; each solve passes new values."""

    def setup(self, P, c, G, h_l, h_u, x_l, x_u, cfg: QPConfig) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def solve(self, c, G_data, h_l, h_u, x_l, x_u, fresh=True) -> tuple[np.ndarray | None, str]:  # pragma: no cover
        raise NotImplementedError

    #: whether :meth:`solve_rows` solves with a subset of the rows (else the QP keeps them all)
    subsets = False

    def solve_rows(self, rows, c, G_data, h_l, h_u, x_l, x_u, reuse=False, warm=False):  # pragma: no cover
        """Solve with only the rows where the mask ``rows`` (m,) is True. ``reuse``: the rows are
        those of the last solve (a solver may update it in place); ``warm``: the last solve was
        of the same plan (its previous pass or working-set round), so its answer may start this
        one. Neither may change the answer beyond the tolerance."""
        raise NotImplementedError


class _Piqp(_Backend):
    """PIQP. The first pass of every plan sets the solver up afresh (0.2 ms): updating a
    used solver leaves its answer dependent, at 1e-16, on the previous problem, and a
    seeded plan must repeat bit for bit whatever was planned before. The second pass
    updates the values in place (same pattern, no new symbolic factorisation)."""

    def setup(self, P, c, G, h_l, h_u, x_l, x_u, cfg):
        self._piqp = piqp
        self.P, self.G, self.cfg = P, G.copy(), cfg
        self.s = None
        self._new(c, h_l, h_u, x_l, x_u)

    def _new(self, c, h_l, h_u, x_l, x_u, G=None):
        piqp, cfg = self._piqp, self.cfg
        s = piqp.SparseSolver()
        s.settings.eps_abs = cfg.eps
        s.settings.eps_rel = cfg.eps
        s.settings.max_iter = cfg.max_iter
        s.settings.verbose = False
        if hasattr(s.settings, "num_threads"):
            s.settings.num_threads = 1
        s.setup(self.P, c, None, None, self.G if G is None else G, h_l, h_u, x_l, x_u)
        self.s = s

    def solve(self, c, G_data, h_l, h_u, x_l, x_u, fresh=True):
        self.G.data[:] = G_data
        if fresh:
            self._new(c, h_l, h_u, x_l, x_u)
        else:
            self.s.update(c=c, G=self.G, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)
        return self._result()

    subsets = True

    def solve_rows(self, rows, c, G_data, h_l, h_u, x_l, x_u, reuse=False, warm=False):
        """Solve with only the constraint rows where the mask ``rows`` is True: set up afresh,
        or with ``reuse`` (the rows of this solver's last solve, so the same sparsity pattern)
        by updating the values in place -- no new symbolic factorisation. ``warm`` is not
        used."""
        rows = np.flatnonzero(rows)
        sub = self._rows(rows, G_data)
        if reuse:
            self.s.update(c=c, G=sub, h_l=h_l[rows], h_u=h_u[rows], x_l=x_l, x_u=x_u)
        else:
            self._new(c, h_l[rows], h_u[rows], x_l, x_u, sub)
        return self._result()

    def _rows(self, rows, G_data) -> sp.csc_matrix:
        """The rows ``rows`` of G with values ``G_data`` (CSC order)."""
        self.G.data[:] = G_data
        return self.G[rows]

    def _result(self):
        status = self.s.solve()
        if status == self._piqp.PIQP_SOLVED:
            return np.array(self.s.result.x), "solved"
        return None, f"failed: piqp {status.name if hasattr(status, 'name') else status}"


class _Osqp(_Backend):
    """OSQP wants l <= A x <= u: the slack bounds become identity rows; warm-started."""

    def setup(self, P, c, G, h_l, h_u, x_l, x_u, cfg):
        import osqp

        n = G.shape[1]
        box = np.arange(n)  # every variable gets a bound row (the pattern must not change)
        self.m = G.shape[0]
        A = sp.vstack([G, sp.csc_matrix((np.ones(len(box)), (np.arange(len(box)), box)), shape=(len(box), n))],
                      format="csc")
        # value order: the stacked CSC data comes column by column, G's entries then the box entry
        self.A = A
        Gc = G.tocsc()
        self._map = _stack_map(Gc, A, self.m)
        self.s = osqp.OSQP()
        self.s.setup(P.copy(), c.copy(), A.copy(), np.concatenate([h_l, x_l]), np.concatenate([h_u, x_u]), verbose=False, eps_abs=cfg.eps, eps_rel=cfg.eps,
                     max_iter=20 * cfg.max_iter, warm_starting=True, polishing=True)
        self._raise = {"raise_error": False}

    def solve(self, c, G_data, h_l, h_u, x_l, x_u, fresh=True):
        data = self.A.data.copy()
        data[self._map] = G_data
        # osqp 1.1.3: update(Ax=...) overwrites the array it is given, so pass a copy
        self.s.update(q=c.copy(), l=np.concatenate([h_l, x_l]), u=np.concatenate([h_u, x_u]), Ax=data.copy())
        res = self.s.solve(**self._raise)
        name = str(res.info.status).lower()
        if "solved" in name and "inaccurate" not in name and "infeasible" not in name:
            return np.array(res.x), "solved"
        return None, f"failed: osqp {res.info.status}"


class _Clarabel(_Backend):
    """Clarabel (interior point, conic form s = b - A x in the nonnegative cone); set up per
    solve (its update path needs the same data; measured in the benchmark only)."""

    def setup(self, P, c, G, h_l, h_u, x_l, x_u, cfg):
        import clarabel

        self.cl = clarabel
        self.P, self.G = P, G.copy()
        self.n = G.shape[1]
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = cfg.eps
        st.max_iter = cfg.max_iter
        st.presolve_enable = True
        self.settings = st

    def solve(self, c, G_data, h_l, h_u, x_l, x_u, fresh=True):
        self.G.data[:] = G_data
        eye = sp.identity(self.n, format="csc")
        A = sp.vstack([self.G, -self.G, eye, -eye], format="csc")
        b = np.concatenate([h_u, -h_l, x_u, -x_l])
        keep = np.isfinite(b)
        A, b = A[keep], b[keep]
        s = self.cl.DefaultSolver(self.P, c, A.tocsc(), b, [self.cl.NonnegativeConeT(len(b))], self.settings)
        sol = s.solve()
        if str(sol.status) == "Solved":
            return np.array(sol.x), "solved"
        return None, f"failed: clarabel {sol.status}"


class _BandedIpm(_Backend):
    """Our interior-point method for this problem's banded structure
    (:mod:`flowplan.refine.ipm`): all rows at once, nothing set up per plan. Set up here: the
    cost reordered point by point into a band, and for every row the positions of its values in
    ``G.data`` and of its slack, so a solve only gathers the new values."""

    def setup(self, P, c, G, h_l, h_u, x_l, x_u, cfg):
        self._ipm = ipm
        G = G.tocsc()
        n = G.shape[1]
        diag = P.diagonal()
        nd = int(np.count_nonzero(diag))
        if nd % 2 or (diag[:nd] == 0).any() or (diag[nd:] != 0).any():
            raise ValueError("ipm: the quadratic must cover the first 2T columns (x then y) and no slack")
        T = nd // 2
        # internal order point by point: internal 2k + axis <- column axis * T + k
        self._orig = orig = (np.arange(nd) % 2) * T + np.arange(nd) // 2
        inv = np.empty(nd, dtype=np.int64)
        inv[orig] = np.arange(nd)
        full = (P + P.T - sp.diags(diag)).tocsc()[:nd, :nd].toarray()[np.ix_(orig, orig)]
        # rows: each entry's row and column from the CSC pattern
        col_of = np.repeat(np.arange(n), np.diff(G.indptr))
        row_of = G.indices
        var = col_of < nd
        per_row = np.bincount(row_of[var], minlength=G.shape[0])
        K = int(per_row.max())
        m = G.shape[0]
        pad = -1  # no value: a zero
        self._pos = np.full((m, K), pad, dtype=np.int64)
        self._cols = np.full((m, K), -1, dtype=np.int64)
        fill = np.zeros(m, dtype=np.int64)
        self._slack_pos = np.full(m, pad, dtype=np.int64)
        self._slack_col = np.zeros(m, dtype=np.int64)
        for e in range(G.nnz):
            r, j = row_of[e], col_of[e]
            if j < nd:
                self._pos[r, fill[r]], self._cols[r, fill[r]] = e, inv[j]
                fill[r] += 1
            elif self._slack_pos[r] != pad:
                raise ValueError(f"ipm: row {r} has two slacks")
            else:
                self._slack_pos[r], self._slack_col[r] = e, j
        # a row with fewer than K variables (point 0 is fixed) repeats its first with a zero value
        short = self._cols < 0
        self._cols = np.where(short, self._cols[:, :1], self._cols)
        order = np.argsort(self._cols, axis=1, kind="stable")
        self._cols = np.take_along_axis(self._cols, order, 1)
        self._pos = np.take_along_axis(self._pos, order, 1)
        if (self._cols < 0).any():
            raise ValueError("ipm: every constraint row needs a point variable")
        # the band: as wide as the quadratic's or the widest row's reach, whichever is wider
        nz = np.argwhere(full != 0)
        p = max(int(np.abs(nz[:, 0] - nz[:, 1]).max()), int((self._cols[:, -1] - self._cols[:, 0]).max()))
        self._Hb = np.zeros((nd, p + 1))
        for k in range(p + 1):
            self._Hb[k:, k] = np.diagonal(full, -k)
        self.nd, self.n, self.tol, self.max_iter = nd, n, cfg.eps * 1e-6, cfg.max_iter
        self._last = None  # (x, multipliers (m, 2)) of the last solve, for a warm one
        self.warm_delta = WARM_DELTA  # 0: every solve starts cold
        # counters for tests and benchmarks: interior-point solves so far, and the iterations of
        # those that were solved
        self.solves = self.iterations = 0
        self._no_x, self._no_lam = np.zeros(n), np.zeros((0, 2))
        K = self._cols.shape[1]
        self._no_extra = (np.zeros((0, K), np.int64), np.zeros((0, K)), np.zeros(0))
        self._bounded = cfg.trust_radius is not None  # else the point variables are free: no extra rows
        self._all_rows = np.ones(m, bool)

    def solve(self, c, G_data, h_l, h_u, x_l, x_u, fresh=True):
        return self._solve(None, c, G_data, h_l, h_u, x_l, x_u, warm=not fresh)

    subsets = True

    def solve_rows(self, rows, c, G_data, h_l, h_u, x_l, x_u, reuse=False, warm=False):
        """Solve with only the rows where the mask ``rows`` is True (nothing is set up, so
        ``reuse`` changes nothing); ``warm``: start from the last solve's answer and multipliers
        (:data:`WARM_DELTA`)."""
        return self._solve(rows, c, G_data, h_l, h_u, x_l, x_u, warm)

    def _solve(self, rows, c, G_data, h_l, h_u, x_l, x_u, warm=False):
        keep = self._all_rows if rows is None else rows
        x, status, lam, iters = self._ipm.solve_two_sided(
            self._Hb, self._orig, self.n, c, G_data, self._pos, self._slack_pos, self._slack_col, self._cols, h_l,
            h_u, keep, *self._extra(x_l, x_u), self.tol, self.max_iter, *self._start(warm))
        return self._finish(x, status, lam, iters)

    def _start(self, warm: bool):
        """(x, multipliers, delta) a solve starts from: the last solve's answer where ``warm``."""
        last, self._last = (self._last if warm else None), None
        return (*last, self.warm_delta) if last is not None else (self._no_x, self._no_lam, 0.0)

    def _finish(self, x, status, lam, iters):
        self.solves += 1
        if status != self._ipm.SOLVED:
            return None, f"failed: ipm {self._ipm.STATUS_NAMES[status]}"
        self._last = (x, lam)
        self.iterations += iters
        return x, "solved"

    def _extra(self, x_l, x_u):
        """The trust radius's variable bounds as hard rows (cols, vals, b), or none."""
        nd, K = self.nd, self._cols.shape[1]
        if not self._bounded or not (np.isfinite(x_l[:nd]).any() or np.isfinite(x_u[:nd]).any()):
            return self._no_extra
        at_u, at_l = np.flatnonzero(np.isfinite(x_u[:nd])), np.flatnonzero(np.isfinite(x_l[:nd]))
        where = np.argsort(self._orig)  # a column's banded index
        cols = np.repeat(where[np.concatenate([at_u, at_l])][:, None], K, 1)
        vals = np.zeros(cols.shape)
        vals[:len(at_u), 0], vals[len(at_u):, 0] = 1.0, -1.0
        return cols, vals, np.concatenate([x_u[at_u], -x_l[at_l]])


@lru_cache(maxsize=8)
def _gauss_weights(sigma: float) -> np.ndarray:
    """A Gaussian filter of std ``sigma`` steps, 2 round(3 sigma) + 1 taps summing to 1."""
    r = max(1, int(round(3 * sigma)))
    w = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return w / w.sum()


@njit(cache=True)
def _smooth(path, w):
    """``path`` (T + 1, 2) filtered along its length by ``w`` (2r + 1,) (:func:`_gauss_weights`),
    the first point kept; the ends are mirrored about their points (index -i is 2 p_0 - p_i,
    index n - 1 + i is 2 p_(n-1) - p_(n-1-i)) so a straight line stays a straight line."""
    n = path.shape[0]
    r = (w.shape[0] - 1) // 2
    out = np.empty_like(path)
    for a in range(2):
        for i in range(n):
            t = 0.0
            for j in range(-r, r + 1):
                k = i + j
                if k < 0:
                    v = 2 * path[0, a] - path[min(-k, n - 1), a]
                elif k > n - 1:
                    v = 2 * path[n - 1, a] - path[max(2 * (n - 1) - k, 0), a]
                else:
                    v = path[k, a]
                t += w[j + r] * v
            out[i, a] = t
        out[0, a] = path[0, a]
    return out


def _stack_map(G: sp.csc_matrix, A: sp.csc_matrix, m: int) -> np.ndarray:
    """Positions in A.data (A = [G; box rows], CSC) of G.data's entries, in G.data order."""
    out = np.empty(G.nnz, dtype=np.int64)
    for j in range(G.shape[1]):
        a0, a1 = A.indptr[j], A.indptr[j + 1]
        g0, g1 = G.indptr[j], G.indptr[j + 1]
        rows = A.indices[a0:a1]
        out[g0:g1] = a0 + np.flatnonzero(rows < m)
    return out


def _backend(name: str) -> _Backend:
    if name == "ipm":
        return _BandedIpm()
    if name == "piqp":
        return _Piqp()
    if name == "osqp":
        return _Osqp()
    if name == "clarabel":
        return _Clarabel()
    raise ValueError(f"unknown QP solver {name!r}: one of {', '.join(SOLVERS)}")


# ---------------------------------------------------------------------------------- problem
class QPRefiner:
    """The refinement QP for a horizon of T planned points; one solver, set up once."""

    def __init__(self, cfg: QPConfig = QPConfig(), horizon: int = 80):
        if horizon < 3:
            raise ValueError("horizon must be >= 3")
        if cfg.passes < 1:
            raise ValueError("passes must be >= 1")
        self.cfg = cfg
        self.T = T = horizon
        self.R = R = T - 1  # interior points k = 1 .. T - 1 carry alpha/omega rows
        self.n = 2 * T + 2 * R + 2
        self._sa = 2 * T  # first alpha slack column
        self._sw = 2 * T + R
        self._sg = 2 * T + 2 * R
        # jerk rows over [p_-2, p_-1, p_0, p_1 .. p_T]: the fixed three points' part and the variables'
        self._d3 = d3 = np.array([-1.0, 3.0, -3.0, 1.0]) / cfg.dt**3
        full = np.zeros((T, T + 3))
        for k in range(T):
            full[k, k:k + 4] = d3
        self._J_fixed, self._J_var = full[:, :3], full[:, 3:]
        self._ghost = np.zeros((3, 2))
        self._tan_step = float(np.tan(self._heading_step))
        lat = -1.0 if cfg.lat_lim is None else (1 - cfg.margin) * cfg.lat_lim
        #: the scalars the compiled merit and line search read, as one array (_P_* indices)
        self._params = np.array([cfg.dt, self._accel_up, self._brake, (1 - cfg.margin) * cfg.w_lim, lat,
                                 cfg.min_speed, float(cfg.nonholonomic), self._heading_step, self._tan_step,
                                 cfg.creep, cfg.goal_radius, cfg.w_track, cfg.w_terminal, cfg.w_smooth, cfg.w_jerk,
                                 cfg.w_acc, cfg.w_omega, cfg.w_goal])
        # the start filter (cfg.smooth_start > 0; an empty array: none)
        self._smooth_weights = _gauss_weights(float(cfg.smooth_start)) if cfg.smooth_start > 0 else np.zeros(0)
        # central velocity and second difference over the points k-1, k, k+1 of a row
        self._cv = np.array([-1.0 / (2 * cfg.dt), 0.0, 1.0 / (2 * cfg.dt)])
        self._ca = np.array([1.0, -2.0, 1.0]) / cfg.dt**2
        self._build_pattern()
        self._build_cost()
        # per row: how close (in its own units) to its bound a row must be at the start point to
        # enter the first working set: a quarter of the limit, 0.05 m/s for the velocity rows
        # (wider sets cost more per solve than the extra rounds they save; measured on the demo's plans)
        scale = np.zeros(self.m)
        scale[:2 * R] = 0.25 * cfg.a_lim
        scale[2 * R:4 * R] = 0.25 * cfg.w_lim
        scale[4 * R:7 * R] = 0.05
        self._row_scale = scale
        self._no_rows = np.zeros(0, bool)
        self._nan2 = np.full(2, np.nan)
        self._nan2.flags.writeable = False
        self._tol_rows = np.full(self.m, 10 * cfg.eps)  # a row the working set's answer violates by more
        x_l = np.full(self.n, -1.0)
        x_l[self._sa:] = 0.0
        self._x_l, self._x_u = x_l, np.full(self.n, np.inf)
        self._x_l_free = x_l.copy()
        self._x_l_free[:2 * T] = -np.inf
        for a in (self._x_l, self._x_u, self._x_l_free):
            a.flags.writeable = False
        self._solver = _backend(cfg.solver)
        #: the passes as one compiled call (_refine_compiled) where our solver runs them with the
        #: working set and no trust radius (the default); False: the Python passes (the same plans)
        self._compiled_passes = cfg.solver == "ipm" and cfg.working_set and cfg.trust_radius is None
        self._solver.setup(self._P, self._c0.copy(), self._G, *self._bounds_placeholder(), x_l, self._x_u, cfg)
        if cfg.solver not in _WARMED:
            self._warm_up()

    def _warm_up(self) -> None:
        """Refine one plan that brakes too hard, once per process and solver: numba compiles (or
        loads from its cache, ~0.2 s) every kernel of the refinement here rather than inside the
        first plan of a closed loop (and PIQP / OSQP load their libraries)."""
        _WARMED.add(self.cfg.solver)
        t = np.arange(1, self.T + 1) * self.cfg.dt
        ref = np.stack([10 * t - 4 * t**2, 0.1 * t], 1)
        self.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))

    # -- pattern: rows [alpha upper (R), alpha lower (R), omega upper (R), omega lower (R),
    #    forward velocity (R), heading cone left (R), right (R), goal (4)]; the last three blocks
    #    carry no slack
    def _build_pattern(self):
        T, R = self.T, self.R
        rows, cols = [], []
        entry = 0
        slot_index = np.full((7, R, 3, 2), -1, dtype=np.int64)  # block, row, offset, axis -> COO entry
        slack_entries = []
        for blk in range(7):
            for r in range(R):
                k = r + 1
                row = blk * R + r
                for o in range(3):
                    j = k - 1 + o  # point index 0 .. T; 0 is fixed
                    if j == 0:
                        continue
                    for ax in range(2):
                        rows.append(row)
                        cols.append(ax * T + j - 1)
                        slot_index[blk, r, o, ax] = entry
                        entry += 1
                if blk >= 4:
                    continue
                rows.append(row)
                cols.append((self._sa if blk < 2 else self._sw) + r)
                slack_entries.append((entry, -1.0 if blk % 2 == 0 else 1.0))
                entry += 1
        goal_rows = 7 * R
        for ax in range(2):
            for sign_i, sign in enumerate((-1.0, 1.0)):
                row = goal_rows + 2 * ax + sign_i
                rows += [row, row]
                cols += [ax * T + T - 1, self._sg + ax]
                slack_entries.append((entry, 1.0))  # d_T coefficient
                slack_entries.append((entry + 1, sign))
                entry += 2
        self.m = goal_rows + 4
        rows, cols = np.array(rows), np.array(cols)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        csc_pos = np.empty(len(rows), dtype=np.int64)
        csc_pos[order] = np.arange(len(rows))
        coo_values = np.zeros(len(rows))
        for e, val in slack_entries:
            coo_values[e] = val
        # the fixed values (slack and goal coefficients) and each slot's entry, in G.data's order
        self._csc_const = np.empty_like(coo_values)
        self._csc_const[csc_pos] = coo_values
        self._slot_csc = np.where(slot_index >= 0, csc_pos[np.maximum(slot_index, 0)], -1)
        self._G = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(self.m, self.n))
        self._G.sort_indices()
        assert self._G.nnz == len(rows)
        self._G.data[:] = self._csc_const

    def _build_cost(self):
        cfg, T = self.cfg, self.T
        D = sp.diags([np.ones(T), -np.ones(T - 1)], [0, -1], shape=(T, T))  # rows: d_1, d_2 - d_1, ...
        track = np.ones(T)
        track[-1] = 0.0
        last = np.zeros(T)
        last[-1] = 1.0
        Pa = 2 * (cfg.w_track * sp.diags(track) + cfg.w_terminal * sp.diags(last) + cfg.w_smooth * (D.T @ D))
        if cfg.w_jerk > 0:
            J = sp.csc_matrix(self._J_var)
            Pa = Pa + 2 * cfg.w_jerk * (J.T @ J)
        # the cost is the same for x and y and fixed: its inverse maps the linear term to the
        # unconstrained minimiser (cfg.unconstrained_first)
        self._Pa_inv = np.linalg.inv(Pa.toarray())
        P = sp.block_diag([Pa, Pa, sp.csc_matrix((self.n - 2 * T, self.n - 2 * T))], format="csc")
        self._P = sp.triu(P, format="csc")
        c = np.zeros(self.n)
        c[self._sa:self._sw] = cfg.w_acc
        c[self._sw:self._sg] = cfg.w_omega
        c[self._sg:] = cfg.w_goal
        self._c0 = c

    def _variable_bounds(self, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Slacks >= 0; deviations within the trust radius of the linearisation point (without
        one: the same two arrays every pass, which the solvers only read)."""
        T, tr = self.T, self.cfg.trust_radius
        if tr is None:
            return self._x_l_free, self._x_u
        x_l, x_u = self._x_l.copy(), self._x_u.copy()
        e = np.concatenate([E[1:, 0], E[1:, 1]])
        x_l[:2 * T], x_u[:2 * T] = e - tr, e + tr
        return x_l, x_u

    def _bounds_placeholder(self):
        return np.full(self.m, -1.0), np.full(self.m, 1.0)

    # -- one linearisation
    def _linear_rows(self, Q: np.ndarray, E: np.ndarray, fallback: np.ndarray, goal_dev: np.ndarray,
                     u: np.ndarray | None = None):
        """G values (CSC order), h_l, h_u for the linearisation path Q (T + 1, 2) whose
        deviation from the reference is E (T + 1, 2); goal_dev = g - p^ref_T; ``u`` (T - 1, 2)
        the car's directions along Q where the caller has them (the merit that evaluated Q
        found them; None: computed here). Compiled: :func:`_linearise`."""
        if u is None:
            u = self._directions(Q, fallback)
        return _pass_rows(np.ascontiguousarray(Q, np.float64), np.ascontiguousarray(E, np.float64), u,
                          np.ascontiguousarray(fallback, np.float64), np.ascontiguousarray(goal_dev, np.float64),
                          self._params, self._cv, self._ca, self._slot_csc, _WIDE, self._csc_const)

    #: the rows (a (m,) mask) of the working set the last :meth:`refine` ended with; None where it
    #: ended without one (the short cut, all rows, a failure) -- what an online planner carries
    #: into its next tick's first working set (:meth:`shift_rows`)
    last_rows: np.ndarray | None = None

    def refine(self, ref: np.ndarray, current: np.ndarray, goal: np.ndarray | None = None,
               heading: float = 0.0, velocity: np.ndarray | None = None,
               rows_hint: np.ndarray | None = None) -> RefineResult:
        """Refine one plan: ref (T, 2) planned points after the current position ``current``
        (2,), ``goal`` (2,) (None: the plan's own end), ``heading`` the ego's heading now
        (direction used while the whole plan stands still), ``velocity`` (2,) the ego's
        velocity now, which the comfort term's first steps continue (None: the plan's own).
        ``rows_hint`` (m,) bool: rows to put in the first working set besides those near their
        bound (the last tick's, :meth:`shift_rows`). It changes how many rounds the working set
        takes, not the answer: the rounds end only when no row is violated."""
        self.last_rows = None
        return self._refine(ref, current, goal, heading, velocity, rows_hint)

    def shift_rows(self, rows: np.ndarray, steps: int) -> np.ndarray:
        """The rows (m,) of a plan made ``steps`` steps earlier, moved to the same moments of
        time in a plan made now: each block's row of interior point k + steps becomes that of
        point k (the last ``steps`` of each block start empty); the goal box rows stay."""
        rows = np.asarray(rows, bool)
        if rows.shape != (self.m,):
            raise ValueError(f"rows must be ({self.m},), got {rows.shape}")
        out = np.zeros_like(rows)
        out[7 * self.R:] = rows[7 * self.R:]
        if 0 <= steps < self.R:
            blocks, moved = rows[:7 * self.R].reshape(7, self.R), out[:7 * self.R].reshape(7, self.R)
            moved[:, :self.R - steps] = blocks[:, steps:]
        return out

    def _refine(self, ref, current, goal, heading, velocity, rows_hint=None) -> RefineResult:
        cfg, T = self.cfg, self.T
        # contiguous float64 throughout: the compiled calls would compile (and run) a slower
        # variant for strided arrays, such as a planner's (K, T, 4) states' x, y
        ref = np.ascontiguousarray(ref, dtype=np.float64)
        current = np.ascontiguousarray(current, dtype=np.float64).reshape(2)
        if ref.shape != (T, 2):
            raise ValueError(f"ref must be ({T}, 2), got {ref.shape}")
        goal_in = self._nan2 if goal is None else np.ascontiguousarray(goal, np.float64).reshape(2)
        vel_in = self._nan2 if velocity is None else np.ascontiguousarray(velocity, np.float64).reshape(2)
        if rows_hint is not None:
            rows_hint = np.ascontiguousarray(rows_hint, bool)
        limits = (cfg.dt, cfg.a_lim, cfg.w_lim, cfg.min_speed, heading)
        t0 = time.perf_counter()
        shortcut = cfg.unconstrained_first and cfg.trust_radius is None
        (valid, full_rel, g_rel, fallback, c, ghost, goal_dev, free, free_dev, free_ok, E, Q, u, merit, nh) = _prepare(
            ref, current, goal_in, goal is not None, vel_in, float(heading), self._params, self._d3, self._c0,
            self._Pa_inv, shortcut, self._smooth_weights)
        if not valid:
            return RefineResult(ref.copy(), "invalid_input", 0, 0.0)
        self._ghost = ghost
        if free_ok:
            ms = (time.perf_counter() - t0) * 1e3
            return RefineResult(free[1:] + current, "solved", 0, ms, (full_rel, free, *limits))
        if self._compiled_passes:
            return self._refine_compiled(ref, current, rows_hint, t0, limits, full_rel, g_rel, fallback, c, ghost,
                                         goal_dev, free_dev, E, Q, u, merit, nh)
        best, passes, status, rows = None, 0, "failed", None
        for k in range(cfg.passes):
            G_data, h_l, h_u = self._linear_rows(Q, E, fallback, goal_dev, u)
            x_l, x_u = self._variable_bounds(E)
            try:
                if cfg.working_set and self._solver.subsets:
                    # rows near their bound at the linearisation point or at the unconstrained optimum
                    x, status_k, rows = self._solve_working_set(c, G_data, h_l, h_u, x_l, x_u, E, free_dev, rows,
                                                                rows_hint if k == 0 else None)
                    self.last_rows = rows
                else:
                    x, status_k = self._solver.solve(c, G_data, h_l, h_u, x_l, x_u, fresh=k == 0)
            except Exception as e:  # a solver error must not stop the planning loop
                x, status_k = None, f"failed: {type(e).__name__}: {e}"
            if x is None or not np.isfinite(x).all():
                status = status_k if best is None else "solved_first_pass"
                break
            # backtracking on the true (nonlinear) merit (_line_search); u gets the directions
            # along the accepted path, where the next pass linearises
            lam, cand, m, va, vw, vg, nh_c = _line_search(Q, E, x, full_rel, g_rel, fallback, self._ghost, self._params,
                                                          self._d3, merit, nh, NONHOLONOMIC_FIRST, u)
            excess = (va, vw, vg)
            E, Q = cand - full_rel, cand
            merit, nh = m, nh_c
            best = cand
            passes += 1
            status = "solved"
            if lam == 0.0:
                break
            if lam == 1.0 and not any(excess):
                break  # the full step meets every true limit: a re-linearisation would barely move it
        ms = (time.perf_counter() - t0) * 1e3
        if best is None:
            return RefineResult(ref.copy(), status, 0, ms, (full_rel, full_rel, *limits))
        return RefineResult(best[1:] + current, status, passes, ms, (full_rel, best, *limits))

    def _refine_compiled(self, ref, current, rows_hint, t0, limits, full_rel, g_rel, fallback, c, ghost, goal_dev,
                         free_dev, E, Q, u, merit, nh) -> RefineResult:
        """The passes of :meth:`_refine` as one compiled call (:func:`_passes_ipm`): our solver,
        the working set, no trust radius -- the default. The same arithmetic as the Python
        passes, so the same plans bit for bit (a test holds them to it)."""
        s, cfg = self._solver, self.cfg
        try:
            outcome, ipm_status, passes, best, rows, solves, iters = _passes_ipm(
                full_rel, g_rel, fallback, c, ghost, goal_dev, free_dev, E, Q, u, merit, nh, self._params, self._d3,
                self._cv, self._ca, self._slot_csc, _WIDE, self._csc_const, self._G.indptr, self._G.indices,
                self._row_scale, self._tol_rows, self._no_rows if rows_hint is None else rows_hint,
                cfg.passes, NONHOLONOMIC_FIRST, s._Hb, s._orig, s.n, s._pos, s._slack_pos, s._slack_col, s._cols,
                *s._no_extra, s.tol, s.max_iter, s.warm_delta)
        except Exception as e:  # a solver error must not stop the planning loop
            return RefineResult(ref.copy(), f"failed: {type(e).__name__}: {e}", 0, (time.perf_counter() - t0) * 1e3,
                                (full_rel, full_rel, *limits))
        s.solves += solves
        s.iterations += iters
        s._last = None
        self.last_rows = rows if rows.shape[0] else None
        ms = (time.perf_counter() - t0) * 1e3
        if outcome == _NO_PASS:
            status = "solved" if ipm_status == ipm.SOLVED else f"failed: ipm {ipm.STATUS_NAMES[ipm_status]}"
            return RefineResult(ref.copy(), status, 0, ms, (full_rel, full_rel, *limits))
        status = "solved" if outcome == _SOLVED else "solved_first_pass"
        return RefineResult(best[1:] + current, status, passes, ms, (full_rel, best, *limits))

    def _solve_working_set(self, c, G_data, h_l, h_u, x_l, x_u, start, free_dev, warm=None, hint=None):
        """Constraint generation: solve with the rows that bind or nearly bind at the start points
        (deviations (T + 1, 2): the linearisation point's ``start`` and the unconstrained
        optimum's ``free_dev``, empty where not computed), add every row the answer violates, repeat; when
        none is violated the answer is the full QP's optimum (its feasible set contains the full
        one's, and the answer lies in the full one). Falls back to all rows after 4 rounds.

        ``warm``: the final rows of this plan's previous pass, whose solver is still set up: the
        second pass starts from exactly those and updates that solver's values in place (no new
        set-up, 0.17 ms) -- re-linearised at the first pass's answer, the rows that bind there
        are the likeliest to bind again; our interior-point solver starts from that pass's answer
        and multipliers, as every later round does from the last round's. ``hint``: more rows (a
        mask) for the first set (a new solver set-up either way). Returns (x, status, the final
        rows as a mask or None)."""
        G = self._G
        none = self._no_rows
        keep, reuse = _start_rows(G.indptr, G.indices, G_data, start, free_dev, h_l, h_u, self._row_scale,
                                  none if hint is None else hint, none if warm is None else warm, self.n)
        g = np.empty(self.m)
        start = warm is not None  # the solver's last solve was this plan's previous pass
        for _ in range(4):
            x, status = self._solver.solve_rows(keep, c, G_data, h_l, h_u, x_l, x_u, reuse=reuse, warm=start)
            if x is None:
                return x, status, None
            if not _mark_rows(G.indptr, G.indices, G_data, x, h_l, h_u, self._tol_rows, keep, g):
                return x, status, keep
            reuse, start = False, True
        return (*self._solver.solve(c, G_data, h_l, h_u, x_l, x_u, fresh=True), None)

    def _directions(self, path: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """The car's direction at each interior row of ``path`` (T + 1, 2): the central velocity's
        where it moves; below min_speed the held one of a car driving forwards (non-holonomic rows)
        or the nearest moving one (the paper's QP)."""
        v = (path[2:] - path[:-2]) / (2 * self.cfg.dt)
        moving = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]) >= self.cfg.min_speed
        if self.cfg.nonholonomic:
            return car_directions(v, moving, fallback, self._heading_step)
        return fill_directions(v, moving, fallback)

    @property
    def _accel_up(self) -> float:
        return (1 - self.cfg.margin) * (self.cfg.a_lim if self.cfg.accel_lim is None else self.cfg.accel_lim)

    @property
    def _heading_step(self) -> float:
        cfg = self.cfg
        return (1 - cfg.margin) * cfg.w_lim * cfg.dt if cfg.heading_step is None else cfg.heading_step

    @property
    def _brake(self) -> float:
        return (1 - self.cfg.margin) * self.cfg.a_lim

    def merit(self, path: np.ndarray, ref: np.ndarray, goal: np.ndarray, fallback: np.ndarray) -> float:
        """The QP's objective with the slacks replaced by the true violations of ``path``
        (T + 1, 2) -- an exact-penalty merit function; ``ref`` the reference, ``goal`` (2,)."""
        return self._merit_parts(path, ref, goal, fallback)[0]

    def _merit_parts(self, path, ref, goal, fallback) -> tuple[float, tuple[float, float, float], float]:
        """(merit, :meth:`excess`, the non-holonomic rows' excess) of ``path`` (compiled: :func:`_merit`)."""
        path = np.ascontiguousarray(path, np.float64)
        m, va, vw, vg, vnh = _merit(path, np.ascontiguousarray(ref, np.float64), float(goal[0]), float(goal[1]),
                                    float(fallback[0]), float(fallback[1]), self._ghost, self._params, self._d3,
                                    np.empty((len(path) - 2, 2)))
        return float(m), (va, vw, vg), vnh

    def excess(self, path: np.ndarray, goal: np.ndarray, fallback: np.ndarray) -> tuple[float, float, float]:
        """Summed excess of ``path`` (T + 1, 2) over the true (nonlinear) acceleration rows, yaw-rate
        rows (the non-holonomic rows' with them) and goal box: what the slacks would have to be.
        All zero: the path meets every limit (compiled: :func:`_path_excess`)."""
        return self._merit_parts(path, path, goal, fallback)[1]


@njit(cache=True)
def _minus(a, b):
    """a - b for (N, 2) arrays, as a loop: numba's array expressions compile its broadcasting
    errors' message formatting, which was ~5 s of a fresh install's first compile."""
    out = np.empty_like(a)
    for k in range(a.shape[0]):
        out[k, 0] = a[k, 0] - b[k, 0]
        out[k, 1] = a[k, 1] - b[k, 1]
    return out


@njit(cache=True)
def _merit(path, ref, gx, gy, fx, fy, ghost, prm, d3, u):
    """The QP's objective at ``path`` (T + 1, 2) with its slacks replaced by the true violations
    -- an exact-penalty merit -- against ``ref``, goal (gx, gy), the heading now (fx, fy) and the
    ghost points; ``prm`` QPRefiner._params. Returns (merit, acceleration, yaw-rate (with the
    non-holonomic rows), goal box, non-holonomic excess); ``u`` (T - 1, 2) gets the car's
    directions along the path (:func:`_path_excess`), where a pass linearises."""
    cost = _path_cost(path, ref, gx, gy, ghost, prm[_P_W_TRACK], prm[_P_W_TERMINAL], prm[_P_W_SMOOTH],
                      prm[_P_W_JERK], d3)
    va, vw, vg, vnh = _path_excess(path, gx, gy, fx, fy, prm[_P_DT], prm[_P_ACCEL_UP], prm[_P_BRAKE],
                                   prm[_P_W_KEEP], prm[_P_LAT_KEEP], prm[_P_MIN_SPEED], prm[_P_NONHOLONOMIC] > 0.0,
                                   prm[_P_HEADING_STEP], prm[_P_TAN_STEP], prm[_P_CREEP], prm[_P_GOAL_RADIUS], u)
    merit = cost + prm[_P_W_ACC] * va + prm[_P_W_OMEGA] * (vw + vnh) + prm[_P_W_GOAL] * vg
    return merit, va, vw + vnh, vg, vnh


@njit(cache=True)
def _prepare(ref, current, goal, has_goal, velocity, heading, prm, d3, c0, Pa_inv, shortcut, smooth_w):
    """Everything a refinement computes before its first pass, in one compiled call (in a
    planning tick the Python version's ~60 small numpy operations took ~0.3 ms more than
    here, their code cold after the network ran).

    ``ref`` (T, 2), ``current`` (2,), ``goal`` (2,) (``has_goal`` False: the plan's own end),
    ``velocity`` (2,) (not finite: the plan's first step), ``heading``; ``c0`` the cost's fixed
    linear term, ``Pa_inv`` the inverse of one axis's quadratic, ``smooth_w`` the start filter
    (empty: none). Works relative to ``current`` (conditioning at world coordinates of 1e5 m).
    Returns (valid (False: a point or the goal is not finite, and nothing else is computed),
    full_rel (T + 1, 2) the reference with the current point first, g_rel, fallback (the
    heading as a unit vector), c (the linear term: the terminal pull and the jerk of the
    reference with its ghost points, Eq. of the comfort term), ghost (3, 2), goal_dev (2,),
    free (the unconstrained minimiser where ``shortcut``, else full_rel), free_dev (its
    deviation from full_rel; empty without ``shortcut``), free_ok (it meets every limit: the
    QP's exact optimum), E and Q (the first pass's deviation and path: the
    filtered plan where its merit is lower), u (Q's directions), merit, nh (Q's merit and
    non-holonomic excess))."""
    T = ref.shape[0]
    R = T - 1
    none = np.zeros((0, 2))
    valid = np.isfinite(current[0]) and np.isfinite(current[1])
    for k in range(T):
        valid = valid and np.isfinite(ref[k, 0]) and np.isfinite(ref[k, 1])
    if has_goal:
        valid = valid and np.isfinite(goal[0]) and np.isfinite(goal[1])
    if not valid:
        z2, z = np.zeros(2), np.zeros((T + 1, 2))
        return (False, z, z2, z2, c0, z, z2, z, none, False, z, z, np.zeros((R, 2)), 0.0, 0.0)
    full_rel = np.zeros((T + 1, 2))
    for k in range(T):
        full_rel[k + 1, 0] = ref[k, 0] - current[0]
        full_rel[k + 1, 1] = ref[k, 1] - current[1]
    if has_goal:
        g_rel = np.array([goal[0] - current[0], goal[1] - current[1]])
    else:
        g_rel = full_rel[T].copy()
    fallback = np.array([math.cos(heading), math.sin(heading)])
    goal_dev = np.array([g_rel[0] - full_rel[T, 0], g_rel[1] - full_rel[T, 1]])
    c = c0.copy()
    c[T - 1] = -2 * prm[_P_W_TERMINAL] * goal_dev[0]
    c[2 * T - 1] = -2 * prm[_P_W_TERMINAL] * goal_dev[1]
    dt = prm[_P_DT]
    if np.isfinite(velocity[0]) and np.isfinite(velocity[1]):
        vx0, vy0 = velocity[0], velocity[1]
    else:
        vx0, vy0 = full_rel[1, 0] / dt, full_rel[1, 1] / dt
    ghost = np.array([[-2 * vx0 * dt, -2 * vy0 * dt], [-vx0 * dt, -vy0 * dt], [0.0, 0.0]])
    w_jerk = prm[_P_W_JERK]
    if w_jerk > 0:  # the jerk of the reference itself (with the ghost points) enters linearly
        const = np.empty((T, 2))
        for a in range(2):
            for k in range(T):  # jerk row k over [p_-2, p_-1, p_0 (the ghost), p_1 .. p_T]
                j = 0.0
                for i in range(4):
                    j += d3[i] * (ghost[k + i, a] if k + i < 3 else full_rel[k + i - 2, a])
                const[k, a] = j
            for j in range(T):  # 2 w J_var' const: variable j (point j + 1) is in rows j .. j + 3
                t = 0.0
                for k in range(j, min(j + 4, T)):
                    t += d3[j + 3 - k] * const[k, a]
                c[a * T + j] += 2 * w_jerk * t
    fx, fy = fallback[0], fallback[1]
    u = np.empty((R, 2))
    free, free_dev = full_rel, none
    if shortcut:
        # the cost's minimiser with zero slacks: when it meets every true limit, no feasible
        # point costs less (the slack terms are >= 0), so it is the exact optimum of the QP
        free = full_rel.copy()
        for a in range(2):
            for i in range(T):
                t = 0.0
                for j in range(T):
                    t += Pa_inv[i, j] * c[a * T + j]
                free[i + 1, a] -= t
        free_dev = _minus(free, full_rel)
        _, va, vw, vg, _ = _merit(free, full_rel, g_rel[0], g_rel[1], fx, fy, ghost, prm, d3, u)
        if va == 0.0 and vw == 0.0 and vg == 0.0:
            return (True, full_rel, g_rel, fallback, c, ghost, goal_dev, free, free_dev, True, np.zeros_like(full_rel),
                    full_rel, u, 0.0, 0.0)
    merit, _, _, _, nh = _merit(full_rel, full_rel, g_rel[0], g_rel[1], fx, fy, ghost, prm, d3, u)
    E, Q = np.zeros_like(full_rel), full_rel
    if smooth_w.shape[0] > 0:
        # linearise the first pass around a low-pass filtered plan when that is better by the
        # merit: a jittery flow output gives alpha/omega directions that change every step
        sm = _smooth(full_rel, smooth_w)
        u_sm = np.empty((R, 2))
        m_sm, _, _, _, nh_sm = _merit(sm, full_rel, g_rel[0], g_rel[1], fx, fy, ghost, prm, d3, u_sm)
        if m_sm < merit:
            E, Q, merit, nh, u = _minus(sm, full_rel), sm, m_sm, nh_sm, u_sm
    return True, full_rel, g_rel, fallback, c, ghost, goal_dev, free, free_dev, False, E, Q, u, merit, nh


@njit(cache=True)
def _line_search(Q, E, x, full_rel, g_rel, fallback, ghost, prm, d3, merit, nh, nh_first, u):
    """Backtracking on the true (nonlinear) merit from the linearisation path ``Q`` (deviation
    ``E``) towards a pass's answer ``x``: the linearised rows can promise a reduction the real
    alpha/omega do not deliver far from the linearisation point. The non-holonomic rows are hard
    in the QP; where the path really reverses or slides (their excess ``nh`` above
    ``nh_first``) a step that halves it is taken whatever the merit, which weighs them like the
    yaw-rate rows: on a reference that reverses, it preferred to keep reversing over leaving the
    reference behind. Returns (step length (0: none taken), the path, its merit, acceleration,
    yaw-rate and goal excess, non-holonomic excess); ``u`` gets the path's directions (where no
    step is taken: unchanged)."""
    T = Q.shape[0] - 1
    step = np.zeros_like(Q)
    for k in range(T):
        step[k + 1, 0] = x[k] - E[k + 1, 0]
        step[k + 1, 1] = x[T + k] - E[k + 1, 1]
    u_c = np.empty_like(u)
    cand = np.empty_like(Q)
    for lam in (1.0, 0.5, 0.25, 0.125):
        for k in range(T + 1):
            cand[k, 0] = Q[k, 0] + lam * step[k, 0]
            cand[k, 1] = Q[k, 1] + lam * step[k, 1]
        m, va, vw, vg, nh_c = _merit(cand, full_rel, g_rel[0], g_rel[1], fallback[0], fallback[1], ghost, prm, d3,
                                     u_c)
        if m <= merit or (nh > nh_first and nh_c <= 0.5 * nh):
            for k in range(u.shape[0]):
                u[k, 0], u[k, 1] = u_c[k, 0], u_c[k, 1]
            return lam, cand, m, va, vw, vg, nh_c
    return 0.0, Q, merit, 0.0, 0.0, 0.0, nh


@njit(cache=True)
def _pass_rows(Q, E, u, fallback, goal_dev, prm, cv, ca, slot_csc, wide, csc_const):
    """(G values in G.data's order, h_l, h_u) linearised at ``Q`` (:func:`_linearise`) with the
    limits of ``prm`` (QPRefiner._params): the rows of one pass, for the Python and the
    compiled passes alike."""
    vals = csc_const.copy()
    m = 7 * (Q.shape[0] - 2) + 4
    h_l, h_u = np.empty(m), np.empty(m)
    _linearise(Q, E, u, fallback[0], fallback[1], prm[_P_DT], prm[_P_MIN_SPEED], prm[_P_NONHOLONOMIC] > 0.0,
               prm[_P_TAN_STEP], prm[_P_ACCEL_UP], prm[_P_BRAKE], prm[_P_W_KEEP], prm[_P_LAT_KEEP], prm[_P_CREEP],
               prm[_P_GOAL_RADIUS], goal_dev[0], goal_dev[1], cv, ca, slot_csc, wide, vals, h_l, h_u)
    return vals, h_l, h_u


@njit(cache=True)
def _passes_ipm(full_rel, g_rel, fallback, c, ghost, goal_dev, free_dev, E, Q, u, merit, nh, prm, d3, cv, ca,
                slot_csc, wide, csc_const, indptr, indices, row_scale, tol_rows, hint, passes, nh_first, Hb, orig,
                n_all, pos, slack_pos, slack_col, cols_all, extra_cols, extra_vals, extra_b, tol, max_iter,
                warm_delta):
    """The passes of :meth:`QPRefiner._refine` with our solver and the working set, compiled:
    per pass the rows linearised at ``Q`` (:func:`_linearise`), the first working set
    (:func:`_start_rows`; the hint on the first pass, the last pass's rows on the second), the
    rounds of :meth:`QPRefiner._solve_working_set` (each later solve warm from the one before;
    all rows, cold, after four), the merit line search; the same steps in the same order as
    the Python passes. Returns (outcome: _SOLVED, _NO_PASS (the solver's status says why) or
    _FIRST_PASS (the second failed), the solver's last status, passes, the best path, the last
    working set (empty: none), solves, iterations of the solved solves)."""
    m = tol_rows.shape[0]
    empty_rows = np.zeros(0, np.bool_)
    all_rows = np.ones(m, np.bool_)
    rows = empty_rows
    best = full_rel
    done_passes = 0
    solves = 0
    iters = 0
    status = ipm_SOLVED
    x_last = np.zeros(n_all)
    lam_last = np.zeros((0, 2))
    have_last = False
    g = np.empty(m)
    for k in range(passes):
        vals, h_l, h_u = _pass_rows(Q, E, u, fallback, goal_dev, prm, cv, ca, slot_csc, wide, csc_const)
        keep, _ = _start_rows(indptr, indices, vals, E, free_dev, h_l, h_u, row_scale,
                              hint if k == 0 else empty_rows, rows, n_all)
        warm = rows.shape[0] > 0 and have_last  # the solver's last solve was this plan's previous pass
        found = False
        x = x_last
        for _ in range(4):
            x, status, lam, it = solve_two_sided(Hb, orig, n_all, c, vals, pos, slack_pos, slack_col, cols_all, h_l,
                                                 h_u, keep, extra_cols, extra_vals, extra_b, tol, max_iter, x_last,
                                                 lam_last, warm_delta if warm else 0.0)
            solves += 1
            have_last = status == ipm_SOLVED
            if not have_last:
                break
            iters += it
            x_last, lam_last = x, lam
            warm = True
            if not _mark_rows(indptr, indices, vals, x, h_l, h_u, tol_rows, keep, g):
                found = True
                break
        rows = keep if found else empty_rows
        if have_last and not found:  # four rounds: all rows, afresh
            x, status, lam, it = solve_two_sided(Hb, orig, n_all, c, vals, pos, slack_pos, slack_col, cols_all, h_l,
                                                 h_u, all_rows, extra_cols, extra_vals, extra_b, tol, max_iter,
                                                 x_last, lam_last, 0.0)
            solves += 1
            have_last = status == ipm_SOLVED
            if have_last:
                iters += it
                x_last, lam_last = x, lam
        finite = have_last
        for j in range(x.shape[0]):
            finite = finite and np.isfinite(x[j])
        if not finite:
            if not have_last:
                rows = empty_rows
            return (_NO_PASS if done_passes == 0 else _FIRST_PASS), status, done_passes, best, rows, solves, iters
        lam_s, cand, m_c, va, vw, vg, nh_c = _line_search(Q, E, x, full_rel, g_rel, fallback, ghost, prm, d3, merit,
                                                          nh, nh_first, u)
        E, Q = _minus(cand, full_rel), cand
        merit, nh = m_c, nh_c
        best = cand
        done_passes += 1
        if lam_s == 0.0:
            break
        if lam_s == 1.0 and va == 0.0 and vw == 0.0 and vg == 0.0:
            break  # the full step meets every true limit: a re-linearisation would barely move it
    return _SOLVED, status, done_passes, best, rows, solves, iters


@njit(cache=True)
def _start_rows(indptr, indices, data, start, free_dev, h_l, h_u, scale, hint, warm, n):
    """The first working set (:meth:`QPRefiner._solve_working_set`) as a mask (m,): the goal box,
    every row within ``scale`` (m,) of its bound at the deviations ``start`` or ``free_dev``
    (T + 1, 2; empty: none), and the masks ``hint`` and ``warm`` (empty: none). Also whether the
    set is ``warm`` itself (the solver may then update its last problem in place)."""
    m = h_l.shape[0]
    keep = np.zeros(m, np.bool_)
    keep[m - 4:] = True
    g = np.empty(m)
    x = np.empty(n)
    margin = np.empty(m)
    for i in range(m):
        margin[i] = -scale[i]
    for E in (start, free_dev):
        if E.shape[0] == 0:
            continue
        T = E.shape[0] - 1
        for j in range(n):
            x[j] = 0.0
        for k in range(T):
            x[k] = E[k + 1, 0]
            x[T + k] = E[k + 1, 1]
        _mark_rows(indptr, indices, data, x, h_l, h_u, margin, keep, g)
    if hint.shape[0] > 0:
        for i in range(m):
            keep[i] = keep[i] or hint[i]
    reuse = warm.shape[0] > 0
    if reuse:
        for i in range(m):
            if keep[i] and not warm[i]:
                reuse = False
            keep[i] = keep[i] or warm[i]
    return keep, reuse


@njit(cache=True)
def _mark_rows(indptr, indices, data, x, h_l, h_u, margin, keep, g):
    """g = G x (G in CSC: ``indptr``, ``indices``, ``data``) and every row outside ``keep`` whose
    g is beyond its bounds widened by ``margin`` (m,) -- h_l - margin <= g <= h_u + margin -- added
    to ``keep``. Returns whether one was added. (The working set's test of its start points,
    with a negative margin, and of its answers; compiled, as scipy's product and numpy's masks
    cost ~15 us a test here.)"""
    m = g.shape[0]
    for i in range(m):
        g[i] = 0.0
    for j in range(x.shape[0]):
        xj = x[j]
        if xj != 0.0:
            for e in range(indptr[j], indptr[j + 1]):
                g[indices[e]] += data[e] * xj
    added = False
    for i in range(m):
        if not keep[i] and (g[i] > h_u[i] + margin[i] or g[i] < h_l[i] - margin[i]):
            keep[i] = True
            added = True
    return added


@njit(cache=True)
def _path_cost(path, ref, gx, gy, ghost, w_track, w_terminal, w_smooth, w_jerk, d3):
    """The QP's cost (module docstring) of ``path`` (T + 1, 2) against ``ref``: tracking of the
    points 1 .. T - 1, the terminal point against the goal (gx, gy), the deviations' differences,
    and (w_jerk > 0) the jerk ``d3`` (4,) of [ghost (3, 2), path[1:]]. One compiled loop: the
    merit line search evaluates it 3-5 times per plan, where numpy's temporaries cost ~30 us."""
    T = path.shape[0] - 1
    track = 0.0
    smooth = 0.0
    for a in range(2):
        prev = path[0, a] - ref[0, a]
        for k in range(1, T + 1):
            d = path[k, a] - ref[k, a]
            if k < T:
                track += d * d
            e = d - prev
            smooth += e * e
            prev = d
    tx, ty = path[T, 0] - gx, path[T, 1] - gy
    cost = w_track * track + w_terminal * (tx * tx + ty * ty) + w_smooth * smooth
    if w_jerk > 0:
        jerk = 0.0
        for a in range(2):
            for k in range(T):
                j = 0.0
                for i in range(4):  # the point k + i of [p_-2, p_-1, p_0 (the ghost), p_1 .. p_T]
                    j += d3[i] * (ghost[k + i, a] if k + i < 3 else path[k + i - 2, a])
                jerk += j * j
        cost += w_jerk * jerk
    return cost


@njit(cache=True)
def _path_excess(path, gx, gy, fx, fy, dt, accel_up, brake, w_keep, lat_keep, min_speed, nonholonomic,
                 heading_step, tan_step, creep, goal_radius, u):
    """:meth:`QPRefiner.excess` of ``path`` (T + 1, 2): the central velocity v and second
    difference a at each interior point, the car's direction u (into ``u``: the held heading of
    :func:`~flowplan.refine.kinematics.car_directions` with the non-holonomic rows, else the
    nearest moving one), alpha = a . u, omega = (u x a) / |v| (below min_speed the lateral
    acceleration u x a itself), the yaw-rate bound min(w_keep, lat_keep / |v|) (w_keep x min_speed
    below min_speed; lat_keep < 0: no lateral limit), the non-holonomic rows against the previous
    row's heading, and the goal box. Returns the summed excess (acceleration, yaw rate, goal box,
    non-holonomic rows)."""
    R = path.shape[0] - 2
    v = np.empty((R, 2))
    moving = np.empty(R, np.bool_)
    for k in range(R):
        v[k, 0] = (path[k + 2, 0] - path[k, 0]) / (2 * dt)
        v[k, 1] = (path[k + 2, 1] - path[k, 1]) / (2 * dt)
        moving[k] = math.sqrt(v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1]) >= min_speed
    if nonholonomic:
        _car_directions(v, moving, fx, fy, heading_step, u)
    else:
        _fill_directions(v, moving, fx, fy, u)
    viol_a = 0.0
    viol_w = 0.0
    viol_nh = 0.0
    px, py = fx, fy
    for k in range(R):
        ax = (path[k + 2, 0] - 2 * path[k + 1, 0] + path[k, 0]) / dt**2
        ay = (path[k + 2, 1] - 2 * path[k + 1, 1] + path[k, 1]) / dt**2
        vx, vy = v[k, 0], v[k, 1]
        ux, uy = u[k, 0], u[k, 1]
        alpha = ax * ux + ay * uy
        lat = ux * ay - uy * ax
        speed = math.sqrt(vx * vx + vy * vy)
        if moving[k]:
            omega = lat / speed
            bound = w_keep if lat_keep < 0 else min(w_keep, lat_keep / speed)
        else:
            omega = lat
            bound = w_keep * min_speed
        viol_a += max(alpha - accel_up, 0.0) + max(-alpha - brake, 0.0)
        viol_w += max(abs(omega) - bound, 0.0)
        if nonholonomic:  # hard rows in the QP
            ahead = vx * px + vy * py
            side = abs(px * vy - py * vx) - tan_step * ahead - creep
            viol_nh += max(-ahead - creep, 0.0) + max(side, 0.0)
            px, py = ux, uy
    viol_g = max(abs(path[-1, 0] - gx) - goal_radius, 0.0) + max(abs(path[-1, 1] - gy) - goal_radius, 0.0)
    return viol_a, viol_w, viol_g, viol_nh


@njit(cache=True)
def _linearise(Q, E, u, fx, fy, dt, min_speed, nonholonomic, tan, accel_up, brake, w_keep, lat_keep, creep,
               goal_radius, gdx, gdy, cv, ca, slot_index, wide, vals, h_l, h_u):
    """:meth:`QPRefiner._linear_rows` into ``vals`` (G.data's order) and the row bounds ``h_l``, ``h_u``.

    Per interior point k (row r = k - 1) of the path Q: alpha = a . v / |v| and omega = (v x a) /
    |v|^2 and their gradients in v and a (below min_speed the acceleration along the car's
    direction u and across it, a . n), mapped onto the points k - 1, k, k + 1 by the central
    differences ``cv`` and ``ca``; each row's constant part is its value at Q minus the gradient
    times E's own central velocity and second difference, so that row(d) = const + J d. The
    non-holonomic rows hold the previous row's heading fixed: v_k . u_{k-1} >= -creep and
    |v_k . n_{k-1}| <= tan(heading_step) v_k . u_{k-1} + creep. ``slot_index`` (7, R, 3, 2): the
    entry of G.data of each (row block, row, point offset, axis), -1 for the fixed point 0."""
    R = Q.shape[0] - 2
    J = np.empty((7, 3, 2))
    for r in range(R):
        vx = (Q[r + 2, 0] - Q[r, 0]) / (2 * dt)
        vy = (Q[r + 2, 1] - Q[r, 1]) / (2 * dt)
        ax = (Q[r + 2, 0] - 2 * Q[r + 1, 0] + Q[r, 0]) / dt**2
        ay = (Q[r + 2, 1] - 2 * Q[r + 1, 1] + Q[r, 1]) / dt**2
        speed = math.sqrt(vx * vx + vy * vy)
        ux, uy = u[r, 0], u[r, 1]
        if speed >= min_speed:
            inv = 1.0 / max(speed, 1e-9)
            inv2 = inv * inv
            av = ax * vx + ay * vy
            alpha0 = av * inv
            om0 = (vx * ay - vy * ax) * inv2
            gaa0, gaa1 = vx * inv, vy * inv
            k3 = av * inv2 * inv
            gav0, gav1 = ax * inv - k3 * vx, ay * inv - k3 * vy
            gwa0, gwa1 = -vy * inv2, vx * inv2
            gwv0, gwv1 = (ay - 2 * om0 * vx) * inv2, (-ax - 2 * om0 * vy) * inv2
            w_bound = w_keep if lat_keep < 0 else min(w_keep, lat_keep / max(speed, 1e-9))
        else:
            alpha0 = ax * ux + ay * uy
            om0 = ay * ux - ax * uy
            gaa0, gaa1 = ux, uy
            gwa0, gwa1 = -uy, ux
            gav0 = gav1 = gwv0 = gwv1 = 0.0
            w_bound = w_keep * min_speed
        if nonholonomic:
            px, py = (fx, fy) if r == 0 else (u[r - 1, 0], u[r - 1, 1])
        else:
            px, py = ux, uy
        lx, ly = -py - tan * px, px - tan * py  # n_prev -/+ tan prev
        rx, ry = -py + tan * px, px + tan * py
        for o in range(3):
            J[0, o, 0] = gav0 * cv[o] + gaa0 * ca[o]
            J[0, o, 1] = gav1 * cv[o] + gaa1 * ca[o]
            J[2, o, 0] = gwv0 * cv[o] + gwa0 * ca[o]
            J[2, o, 1] = gwv1 * cv[o] + gwa1 * ca[o]
            J[4, o, 0], J[4, o, 1] = px * cv[o], py * cv[o]
            J[5, o, 0], J[5, o, 1] = lx * cv[o], ly * cv[o]
            J[6, o, 0], J[6, o, 1] = rx * cv[o], ry * cv[o]
        for blk in range(7):
            src = blk - (blk == 1 or blk == 3)  # the lower alpha / omega rows repeat the upper ones
            for o in range(3):
                for a in range(2):
                    e = slot_index[blk, r, o, a]
                    if e >= 0:
                        vals[e] = J[src, o, a]
        vEx = (E[r + 2, 0] - E[r, 0]) / (2 * dt)
        vEy = (E[r + 2, 1] - E[r, 1]) / (2 * dt)
        aEx = (E[r + 2, 0] - 2 * E[r + 1, 0] + E[r, 0]) / dt**2
        aEy = (E[r + 2, 1] - 2 * E[r + 1, 1] + E[r, 1]) / dt**2
        ca0 = alpha0 - ((gav0 * vEx + gaa0 * aEx) + (gav1 * vEy + gaa1 * aEy))
        cw0 = om0 - ((gwv0 * vEx + gwa0 * aEx) + (gwv1 * vEy + gwa1 * aEy))
        h_l[r], h_u[r] = -np.inf, accel_up - ca0
        h_l[R + r], h_u[R + r] = -brake - ca0, np.inf
        h_l[2 * R + r], h_u[2 * R + r] = -np.inf, w_bound - cw0
        h_l[3 * R + r], h_u[3 * R + r] = -w_bound - cw0, np.inf
        if nonholonomic:
            wx, wy = vx - vEx, vy - vEy  # the velocity of the reference path
            h_l[4 * R + r], h_u[4 * R + r] = -creep - (wx * px + wy * py), np.inf
            h_l[5 * R + r], h_u[5 * R + r] = -np.inf, creep - (wx * lx + wy * ly)
            h_l[6 * R + r], h_u[6 * R + r] = -creep - (wx * rx + wy * ry), np.inf
        else:  # rows that do not apply get finite wide bounds (PIQP warns on rows free on both sides)
            for blk in range(4, 7):
                h_l[blk * R + r], h_u[blk * R + r] = -wide, wide
    g = 7 * R
    # goal rows 2 ax: d_T - s <= r + goal_dev;  2 ax + 1: d_T + s >= -r + goal_dev
    h_l[g], h_u[g] = -np.inf, goal_radius + gdx
    h_l[g + 1], h_u[g + 1] = -goal_radius + gdx, np.inf
    h_l[g + 2], h_u[g + 2] = -np.inf, goal_radius + gdy
    h_l[g + 3], h_u[g + 3] = -goal_radius + gdy, np.inf
