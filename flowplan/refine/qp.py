"""QP refinement of the ego plan (paper section IV-C, docs/design.md section 4).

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

(d_0 = 0; the smoothing term is the paper's reference-centred velocity smoothing, here
including the last step.) The comfort term (not in the paper) is the squared jerk
j_k = (p_k - 3 p_{k-1} + 3 p_{k-2} - p_{k-3}) / dt^3 of the *absolute* path, extended backwards
by two points at the ego's current velocity (p_{-1} = p_0 - v_0 dt, p_{-2} = p_0 - 2 v_0 dt):
the plan's first steps continue the current motion instead of jumping to the sampled speed.
Without a current velocity the backward points follow the reference's first step.

alpha and omega are those of :mod:`flowplan.refine.kinematics` (central differences), linearised
around a path Q: pass 1 around the flow output -- or around its Gaussian low-pass filter when
that scores better on the merit below (``smooth_start``) -- pass 2 around the pass-1 solution (one
pass leaves the true nonlinear limits violated by up to ~1-2 m/s^2; the second brings it near
zero). Each pass's step is accepted by backtracking on the true nonlinear merit (the objective
with the slacks replaced by the real violations): far from the linearisation point the rows can
promise what the real alpha/omega do not deliver.

Exact short cut (``unconstrained_first``, not in the paper): the cost is the same fixed quadratic
for every plan, so its minimiser with zero slacks is one precomputed linear map of the linear
term. When that path already meets every true limit and the goal box, no feasible point costs
less -- the slack terms are >= 0 -- so it is the QP's optimum and no solver runs.

Non-holonomic rows (``nonholonomic``, not in the paper; hard, no slack): the path carries the
heading of a car that only drives forwards (:func:`~flowplan.refine.kinematics.car_directions`),
and each central velocity v_k may neither point backwards against the previous point's heading
u_{k-1} (v_k . u_{k-1} >= -creep) nor leave the cone of ``heading_step`` around it
(|v_k x u_{k-1}| <= tan(heading_step) v_k . u_{k-1} + creep): no reversing, no sideways creep, no
turn on the spot. The heading itself turns per step by at most the yaw-rate limit and, with
``max_curvature``, at most (1 - margin) max_curvature |v_k| dt: the car turns no sharper than it
steers, so a plan that turns sharper is held to a wider turn. The rows are linear around the
linearisation path's headings.

Clearance rows (``clearance``, not in the paper: the obstacle constraints its section VI leaves
to future work): the plan stays behind what is on its way -- the discs that cover the other road
users' boxes as the planner itself predicts them (:class:`Obstacles`). A disc is on the way at a
moment when it lies ahead of the current point along the path and within the ego's half width
+ its radius + LATERAL_MARGIN of the path; the first moment it is, the ego yields to it if its
near edge is ahead of the ego's centre then (else it is beside or behind, or the ego passed
first: braking cannot keep clear of it, and what comes from behind is not the ego's to avoid). Then point k's station along the path stays at most the disc's
station less the ego's half length, the disc's radius and ``clearance``: one row per point,
s_k ~ s_k(Q) + u_k . (d_k - E_k) <= limit_k, linear in d with the heading held, soft (price
``w_clear`` per metre). Longitudinal only: a prediction never pushes the plan sideways out of
its lane; the ego brakes, follows, or waits for a crossing pedestrian, as the network's own
joint prediction says.

Low speed: where the linearisation path moves slower than ``min_speed``, alpha and omega are
ill-posed (omega = a_lat / |v|). There both rows bound the acceleration along the car's
direction u and across it: |a . u| <= a_lim and |a . n| <= w_lim * min_speed.

Solving: each pass by constraint generation with our banded interior-point method
(:mod:`flowplan.refine.ipm`): the rows near their bound first, then every row the answer
violates, until none is -- the same optimum as with all 557 rows, at ~100. The preparation, the
short cut, the passes, the line search and the working set are one compiled call
(:func:`_refine`); everything it reads is
fixed per horizon (:class:`_Pattern`, :class:`~flowplan.refine.ipm.Band`) or passed in, so
:meth:`QPRefiner.refine` is a pure function of its arguments. A failed or infeasible solve, or
a non-finite input, returns the unrefined plan with a status; it never raises for numerical
trouble.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from flowplan.core.constants import DT, PAPER_LIMITS, VEHICLE_LIMITS
from flowplan.core.jit import njit
from flowplan.refine import ipm
from flowplan.refine.ipm import SOLVED as ipm_SOLVED, solve_two_sided
from flowplan.refine.kinematics import Violations, _car_directions, _fill_directions, violations

#: how far (in each row's units) a warm start of the interior-point solver moves the last answer's
#: row values and multipliers into the interior (:func:`~flowplan.refine.ipm.solve_banded_qp`):
#: 0.01-0.1 took the same ~11 iterations on the second passes of model plans (cold: ~16)
WARM_DELTA = 0.03
#: summed excess (m/s, over the plan's rows, beyond their ``creep``) of the non-holonomic rows
#: above which the line search puts them first: a path that really reverses or slides. Below it
#: the plain merit decides (the rows are linearised with the heading held, so a step meets them
#: only approximately, and a small excess is a linearisation's, not a reversal)
NONHOLONOMIC_FIRST = 1.0
_WIDE = 1e3  # m/s: the bound of a row that does not apply at a point
# outcomes of _passes and _refine
_SOLVED, _NO_PASS, _FIRST_PASS, _INVALID = 0, 1, 2, 3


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
    #: 1/m: with the non-holonomic rows, the heading turns per step at most this curvature over
    #: the distance the step moves (as well as the yaw-rate limit): no sharp turn from a stand
    max_curvature: float | None = VEHICLE_LIMITS["default"].max_curvature
    #: the share of each limit above kept free: the QP holds a plan to (1 - margin) x the limits,
    #: because the comfort metric judges Savitzky-Golay-smoothed signals, which overshoot the
    #: QP's central differences by a few per cent at a bound (2.45 for a 2.40 m/s^2 row)
    margin: float = 0.05
    #: weight of the squared jerk (m/s^3) of the absolute path (0: the paper's QP, no comfort term)
    w_jerk: float = 0.05
    #: non-holonomic rows (module docstring; off: the paper's QP)
    nonholonomic: bool = True
    heading_step: float | None = None  # None: the yaw-rate limit over one step, less the margin
    creep: float = 0.05
    goal_radius: float = 0.1  # r, metres per axis (the paper's r = 0.1 m, section V-B)
    min_speed: float = PAPER_LIMITS.min_speed  # m/s: below it alpha/omega rows bound the acceleration along/across the car
    #: 1 = the paper's single linearisation; 2 = re-linearised at the first solution (unless that
    #: pass's full step already met every true limit)
    passes: int = 2
    #: std (in steps) of the Gaussian filter whose output the first pass is linearised around,
    #: when its merit is lower than the raw plan's (0: around the raw plan, as the paper)
    smooth_start: float = 3.0
    #: first try the unconstrained minimiser of the cost and return it when it meets every true
    #: limit: it is then the QP's exact optimum and no solver runs (off: the paper's QP)
    unconstrained_first: bool = True
    #: clearance rows (module docstring): the plan keeps this many metres between the ego's discs
    #: and those of the obstacles it is given ahead of it (None: no clearance rows, the paper's QP)
    clearance: float | None = None
    w_clear: float = 1000.0  # linear price of a clearance row's slack, per metre per point
    eps: float = 1e-6  # accuracy asked of the solver
    max_iter: int = 200


#: ``w_track`` of the methods' QP for a model whose plans follow the route (``space.reference: route``):
#: at the default 1 the smoothing (10) and jerk terms pulled such a plan up to 1.5 m off its lane
#: in tight curves -- SUMO catalogue, route model: score 74.0 at 1, drivable 84.7 %, against
#: 93.0 at 10 on the first 27 scenes (docs/closed_loop.md). The default stays 1 for the goal-spline
#: models until the QP's behaviour on reversing references is re-tested at 10.
ROUTE_TRACK_WEIGHT = 10.0

QP_PRESETS = {
    "default": QPConfig(),
    "fast": QPConfig(passes=1),  # one pass around the filtered plan: ~half the time, a little less exact
    # the paper's single linearisation around the raw plan, its limits, no comfort term
    "paper": QPConfig(passes=1, smooth_start=0.0, unconstrained_first=False, nonholonomic=False, margin=0.0,
                      max_curvature=None,
                      a_lim=PAPER_LIMITS.a_lim, w_lim=PAPER_LIMITS.w_lim, accel_lim=None, lat_lim=None, w_jerk=0.0),
}


@dataclass(frozen=True)
class RefineResult:
    """positions (T, 2) refined plan (the input where the solve failed); status
    "solved" | "solved_first_pass" (pass 2 failed, pass 1 kept) | "invalid_input" |
    "failed: ..."; passes actually solved (a pass whose step does not lower the true merit
    ends the loop and moves nothing; 0 with "solved": the unconstrained optimum met every limit,
    no solver ran); solve_ms wall time of the refinement; rows (m,) bool the working set the
    last pass ended with (None: none -- the short cut, all rows, a failure), what an online
    planner carries into its next tick (:meth:`QPRefiner.shift_rows`); solves and iterations:
    the interior-point solves and the iterations of the solved ones.
    before/after: the :class:`~flowplan.refine.kinematics.Violations` of the input and the
    output (None for an invalid input), computed when first read (~0.2 ms per plan)."""

    positions: np.ndarray
    status: str
    passes: int
    solve_ms: float
    rows: np.ndarray | None = field(default=None, repr=False, compare=False)
    solves: int = 0
    iterations: int = 0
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


class Obstacles(NamedTuple):
    """What the clearance rows keep the plan behind, as discs: ``centres`` (T, M, 2) of M discs
    at the moments of the T planned points (row k: point k + 1), same frame as the plan;
    ``radius`` (M,); ``valid`` (T, M) where a disc is known; ``ego_size`` (2,) the ego's length
    and width (the plan's points are its centre). :func:`discs_of_boxes` covers boxes with discs."""

    centres: np.ndarray
    radius: np.ndarray
    valid: np.ndarray
    ego_size: np.ndarray


#: discs that cover a box of length L and width W: DISCS along its length, each of radius
#: sqrt((L / (2 DISCS))^2 + (W / 2)^2) (every corner inside one)
DISCS = 3


def _cover(length, width) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (..., DISCS) along the heading, radius (...)) of the discs covering boxes."""
    length, width = np.asarray(length, np.float64), np.asarray(width, np.float64)
    step = length / DISCS
    offsets = (np.arange(DISCS) + 0.5 - DISCS / 2) * step[..., None]
    return offsets, np.hypot(step / 2, width / 2)


def discs_of_boxes(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray, valid: np.ndarray,
                   ego_size: tuple[float, float]) -> Obstacles:
    """:class:`Obstacles` of N boxes over T steps: centres ``xy`` (N, T, 2), ``heading`` (N, T),
    ``length`` / ``width`` (N,), ``valid`` (N, T); the ego a box of ``ego_size`` (length, width)."""
    xy = np.asarray(xy, np.float64)
    n, t = xy.shape[:2]
    offsets, radius = _cover(length, width)  # (N, D), (N,)
    heading = np.asarray(heading, np.float64)
    along = np.stack([np.cos(heading), np.sin(heading)], -1)  # (N, T, 2)
    centres = xy[:, :, None] + offsets[:, None, :, None] * along[:, :, None]  # (N, T, D, 2)
    return Obstacles(np.ascontiguousarray(centres.transpose(1, 0, 2, 3).reshape(t, n * DISCS, 2)),
                     np.repeat(radius, DISCS), np.ascontiguousarray(np.repeat(np.asarray(valid, bool).T, DISCS, 1)),
                     np.array(ego_size, np.float64).reshape(2))


def no_obstacles(horizon: int) -> Obstacles:
    """:class:`Obstacles` with no discs."""
    return Obstacles(np.zeros((horizon, 0, 2)), np.zeros(0), np.zeros((horizon, 0), bool), np.zeros(2))


class _Scalars(NamedTuple):
    """The configuration's scalars as the compiled kernels read them (limits less the margin)."""

    dt: float
    accel_up: float  # m/s^2, speeding up
    brake: float  # m/s^2, braking
    w_keep: float  # rad/s, yaw rate
    lat_keep: float  # m/s^2, lateral acceleration (< 0: none)
    min_speed: float
    nonholonomic: bool
    heading_step: float
    tan_step: float
    curvature_dt: float  # rad per m/s of speed: the curvature bound (less the margin) x dt; < 0: none
    creep: float
    goal_radius: float
    w_track: float
    w_terminal: float
    w_smooth: float
    w_jerk: float
    w_acc: float
    w_omega: float
    w_goal: float
    shortcut: bool  # QPConfig.unconstrained_first
    passes: int
    nh_first: float  # NONHOLONOMIC_FIRST
    clearance: float  # m; < 0: no clearance rows
    w_clear: float


class _Pattern(NamedTuple):
    """What is fixed per horizon: the cost, the differences, the rows' pattern (G in CSC order)
    and the working set's thresholds. m = 7 (T - 1) + 4 (+ T) rows: alpha upper, alpha lower,
    omega upper, omega lower, forward velocity, heading cone left, right (T - 1 each), goal box
    (4), and with ``clearance`` one clearance row per planned point."""

    d3: np.ndarray  # (4,) the jerk stencil / dt^3
    c0: np.ndarray  # (n,) the cost's fixed linear term (the slack prices)
    Pa_inv: np.ndarray  # (T, T) the inverse of one axis's quadratic
    smooth_w: np.ndarray  # the start filter's taps (empty: none)
    cv: np.ndarray  # (3,) central velocity over the points k - 1, k, k + 1
    ca: np.ndarray  # (3,) second difference
    slot_csc: np.ndarray  # (7, T - 1, 3, 2) G.data entry of each (block, row, point offset, axis); -1: fixed point
    csc_const: np.ndarray  # (nnz,) G.data's fixed values (slack and goal coefficients)
    indptr: np.ndarray  # G's CSC column pointers
    indices: np.ndarray  # G's CSC row indices
    row_scale: np.ndarray  # (m,) how near its bound a row must be to enter the first working set
    tol_rows: np.ndarray  # (m,) by how much an answer may violate a row outside the working set
    clear_csc: np.ndarray  # (T, 2) G.data entry of each clearance row's (x, y) coefficient ((0, 2): no rows)


class _Start(NamedTuple):
    """A refinement's state before its first pass (:func:`_prepare`), relative to the current
    point: full_rel (T + 1, 2) the reference with the current point first, g_rel (2,) the goal,
    fallback (2,) the heading now, c (n,) the linear term, ghost (3, 2) the points before p_1 of
    the jerk term, goal_dev (2,) = g - p^ref_T, free (T + 1, 2) the unconstrained minimiser
    (full_rel without the short cut), free_dev its deviation (empty without the short cut),
    free_ok (it meets every limit: the QP's exact optimum), E, Q (T + 1, 2) the first pass's
    deviation and path, u (T - 1, 2) Q's directions, merit and nh Q's merit and non-holonomic
    excess, obs the obstacles relative to the current point."""

    full_rel: np.ndarray
    g_rel: np.ndarray
    fallback: np.ndarray
    c: np.ndarray
    ghost: np.ndarray
    goal_dev: np.ndarray
    free: np.ndarray
    free_dev: np.ndarray
    free_ok: bool
    E: np.ndarray
    Q: np.ndarray
    u: np.ndarray
    merit: float
    nh: float
    obs: Obstacles  # relative to the current point


class QPRefiner:
    """The refinement QP for a horizon of T planned points: its pattern and solver set up once;
    :meth:`refine` reads them and changes nothing."""

    def __init__(self, cfg: QPConfig = QPConfig(), horizon: int = 80):
        if horizon < 3:
            raise ValueError("horizon must be >= 3")
        if cfg.passes < 1:
            raise ValueError("passes must be >= 1")
        self.cfg = cfg
        self.T = T = horizon
        self.R = R = T - 1  # interior points k = 1 .. T - 1 carry alpha/omega rows
        self.clear = cfg.clearance is not None
        # columns: x deviations, y deviations, alpha / omega / goal slacks (, clearance slacks)
        self.n = 2 * T + 2 * R + 2 + (T if self.clear else 0)
        heading_step = (1 - cfg.margin) * cfg.w_lim * cfg.dt if cfg.heading_step is None else cfg.heading_step
        up = cfg.a_lim if cfg.accel_lim is None else cfg.accel_lim
        self._prm = _Scalars(
            cfg.dt, (1 - cfg.margin) * up, (1 - cfg.margin) * cfg.a_lim, (1 - cfg.margin) * cfg.w_lim,
            -1.0 if cfg.lat_lim is None else (1 - cfg.margin) * cfg.lat_lim, cfg.min_speed, cfg.nonholonomic,
            heading_step, float(np.tan(heading_step)), -1.0 if cfg.max_curvature is None else (1 - cfg.margin) * cfg.max_curvature * cfg.dt,
            cfg.creep, cfg.goal_radius, cfg.w_track, cfg.w_terminal,
            cfg.w_smooth, cfg.w_jerk, cfg.w_acc, cfg.w_omega, cfg.w_goal, cfg.unconstrained_first, cfg.passes,
            NONHOLONOMIC_FIRST, -1.0 if cfg.clearance is None else float(cfg.clearance), cfg.w_clear)
        G, slot_csc, csc_const, clear_csc = _row_pattern(T, self.n, self.clear)
        self.m = G.shape[0]
        P, c0, Pa_inv = _cost(cfg, T, self.n)
        # per row: how close (in its own units) to its bound a row must be at the start point to
        # enter the first working set: a quarter of the limit, 0.05 m/s for the velocity rows
        # (wider sets cost more per solve than the extra rounds they save; measured on the demo's plans)
        scale = np.zeros(self.m)
        scale[:2 * R] = 0.25 * cfg.a_lim
        scale[2 * R:4 * R] = 0.25 * cfg.w_lim
        scale[4 * R:7 * R] = 0.05
        scale[7 * R + 4:] = 0.5  # m of clearance
        self._pat = _Pattern(
            np.array([-1.0, 3.0, -3.0, 1.0]) / cfg.dt**3, c0, Pa_inv,
            _gauss_weights(float(cfg.smooth_start)) if cfg.smooth_start > 0 else np.zeros(0),
            np.array([-1.0 / (2 * cfg.dt), 0.0, 1.0 / (2 * cfg.dt)]), np.array([1.0, -2.0, 1.0]) / cfg.dt**2,
            slot_csc, csc_const, G.indptr.astype(np.int64), G.indices.astype(np.int64), scale,
            np.full(self.m, 10 * cfg.eps), clear_csc)
        self._band = ipm.setup_band(P, G, cfg.eps * 1e-6, cfg.max_iter, WARM_DELTA)
        self._nan2 = np.full(2, np.nan)
        self._no_rows = np.zeros(0, bool)
        self._no_obstacles = no_obstacles(T)

    def warm_up(self) -> None:
        """Refine one plan that brakes too hard: numba compiles (or loads from its cache, ~0.2 s)
        every kernel of the refinement here rather than inside the first tick of a closed loop."""
        t = np.arange(1, self.T + 1) * self.cfg.dt
        ref = np.stack([10 * t - 4 * t**2, 0.1 * t], 1)
        self.refine(ref, np.zeros(2), goal=ref[-1], velocity=np.array([10.0, 0.0]))

    def refine(self, ref: np.ndarray, current: np.ndarray, goal: np.ndarray | None = None,
               heading: float = 0.0, velocity: np.ndarray | None = None,
               rows_hint: np.ndarray | None = None, obstacles: Obstacles | None = None) -> RefineResult:
        """Refine one plan: ref (T, 2) planned points after the current position ``current``
        (2,), ``goal`` (2,) (None: the plan's own end), ``heading`` the ego's heading now
        (direction used while the whole plan stands still), ``velocity`` (2,) the ego's
        velocity now, which the comfort term's first steps continue (None: the plan's own).
        ``rows_hint`` (m,) bool: rows to put in the first working set besides those near their
        bound (the last tick's, :meth:`shift_rows`). It changes how many rounds the working set
        takes, not the answer: the rounds end only when no row is violated. ``obstacles``: what
        the clearance rows keep the plan clear of (read only with ``cfg.clearance``; None: nothing)."""
        cfg, T = self.cfg, self.T
        # contiguous float64 throughout: the compiled calls would compile (and run) a slower
        # variant for strided arrays, such as a planner's (K, T, 4) states' x, y
        ref = np.ascontiguousarray(ref, dtype=np.float64)
        current = np.ascontiguousarray(current, dtype=np.float64).reshape(2)
        if ref.shape != (T, 2):
            raise ValueError(f"ref must be ({T}, 2), got {ref.shape}")
        goal_in = self._nan2 if goal is None else np.ascontiguousarray(goal, np.float64).reshape(2)
        vel_in = self._nan2 if velocity is None else np.ascontiguousarray(velocity, np.float64).reshape(2)
        hint = self._no_rows if rows_hint is None else np.ascontiguousarray(rows_hint, bool)
        obs = self._obstacles(obstacles)
        motion = np.array([vel_in[0], vel_in[1], float(heading)])
        limits = (cfg.dt, cfg.a_lim, cfg.w_lim, cfg.min_speed, heading)
        t0 = time.perf_counter()
        try:
            outcome, ipm_status, passes, full_rel, best, rows, solves, iters = _refine(
                ref, current, goal_in, goal is not None, motion, self._prm, self._pat, self._band, hint, obs)
        except Exception as e:  # a solver error must not stop the planning loop
            return RefineResult(ref.copy(), f"failed: {type(e).__name__}: {e}", 0, (time.perf_counter() - t0) * 1e3)
        ms = (time.perf_counter() - t0) * 1e3
        if outcome == _INVALID:
            return RefineResult(ref.copy(), "invalid_input", 0, 0.0)
        rows = rows if rows.shape[0] else None
        if outcome == _NO_PASS:
            status = "solved" if ipm_status == ipm_SOLVED else f"failed: ipm {ipm.STATUS_NAMES[ipm_status]}"
            return RefineResult(ref.copy(), status, 0, ms, rows, solves, iters, (full_rel, full_rel, *limits))
        status = "solved" if outcome == _SOLVED else "solved_first_pass"
        return RefineResult(best[1:] + current, status, passes, ms, rows, solves, iters, (full_rel, best, *limits))

    def _obstacles(self, obstacles: Obstacles | None) -> Obstacles:
        """``obstacles`` checked and contiguous (none without clearance rows)."""
        if obstacles is None or not self.clear:
            return self._no_obstacles
        centres = np.ascontiguousarray(obstacles.centres, np.float64)
        m = centres.shape[1] if centres.ndim == 3 else -1
        radius = np.ascontiguousarray(obstacles.radius, np.float64)
        valid = np.ascontiguousarray(obstacles.valid, bool)
        if centres.shape != (self.T, m, 2) or radius.shape != (m,) or valid.shape != (self.T, m):
            raise ValueError(f"obstacles: centres must be ({self.T}, M, 2), radius (M,), valid ({self.T}, M); got "
                             f"{centres.shape}, {radius.shape}, {valid.shape}")
        valid = valid & np.isfinite(centres).all(-1)
        return Obstacles(np.where(valid[..., None], centres, 0.0), radius, valid,
                         np.array(obstacles.ego_size, np.float64).reshape(2))

    def shift_rows(self, rows: np.ndarray, steps: int) -> np.ndarray:
        """The rows (m,) of a plan made ``steps`` steps earlier, moved to the same moments of
        time in a plan made now: each block's row of interior point k + steps becomes that of
        point k (the last ``steps`` of each block start empty), the clearance rows alike; the
        goal box rows stay."""
        rows = np.asarray(rows, bool)
        if rows.shape != (self.m,):
            raise ValueError(f"rows must be ({self.m},), got {rows.shape}")
        R, g = self.R, 7 * self.R
        out = np.zeros_like(rows)
        out[g:g + 4] = rows[g:g + 4]
        if 0 <= steps < R:
            blocks, moved = rows[:g].reshape(7, R), out[:g].reshape(7, R)
            moved[:, :R - steps] = blocks[:, steps:]
        if self.clear and 0 <= steps < self.T:
            out[g + 4:self.m - steps] = rows[g + 4 + steps:]
        return out

    def merit(self, path: np.ndarray, ref: np.ndarray, goal: np.ndarray, fallback: np.ndarray,
              velocity: np.ndarray | None = None) -> float:
        """The QP's objective with the slacks replaced by the true violations of ``path``
        (T + 1, 2) -- an exact-penalty merit -- against the reference ``ref`` (T + 1, 2, the
        current point first), ``goal`` (2,), the heading now ``fallback`` (2,) and the velocity
        now (None: the reference's first step), all relative to the current point; no obstacles
        (the clearance rows' term is zero)."""
        ref = np.ascontiguousarray(ref, np.float64)
        vel = self._nan2 if velocity is None else np.ascontiguousarray(velocity, np.float64).reshape(2)
        gf = np.array([goal[0], goal[1], fallback[0], fallback[1]], np.float64)
        return float(_merit(np.ascontiguousarray(path, np.float64), ref, gf, _ghost(ref, vel, self.cfg.dt), self._prm,
                            self._pat.d3, np.empty((len(path) - 2, 2)), self._no_obstacles)[0])

    def excess(self, path: np.ndarray, goal: np.ndarray, fallback: np.ndarray) -> tuple[float, float, float]:
        """Summed excess of ``path`` (T + 1, 2) over the true (nonlinear) acceleration rows, yaw-rate
        rows (the non-holonomic rows' with them) and goal box: what the slacks would have to be.
        All zero: the path meets every limit (compiled: :func:`_path_excess`)."""
        path = np.ascontiguousarray(path, np.float64)
        va, vw, vg, vnh = _path_excess(path, float(goal[0]), float(goal[1]), float(fallback[0]), float(fallback[1]),
                                       self._prm, np.empty((len(path) - 2, 2)))
        return va, vw + vnh, vg


def _row_pattern(T: int, n: int, clear: bool = False) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray, np.ndarray]:
    """G (m, n) in CSC with its fixed values, the G.data entry of each (block, row, point offset,
    axis) (:class:`_Pattern`), the fixed values in G.data's order, and the G.data entries of the
    clearance rows ((T, 2); (0, 2) without them). Rows as in :class:`_Pattern`; the alpha /
    omega blocks carry a slack, the goal rows d_T -/+ s_g, the clearance row of point j
    u_j . d_j - s_j."""
    R = T - 1
    sa, sw, sg = 2 * T, 2 * T + R, 2 * T + 2 * R  # first alpha, omega and goal slack columns
    rows, cols, slack_entries = [], [], []
    slot_index = np.full((7, R, 3, 2), -1, dtype=np.int64)  # block, row, offset, axis -> COO entry
    for blk in range(7):
        for r in range(R):
            row = blk * R + r
            for o in range(3):
                j = r + o  # point index 0 .. T of offset o around interior point r + 1; 0 is fixed
                if j == 0:
                    continue
                for ax in range(2):
                    slot_index[blk, r, o, ax] = len(rows)
                    rows.append(row)
                    cols.append(ax * T + j - 1)
            if blk < 4:
                slack_entries.append((len(rows), -1.0 if blk % 2 == 0 else 1.0))
                rows.append(row)
                cols.append((sa if blk < 2 else sw) + r)
    for ax in range(2):
        for sign_i, sign in enumerate((-1.0, 1.0)):
            row = 7 * R + 2 * ax + sign_i
            slack_entries += [(len(rows), 1.0), (len(rows) + 1, sign)]  # the d_T coefficient, the slack's
            rows += [row, row]
            cols += [ax * T + T - 1, sg + ax]
    clear_index = np.zeros((T if clear else 0, 2), dtype=np.int64)
    for j in range(clear_index.shape[0]):  # the row of point j + 1
        row = 7 * R + 4 + j
        for ax in range(2):
            clear_index[j, ax] = len(rows)
            rows.append(row)
            cols.append(ax * T + j)
        slack_entries.append((len(rows), -1.0))
        rows.append(row)
        cols.append(sg + 2 + j)
    m = 7 * R + 4 + clear_index.shape[0]
    rows, cols = np.array(rows), np.array(cols)
    csc_pos = np.empty(len(rows), dtype=np.int64)
    csc_pos[np.lexsort((rows, cols))] = np.arange(len(rows))  # CSC order: by column, then row
    coo_values = np.zeros(len(rows))
    for e, val in slack_entries:
        coo_values[e] = val
    csc_const = np.empty_like(coo_values)
    csc_const[csc_pos] = coo_values
    slot_csc = np.where(slot_index >= 0, csc_pos[np.maximum(slot_index, 0)], -1)
    G = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(m, n))
    G.sort_indices()
    assert G.nnz == len(rows)
    G.data[:] = csc_const
    return G, slot_csc, csc_const, csc_pos[clear_index]


def _cost(cfg: QPConfig, T: int, n: int) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
    """(P (n, n), upper triangle; c0 (n,) the slack prices; the inverse of one axis's (T, T)
    quadratic, which maps the linear term to the unconstrained minimiser)."""
    D = sp.diags([np.ones(T), -np.ones(T - 1)], [0, -1], shape=(T, T))  # rows: d_1, d_2 - d_1, ...
    track = np.ones(T)
    track[-1] = 0.0
    last = np.zeros(T)
    last[-1] = 1.0
    Pa = 2 * (cfg.w_track * sp.diags(track) + cfg.w_terminal * sp.diags(last) + cfg.w_smooth * (D.T @ D))
    if cfg.w_jerk > 0:  # jerk rows over [p_-2, p_-1, p_0, p_1 .. p_T]: the variables' part
        full = np.zeros((T, T + 3))
        for k in range(T):
            full[k, k:k + 4] = np.array([-1.0, 3.0, -3.0, 1.0]) / cfg.dt**3
        J = sp.csc_matrix(full[:, 3:])
        Pa = Pa + 2 * cfg.w_jerk * (J.T @ J)
    P = sp.block_diag([Pa, Pa, sp.csc_matrix((n - 2 * T, n - 2 * T))], format="csc")
    R = T - 1
    c = np.zeros(n)
    c[2 * T:2 * T + R] = cfg.w_acc
    c[2 * T + R:2 * T + 2 * R] = cfg.w_omega
    c[2 * T + 2 * R:2 * T + 2 * R + 2] = cfg.w_goal
    c[2 * T + 2 * R + 2:] = cfg.w_clear
    return sp.triu(P, format="csc"), c, np.linalg.inv(Pa.toarray())


@lru_cache(maxsize=8)
def _gauss_weights(sigma: float) -> np.ndarray:
    """A Gaussian filter of std ``sigma`` steps, 2 round(3 sigma) + 1 taps summing to 1."""
    r = max(1, int(round(3 * sigma)))
    w = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    return w / w.sum()


# ---------------------------------------------------------------------------------- compiled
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
def _ghost(full_rel, velocity, dt):
    """The jerk term's points p_-2, p_-1, p_0 (3, 2): back from the current point at the velocity
    now (not finite: the reference's first step)."""
    if np.isfinite(velocity[0]) and np.isfinite(velocity[1]):
        vx0, vy0 = velocity[0], velocity[1]
    else:
        vx0, vy0 = full_rel[1, 0] / dt, full_rel[1, 1] / dt
    return np.array([[-2 * vx0 * dt, -2 * vy0 * dt], [-vx0 * dt, -vy0 * dt], [0.0, 0.0]])


@njit(cache=True)
def _merit(path, ref, gf, ghost, prm, d3, u, obs):
    """The QP's objective at ``path`` (T + 1, 2) with its slacks replaced by the true violations
    -- an exact-penalty merit -- against ``ref``, ``gf`` (4,) the goal (x, y) and the heading now
    (x, y), the ghost points and the obstacles ``obs``. Returns (merit, acceleration, yaw-rate
    (with the non-holonomic rows), goal box, non-holonomic, clearance excess); ``u`` (T - 1, 2)
    gets the car's directions along the path (:func:`_path_excess`), where a pass linearises."""
    gx, gy = gf[0], gf[1]
    cost = _path_cost(path, ref, gx, gy, ghost, prm, d3)
    va, vw, vg, vnh = _path_excess(path, gx, gy, gf[2], gf[3], prm, u)
    vc = _clearance_excess(path, u, obs, prm)
    merit = cost + prm.w_acc * va + prm.w_omega * (vw + vnh) + prm.w_goal * vg + prm.w_clear * vc
    return merit, va, vw + vnh, vg, vnh, vc


#: metres by which an obstacle disc may miss the ego's swept width and still be in its way
LATERAL_MARGIN = 0.3
#: metres over which the yield decision fades in: a disc whose near edge is this far ahead of the
#: ego's centre when it first comes on the way is yielded to in full, one level with it not at all
YIELD_BAND = 1.0
#: metres beyond its bound within which a point's clearance row gets its bound in a pass (farther: none)
CLEAR_REACH = 5.0


@njit(cache=True)
def _stations(path):
    """(T + 1,) the distance travelled along ``path`` (T + 1, 2) to each point."""
    s = np.zeros(path.shape[0])
    for k in range(1, path.shape[0]):
        s[k] = s[k - 1] + math.hypot(path[k, 0] - path[k - 1, 0], path[k, 1] - path[k - 1, 1])
    return s


@njit(cache=True)
def _segment(path, s, i, last, ux, uy, ax, ay):
    """(squared distance, station, lateral offset) of the point (ax, ay) to segment i of
    ``path`` (stations ``s``); the ``last`` one extends beyond the end (along (ux, uy) where it
    has no length); a segment of no length other than the last: (inf, 0, 0)."""
    ex, ey = path[i + 1, 0] - path[i, 0], path[i + 1, 1] - path[i, 1]
    seg = s[i + 1] - s[i]
    if seg < 1e-9:
        if i < last:
            return np.inf, 0.0, 0.0
        ex, ey, seg = ux, uy, 1.0
    ex, ey = ex / seg, ey / seg
    dx, dy = ax - path[i, 0], ay - path[i, 1]
    t = dx * ex + dy * ey
    t = max(t, 0.0) if i == last else min(max(t, 0.0), s[i + 1] - s[i])
    px, py = dx - t * ex, dy - t * ey
    return px * px + py * py, s[i] + t, ex * dy - ey * dx


@njit(cache=True)
def _project(path, s, ux, uy, ax, ay, hint):
    """(station, lateral offset, segment) of the point (ax, ay) on ``path`` (stations ``s``):
    the nearest point of its segments, the last one extended beyond the end (a path shorter than
    0.1 m: the line from its first point along (ux, uy)). Starts from segment ``hint`` and skips
    every run of segments that the distance to their first point, less their length, shows to be
    farther than the nearest yet."""
    if s[-1] < 0.1:
        dx, dy = ax - path[0, 0], ay - path[0, 1]
        return dx * ux + dy * uy, ux * dy - uy * dx, 0
    last = path.shape[0] - 2
    best, st, lat = _segment(path, s, hint, last, ux, uy, ax, ay)
    seg = hint
    d2, st2, lat2 = _segment(path, s, last, last, ux, uy, ax, ay)
    if d2 < best:
        best, st, lat, seg = d2, st2, lat2, last
    i = 0
    while i < last:
        di = math.hypot(ax - path[i, 0], ay - path[i, 1])
        reach = di - math.sqrt(best)  # segments ending within this arc length of point i may be nearer
        if reach > 0.0:
            j = i
            while j < last and s[j + 1] - s[i] < reach:
                j += 1
            if j > i:
                i = j
                continue
        d2, st2, lat2 = _segment(path, s, i, last, ux, uy, ax, ay)
        if d2 < best:
            best, st, lat, seg = d2, st2, lat2, i
        i += 1
    return st, lat, seg


@njit(cache=True)
def _station_limits(path, u, obs, prm):
    """(T + 1,) the farthest station each point of ``path`` may reach (inf: no limit), its
    stations (T + 1,). An obstacle disc is on the ego's way at moment k when it lies ahead of
    the current point along the path and within the ego's half width + its radius +
    LATERAL_MARGIN of it. The first time it is, the ego yields to it if its near edge is ahead of
    the ego's centre at that moment, fully from YIELD_BAND ahead (else it is beside or behind,
    or the ego passed it first: braking cannot keep the ego clear of it, and what comes from
    behind is not the ego's to avoid); then at every moment it is on the way, the ego's point stays behind it by
    the ego's half length, its radius and ``prm.clearance`` -- where the disc misses the ego's
    width (within the margin) the limit moves on in proportion, to beyond the path's reach at
    the margin's edge, so that it does not jump there. Discs outside the path's bounding
    box widened by what could still give a limit within CLEAR_REACH are skipped unprojected."""
    s = _stations(path)
    limit = np.full(path.shape[0], np.inf)
    if prm.clearance < 0:
        return limit, s
    half_l, half_w = 0.5 * obs.ego_size[0], 0.5 * obs.ego_size[1]
    ux0, uy0 = _point_direction(u, 1)
    lo_x, hi_x, lo_y, hi_y = path[:, 0].min(), path[:, 0].max(), path[:, 1].min(), path[:, 1].max()
    for j in range(obs.radius.shape[0]):
        r = obs.radius[j]
        wide = max(half_w + LATERAL_MARGIN, half_l + prm.clearance + CLEAR_REACH) + r
        decided, yields = False, 0.0
        seg = 0
        for k in range(1, path.shape[0]):
            if not obs.valid[k - 1, j]:
                continue
            ax, ay = obs.centres[k - 1, j, 0], obs.centres[k - 1, j, 1]
            if ax < lo_x - wide or ax > hi_x + wide or ay < lo_y - wide or ay > hi_y + wide:
                continue
            st, lat, seg = _project(path, s, ux0, uy0, ax, ay, seg)
            beside = abs(lat) - half_w - r  # > 0: the disc misses the ego's width by that much
            if st <= 0.0 or beside >= LATERAL_MARGIN:
                continue
            if not decided:  # ahead: its near edge beyond the ego's centre at that moment (fully: by YIELD_BAND)
                decided, yields = True, min(max((st - r - s[k]) / YIELD_BAND, 0.0), 1.0)
            if yields == 0.0:
                break
            lim = st - half_l - r - prm.clearance
            # faded out across the lateral margin and the yield band, towards where no point
            # reaches it: a disc at either edge moves the limit a little, never by a jump
            fade = 1.0 - yields * (1.0 - max(beside, 0.0) / LATERAL_MARGIN)
            if fade > 0.0:
                lim += fade * max(s[-1] + CLEAR_REACH - lim, 0.0)
            limit[k] = min(limit[k], lim)
    return limit, s


@njit(cache=True)
def _point_direction(u, j):
    """The car's direction at point j (1 .. T) of a path whose interior directions are ``u``."""
    r = min(max(j - 1, 0), u.shape[0] - 1)
    return u[r, 0], u[r, 1]


@njit(cache=True)
def _clearance_excess(path, u, obs, prm):
    """Summed distance (m) by which the points of ``path`` (T + 1, 2), directions ``u``, pass
    their :func:`_station_limits` (0 without clearance rows)."""
    if prm.clearance < 0 or obs.radius.shape[0] == 0:
        return 0.0
    limit, s = _station_limits(path, u, obs, prm)
    total = 0.0
    for k in range(1, path.shape[0]):
        total += max(s[k] - limit[k], 0.0)
    return total


@njit(cache=True)
def _clear_rows(Q, E, u, obs, prm, pat, vals, h_l, h_u):
    """The clearance rows of one pass, linearised at ``Q`` (deviation ``E``, directions ``u``):
    point j's station s_j ~ s_j(Q) + u_j . (d_j - E_j) at most its :func:`_station_limits`
    (the ego stays behind what is on its way ahead); points without a limit within CLEAR_REACH
    get wide bounds."""
    base = h_l.shape[0] - pat.clear_csc.shape[0]
    limit, s = _station_limits(Q, u, obs, prm)
    for j in range(1, pat.clear_csc.shape[0] + 1):
        row = base + j - 1
        ux, uy = _point_direction(u, j)
        vals[pat.clear_csc[j - 1, 0]], vals[pat.clear_csc[j - 1, 1]] = ux, uy
        h_l[row] = -np.inf
        if limit[j] - s[j] < CLEAR_REACH:
            h_u[row] = limit[j] - s[j] + ux * E[j, 0] + uy * E[j, 1]
        else:
            h_u[row] = _WIDE


@njit(cache=True)
def _linear_term(full_rel, g_rel, ghost, prm, pat):
    """The cost's linear term c (n,): the slack prices, the terminal pull to the goal and the jerk
    of the reference itself with its ghost points (it enters linearly)."""
    T = full_rel.shape[0] - 1
    c = pat.c0.copy()
    c[T - 1] = -2 * prm.w_terminal * (g_rel[0] - full_rel[T, 0])
    c[2 * T - 1] = -2 * prm.w_terminal * (g_rel[1] - full_rel[T, 1])
    if prm.w_jerk > 0:
        d3 = pat.d3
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
                c[a * T + j] += 2 * prm.w_jerk * t
    return c


@njit(cache=True)
def _prepare(ref, current, goal, has_goal, motion, prm, pat, obs):
    """Everything a refinement computes before its first pass, in one compiled call: ``ref``
    (T, 2), ``current`` (2,), ``goal`` (2,) (``has_goal`` False: the plan's own end),
    ``motion`` (3,) the velocity now (x, y; not finite: the plan's first step) and the heading
    now, the obstacles ``obs``. Works relative to ``current`` (conditioning at world coordinates
    of 1e5 m). Returns (valid -- False: a point or the goal is not finite, and the state is a
    placeholder --, the :class:`_Start`)."""
    velocity, heading = motion[:2], motion[2]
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
        return False, _Start(z, z2, z2, pat.c0, z, z2, z, none, False, z, z, np.zeros((R, 2)), 0.0, 0.0, obs)
    full_rel = np.zeros((T + 1, 2))
    for k in range(T):
        full_rel[k + 1, 0] = ref[k, 0] - current[0]
        full_rel[k + 1, 1] = ref[k, 1] - current[1]
    g_rel = np.array([goal[0] - current[0], goal[1] - current[1]]) if has_goal else full_rel[T].copy()
    fallback = np.array([math.cos(heading), math.sin(heading)])
    goal_dev = np.array([g_rel[0] - full_rel[T, 0], g_rel[1] - full_rel[T, 1]])
    ghost = _ghost(full_rel, velocity, prm.dt)
    c = _linear_term(full_rel, g_rel, ghost, prm, pat)
    gf = np.array([g_rel[0], g_rel[1], fallback[0], fallback[1]])
    centres = obs.centres.copy()
    for k in range(centres.shape[0]):
        for j in range(centres.shape[1]):
            centres[k, j, 0] -= current[0]
            centres[k, j, 1] -= current[1]
    obs = Obstacles(centres, obs.radius, obs.valid, obs.ego_size)
    u = np.empty((R, 2))
    free, free_dev = full_rel, none
    if prm.shortcut:
        # the cost's minimiser with zero slacks: when it meets every true limit, no feasible
        # point costs less (the slack terms are >= 0), so it is the exact optimum of the QP
        free = full_rel.copy()
        for a in range(2):
            for i in range(T):
                t = 0.0
                for j in range(T):
                    t += pat.Pa_inv[i, j] * c[a * T + j]
                free[i + 1, a] -= t
        free_dev = _minus(free, full_rel)
        _, va, vw, vg, _, vc = _merit(free, full_rel, gf, ghost, prm, pat.d3, u, obs)
        if va == 0.0 and vw == 0.0 and vg == 0.0 and vc == 0.0:
            return True, _Start(full_rel, g_rel, fallback, c, ghost, goal_dev, free, free_dev, True,
                                np.zeros_like(full_rel), full_rel, u, 0.0, 0.0, obs)
    merit, _, _, _, nh, _ = _merit(full_rel, full_rel, gf, ghost, prm, pat.d3, u, obs)
    E, Q = np.zeros_like(full_rel), full_rel
    if pat.smooth_w.shape[0] > 0:
        # linearise the first pass around a low-pass filtered plan when that is better by the
        # merit: a jittery flow output gives alpha/omega directions that change every step
        sm = _smooth(full_rel, pat.smooth_w)
        u_sm = np.empty((R, 2))
        m_sm, _, _, _, nh_sm, _ = _merit(sm, full_rel, gf, ghost, prm, pat.d3, u_sm, obs)
        if m_sm < merit:
            E, Q, merit, nh, u = _minus(sm, full_rel), sm, m_sm, nh_sm, u_sm
    return True, _Start(full_rel, g_rel, fallback, c, ghost, goal_dev, free, free_dev, False, E, Q, u, merit, nh,
                        obs)


@njit(cache=True)
def _line_search(st, Q, E, x, merit, nh, u, prm, d3):
    """Backtracking on the true (nonlinear) merit from the linearisation path ``Q`` (deviation
    ``E``) towards a pass's answer ``x``: the linearised rows can promise a reduction the real
    alpha/omega do not deliver far from the linearisation point. The non-holonomic rows are hard
    in the QP; where the path really reverses or slides (their excess ``nh`` above
    ``prm.nh_first``) a step that halves it is taken whatever the merit, which weighs them like
    the yaw-rate rows: on a reference that reverses, it preferred to keep reversing over leaving
    the reference behind. Returns (step length (0: none taken), the path, its merit,
    acceleration, yaw-rate and goal excess, non-holonomic and clearance excess); ``u`` gets the
    path's directions (where no step is taken: unchanged)."""
    T = Q.shape[0] - 1
    step = np.zeros_like(Q)
    for k in range(T):
        step[k + 1, 0] = x[k] - E[k + 1, 0]
        step[k + 1, 1] = x[T + k] - E[k + 1, 1]
    u_c = np.empty_like(u)
    cand = np.empty_like(Q)
    gf = np.array([st.g_rel[0], st.g_rel[1], st.fallback[0], st.fallback[1]])
    for lam in (1.0, 0.5, 0.25, 0.125):
        for k in range(T + 1):
            cand[k, 0] = Q[k, 0] + lam * step[k, 0]
            cand[k, 1] = Q[k, 1] + lam * step[k, 1]
        m, va, vw, vg, nh_c, vc = _merit(cand, st.full_rel, gf, st.ghost, prm, d3, u_c, st.obs)
        if m <= merit or (nh > prm.nh_first and nh_c <= 0.5 * nh):
            for k in range(u.shape[0]):
                u[k, 0], u[k, 1] = u_c[k, 0], u_c[k, 1]
            return lam, cand, m, va, vw, vg, nh_c, vc
    return 0.0, Q, merit, 0.0, 0.0, 0.0, nh, 0.0


@njit(cache=True)
def _working_set(pat, band, c, vals, h_l, h_u, keep, warm, last):
    """One pass's constraint generation from the first working set ``keep`` (m,): solve with its
    rows, add every row the answer violates, repeat; when none is violated the answer is the
    full QP's optimum (its feasible set contains the full one's, and the answer lies in it).
    After four rounds: all rows, afresh. ``warm``: the first solve starts from ``last`` = (x,
    multipliers) of this plan's previous solve; every later round from the round before.
    Returns (x, status, whether the rounds ended with a working set, solves, iterations of the
    solved solves, the new ``last``, whether it holds a solved answer)."""
    m = h_l.shape[0]
    x_last, lam_last = last
    solves = iters = 0
    g = np.empty(m)
    x = x_last
    status = ipm_SOLVED
    solved = False
    for _ in range(4):
        x, status, lam, it = solve_two_sided(band, c, vals, h_l, h_u, keep, x_last, lam_last,
                                             band.warm_delta if warm else 0.0)
        solves += 1
        solved = status == ipm_SOLVED
        if not solved:
            return x, status, False, solves, iters, (x_last, lam_last), False
        iters += it
        x_last, lam_last = x, lam
        warm = True
        if not _mark_rows(pat.indptr, pat.indices, vals, x, h_l, h_u, pat.tol_rows, keep, g):
            return x, status, True, solves, iters, (x_last, lam_last), True
    x, status, lam, it = solve_two_sided(band, c, vals, h_l, h_u, np.ones(m, np.bool_), x_last, lam_last, 0.0)
    solves += 1
    solved = status == ipm_SOLVED
    if solved:
        iters += it
        x_last, lam_last = x, lam
    return x, status, False, solves, iters, (x_last, lam_last), solved


@njit(cache=True)
def _passes(st, prm, pat, band, hint):
    """The passes from the :class:`_Start` ``st``: per pass the rows linearised at ``Q``
    (:func:`_linearise`), the first working set (:func:`_start_rows`; ``hint`` (m,) on the first
    pass -- empty: none -- the last pass's rows on the second), its rounds (:func:`_working_set`),
    the merit line search. Returns (outcome: _SOLVED, _NO_PASS (the solver's status says why)
    or _FIRST_PASS (the second failed), the solver's last status, passes, the best path, the
    last working set (empty: none), solves, iterations of the solved solves)."""
    m = pat.tol_rows.shape[0]
    empty_rows = np.zeros(0, np.bool_)
    rows = empty_rows
    E, Q, u, merit, nh = st.E, st.Q, st.u.copy(), st.merit, st.nh
    best = st.full_rel
    done = solves = iters = 0
    status = ipm_SOLVED
    last = (np.zeros(band.n_all), np.zeros((0, 2)))
    have_last = False
    for k in range(prm.passes):
        vals, h_l, h_u = pat.csc_const.copy(), np.empty(m), np.empty(m)
        _linearise(Q, E, u, st, prm, pat, vals, h_l, h_u)
        keep = _start_rows(pat, vals, E, st.free_dev, h_l, h_u, hint if k == 0 else empty_rows, rows, band.n_all)
        warm = rows.shape[0] > 0 and have_last  # the solver's last solve was this plan's previous pass
        x, status, found, s, it, last, have_last = _working_set(pat, band, st.c, vals, h_l, h_u, keep, warm, last)
        solves += s
        iters += it
        rows = keep if found else empty_rows
        finite = have_last
        for j in range(x.shape[0]):
            finite = finite and np.isfinite(x[j])
        if not finite:
            if not have_last:
                rows = empty_rows
            return (_NO_PASS if done == 0 else _FIRST_PASS), status, done, best, rows, solves, iters
        lam_s, cand, m_c, va, vw, vg, nh_c, vc = _line_search(st, Q, E, x, merit, nh, u, prm, pat.d3)
        E, Q = _minus(cand, st.full_rel), cand
        merit, nh = m_c, nh_c
        best = cand
        done += 1
        if lam_s == 0.0:
            break
        if lam_s == 1.0 and va == 0.0 and vw == 0.0 and vg == 0.0 and vc == 0.0:
            break  # the full step meets every true limit: a re-linearisation would barely move it
    return _SOLVED, status, done, best, rows, solves, iters


@njit(cache=True)
def _refine(ref, current, goal, has_goal, motion, prm, pat, band, hint, obs):
    """A whole refinement in one compiled call (:func:`_prepare`, then the short cut or
    :func:`_passes`): nothing crosses into Python between them. Returns (outcome: _SOLVED (also
    for the short cut, 0 passes), _NO_PASS, _FIRST_PASS or _INVALID (a point or the goal is not
    finite), the solver's last status, passes, full_rel (T + 1, 2), the best path, the last
    working set (empty: none), solves, iterations)."""
    valid, st = _prepare(ref, current, goal, has_goal, motion, prm, pat, obs)
    none = np.zeros(0, np.bool_)
    if not valid:
        return _INVALID, ipm_SOLVED, 0, st.full_rel, st.full_rel, none, 0, 0
    if st.free_ok:
        return _SOLVED, ipm_SOLVED, 0, st.full_rel, st.free, none, 0, 0
    outcome, status, passes, best, rows, solves, iters = _passes(st, prm, pat, band, hint)
    return outcome, status, passes, st.full_rel, best, rows, solves, iters


@njit(cache=True)
def _start_rows(pat, data, start, free_dev, h_l, h_u, hint, warm, n):
    """The first working set as a mask (m,): the goal box, every row within ``pat.row_scale``
    of its bound at the deviations ``start`` or ``free_dev`` (T + 1, 2; empty: none), and the
    masks ``hint`` and ``warm`` (empty: none)."""
    m = h_l.shape[0]
    keep = np.zeros(m, np.bool_)
    g0 = m - pat.clear_csc.shape[0] - 4
    keep[g0:g0 + 4] = True
    g = np.empty(m)
    x = np.empty(n)
    margin = np.empty(m)
    for i in range(m):
        margin[i] = -pat.row_scale[i]
    for E in (start, free_dev):
        if E.shape[0] == 0:
            continue
        T = E.shape[0] - 1
        for j in range(n):
            x[j] = 0.0
        for k in range(T):
            x[k] = E[k + 1, 0]
            x[T + k] = E[k + 1, 1]
        _mark_rows(pat.indptr, pat.indices, data, x, h_l, h_u, margin, keep, g)
    for extra in (hint, warm):
        for i in range(extra.shape[0]):
            keep[i] = keep[i] or extra[i]
    return keep


@njit(cache=True)
def _mark_rows(indptr, indices, data, x, h_l, h_u, margin, keep, g):
    """g = G x (G in CSC: ``indptr``, ``indices``, ``data``) and every row outside ``keep`` whose
    g is beyond its bounds widened by ``margin`` (m,) -- h_l - margin <= g <= h_u + margin -- added
    to ``keep``. Returns whether one was added. (The working set's test of its start points,
    with a negative margin, and of its answers.)"""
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
def _path_cost(path, ref, gx, gy, ghost, prm, d3):
    """The QP's cost (module docstring) of ``path`` (T + 1, 2) against ``ref``: tracking of the
    points 1 .. T - 1, the terminal point against the goal (gx, gy), the deviations' differences,
    and (w_jerk > 0) the jerk ``d3`` (4,) of [ghost (3, 2), path[1:]]."""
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
    cost = prm.w_track * track + prm.w_terminal * (tx * tx + ty * ty) + prm.w_smooth * smooth
    if prm.w_jerk > 0:
        jerk = 0.0
        for a in range(2):
            for k in range(T):
                j = 0.0
                for i in range(4):  # the point k + i of [p_-2, p_-1, p_0 (the ghost), p_1 .. p_T]
                    j += d3[i] * (ghost[k + i, a] if k + i < 3 else path[k + i - 2, a])
                jerk += j * j
        cost += prm.w_jerk * jerk
    return cost


@njit(cache=True)
def _path_excess(path, gx, gy, fx, fy, prm, u):
    """:meth:`QPRefiner.excess` of ``path`` (T + 1, 2): the central velocity v and second
    difference a at each interior point, the car's direction u (into ``u``: the held heading of
    :func:`~flowplan.refine.kinematics.car_directions` with the non-holonomic rows, else the
    nearest moving one), alpha = a . u, omega = (u x a) / |v| (below min_speed the lateral
    acceleration u x a itself), the yaw-rate bound min(w_keep, lat_keep / |v|) (w_keep x min_speed
    below min_speed; lat_keep < 0: no lateral limit), the non-holonomic rows against the previous
    row's heading, and the goal box. Returns the summed excess (acceleration, yaw rate, goal box,
    non-holonomic rows)."""
    dt, min_speed, nonholonomic, w_keep, lat_keep = prm.dt, prm.min_speed, prm.nonholonomic, prm.w_keep, prm.lat_keep
    R = path.shape[0] - 2
    v = np.empty((R, 2))
    moving = np.empty(R, np.bool_)
    for k in range(R):
        v[k, 0] = (path[k + 2, 0] - path[k, 0]) / (2 * dt)
        v[k, 1] = (path[k + 2, 1] - path[k, 1]) / (2 * dt)
        moving[k] = math.sqrt(v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1]) >= min_speed
    if nonholonomic:
        _car_directions(v, moving, fx, fy, prm.heading_step, prm.curvature_dt, u)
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
        viol_a += max(alpha - prm.accel_up, 0.0) + max(-alpha - prm.brake, 0.0)
        viol_w += max(abs(omega) - bound, 0.0)
        if nonholonomic:  # hard rows in the QP
            ahead = vx * px + vy * py
            side = abs(px * vy - py * vx) - prm.tan_step * ahead - prm.creep
            viol_nh += max(-ahead - prm.creep, 0.0) + max(side, 0.0)
            px, py = ux, uy
    viol_g = max(abs(path[-1, 0] - gx) - prm.goal_radius, 0.0) + max(abs(path[-1, 1] - gy) - prm.goal_radius, 0.0)
    return viol_a, viol_w, viol_g, viol_nh


@njit(cache=True)
def _linearise(Q, E, u, st, prm, pat, vals, h_l, h_u):
    """The rows of one pass linearised at the path ``Q`` (T + 1, 2), whose deviation from the
    reference is ``E``, with the car's directions ``u`` (T - 1, 2) along it, the heading now, the
    goal's offset g - p^ref_T and the obstacles of the :class:`_Start` ``st``: their values into
    ``vals`` (G.data's order), their bounds into ``h_l``, ``h_u`` (the clearance rows: :func:`_clear_rows`).

    Per interior point k (row r = k - 1) of the path Q: alpha = a . v / |v| and omega = (v x a) /
    |v|^2 and their gradients in v and a (below min_speed the acceleration along the car's
    direction u and across it, a . n), mapped onto the points k - 1, k, k + 1 by the central
    differences ``cv`` and ``ca``; each row's constant part is its value at Q minus the gradient
    times E's own central velocity and second difference, so that row(d) = const + J d. The
    non-holonomic rows hold the previous row's heading fixed: v_k . u_{k-1} >= -creep and
    |v_k . n_{k-1}| <= tan(heading_step) v_k . u_{k-1} + creep. ``slot_index`` (7, R, 3, 2): the
    entry of G.data of each (row block, row, point offset, axis), -1 for the fixed point 0."""
    dt, min_speed, nonholonomic, tan = prm.dt, prm.min_speed, prm.nonholonomic, prm.tan_step
    accel_up, brake, w_keep, lat_keep, creep = prm.accel_up, prm.brake, prm.w_keep, prm.lat_keep, prm.creep
    fx, fy, cv, ca, slot_index = st.fallback[0], st.fallback[1], pat.cv, pat.ca, pat.slot_csc
    goal_dev = st.goal_dev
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
        else:  # rows that do not apply get finite wide bounds
            for blk in range(4, 7):
                h_l[blk * R + r], h_u[blk * R + r] = -_WIDE, _WIDE
    g, gdx, gdy, goal_radius = 7 * R, goal_dev[0], goal_dev[1], prm.goal_radius
    # goal rows 2 ax: d_T - s <= r + goal_dev;  2 ax + 1: d_T + s >= -r + goal_dev
    h_l[g], h_u[g] = -np.inf, goal_radius + gdx
    h_l[g + 1], h_u[g + 1] = -goal_radius + gdx, np.inf
    h_l[g + 2], h_u[g + 2] = -np.inf, goal_radius + gdy
    h_l[g + 3], h_u[g + 3] = -goal_radius + gdy, np.inf
    if pat.clear_csc.shape[0] > 0:
        _clear_rows(Q, E, u, st.obs, prm, pat, vals, h_l, h_u)
