"""A primal-dual interior-point solver for the refinement QP's banded structure.

The refinement QP (:mod:`flowplan.refine.qp`) is small and always has the same shape: a fixed
positive-definite quadratic in the 2T point deviations, which couples a point only with its
three neighbours on either side (the jerk term), and rows that each touch three consecutive
points (alpha, omega, velocity rows) or one (the goal box), plus slacks with linear penalties.
Ordered point by point (x_1, y_1, x_2, y_2, ...) every matrix the method needs is a band of
half-width 7, so a Newton step is a banded Cholesky factorisation of a 160 x 160 matrix
(~10 us compiled) instead of a general sparse KKT factorisation. Written for this problem:
nothing is set up per plan (:func:`setup_band` once per horizon), and a solve takes whichever
rows its caller keeps (the refinement's working set, :mod:`flowplan.refine.qp`).

The problem, each row in one-sided form (a two-sided row of the caller becomes two rows):

    min  1/2 x'Hx + q'x + sum_{i soft} w_i s_i
    s.t. a_i'x - s_i <= b_i  (soft rows, s_i >= 0),   a_i'x <= b_i  (hard rows)

A soft row's slack is its own: where the caller's two rows share one slack they are the two
sides of one interval (|f(x)| <= r + s), and at most one side can be violated at a time, so one
slack each is the same problem (the penalty is w times the excess either way). The method is
Mehrotra's predictor-corrector on the KKT conditions

    Hx + q + A'lam = 0,   w - lam - mu = 0 (soft),   a'x - s + z = b,   lam z = 0,   mu s = 0,

with every per-row variable (z, s, lam, mu) eliminated, leaving (H + A' Theta^-1 A) dx = r with
Theta_i = z_i / lam_i + s_i / mu_i, banded like H. It stops when the residuals are below
``tol`` relative to the problem's own scale and the mean complementarity below ``tol``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from flowplan.core.jit import njit

#: status codes of :func:`solve_banded_qp`
SOLVED, MAX_ITER, NOT_PD = 0, 1, 2
STATUS_NAMES = {SOLVED: "solved", MAX_ITER: "max_iter", NOT_PD: "not positive definite"}


class Band(NamedTuple):
    """The refinement QP as :func:`solve_two_sided` reads it, set up once per horizon by
    :func:`setup_band`: the cost reordered point by point into a band, and for every row of G
    the positions of its values in ``G.data`` and of its slack, so a solve only gathers values."""

    Hb: np.ndarray  # (nd, p + 1) lower band of the quadratic in the banded order
    orig: np.ndarray  # (nd,) the caller's column of each banded variable
    n_all: int  # the caller's columns, slacks included
    pos: np.ndarray  # (m, K) each row's entries in G.data (-1: a zero), banded columns ascending
    slack_pos: np.ndarray  # (m,) the row's slack entry in G.data (-1: none)
    slack_col: np.ndarray  # (m,) the slack's column
    cols: np.ndarray  # (m, K) each row's variables in the banded order
    tol: float
    max_iter: int
    warm_delta: float  # how far a warm start moves into the interior (solve_banded_qp's delta)


def setup_band(P: sp.spmatrix, G: sp.csc_matrix, tol: float, max_iter: int, warm_delta: float) -> Band:
    """The :class:`Band` of the QP min 1/2 x'Px + c'x s.t. h_l <= Gx <= h_u whose quadratic
    (P, upper triangle) covers the first 2T columns (x then y deviations) and no slack, and whose
    rows each have at most one slack column."""
    G = G.tocsc()
    n = G.shape[1]
    diag = P.diagonal()
    nd = int(np.count_nonzero(diag))
    if nd % 2 or (diag[:nd] == 0).any() or (diag[nd:] != 0).any():
        raise ValueError("ipm: the quadratic must cover the first 2T columns (x then y) and no slack")
    T = nd // 2
    orig = (np.arange(nd) % 2) * T + np.arange(nd) // 2  # internal 2k + axis <- column axis * T + k
    inv = np.empty(nd, dtype=np.int64)
    inv[orig] = np.arange(nd)
    full = (P + P.T - sp.diags(diag)).tocsc()[:nd, :nd].toarray()[np.ix_(orig, orig)]
    col_of = np.repeat(np.arange(n), np.diff(G.indptr))  # each entry's row and column
    row_of = G.indices
    m = G.shape[0]
    K = int(np.bincount(row_of[col_of < nd], minlength=m).max())
    pos = np.full((m, K), -1, dtype=np.int64)
    cols = np.full((m, K), -1, dtype=np.int64)
    fill = np.zeros(m, dtype=np.int64)
    slack_pos = np.full(m, -1, dtype=np.int64)
    slack_col = np.zeros(m, dtype=np.int64)
    for e in range(G.nnz):
        r, j = row_of[e], col_of[e]
        if j < nd:
            pos[r, fill[r]], cols[r, fill[r]] = e, inv[j]
            fill[r] += 1
        elif slack_pos[r] != -1:
            raise ValueError(f"ipm: row {r} has two slacks")
        else:
            slack_pos[r], slack_col[r] = e, j
    # a row with fewer than K variables (point 0 is fixed) repeats its first with a zero value
    cols = np.where(cols < 0, cols[:, :1], cols)
    order = np.argsort(cols, axis=1, kind="stable")
    cols = np.take_along_axis(cols, order, 1)
    pos = np.take_along_axis(pos, order, 1)
    if (cols < 0).any():
        raise ValueError("ipm: every constraint row needs a point variable")
    # the band: as wide as the quadratic's or the widest row's reach, whichever is wider
    nz = np.argwhere(full != 0)
    p = max(int(np.abs(nz[:, 0] - nz[:, 1]).max()), int((cols[:, -1] - cols[:, 0]).max()))
    Hb = np.zeros((nd, p + 1))
    for k in range(p + 1):
        Hb[k:, k] = np.diagonal(full, -k)
    return Band(Hb, orig, n, pos, slack_pos, slack_col, cols, float(tol), int(max_iter), float(warm_delta))


@njit(cache=True)
def _factor(M, L, inv_diag):
    """Cholesky factor of a banded SPD matrix: M[i, k] = M(i, i - k), k = 0 .. p (the lower band);
    L gets the same layout, ``inv_diag`` the reciprocals of its diagonal (the solves multiply).
    False where a pivot is not positive."""
    n, w = M.shape
    p = w - 1
    for j in range(n):
        s = M[j, 0]
        for k in range(1, min(p, j) + 1):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        L[j, 0] = d
        r = 1.0 / d
        inv_diag[j] = r
        for i in range(j + 1, min(n, j + p + 1)):
            off = i - j
            t = M[i, off]
            # L(i, j - k) L(j, j - k) for the columns j - k both rows reach
            for k in range(1, min(p - off, j) + 1):
                t -= L[i, off + k] * L[j, k]
            L[i, off] = t * r
    return True


@njit(cache=True)
def _solve_factored(L, inv_diag, r, out):
    """out = (L L')^-1 r for a banded factor L (layout of :func:`_factor`)."""
    n, w = L.shape
    p = w - 1
    for i in range(n):
        t = r[i]
        for k in range(1, min(p, i) + 1):
            t -= L[i, k] * out[i - k]
        out[i] = t * inv_diag[i]
    for i in range(n - 1, -1, -1):
        t = out[i]
        for k in range(1, min(p, n - 1 - i) + 1):
            t -= L[i + k, k] * out[i + k]
        out[i] = t * inv_diag[i]


@njit(cache=True)
def _band_matvec(Hb, x, out):
    """out = H x for a symmetric banded H stored as its lower band."""
    n, w = Hb.shape
    p = w - 1
    for i in range(n):
        out[i] = Hb[i, 0] * x[i]
    for i in range(n):
        for k in range(1, min(p, i) + 1):
            h = Hb[i, k]
            out[i] += h * x[i - k]
            out[i - k] += h * x[i]


@njit(cache=True)
def _step_to_boundary(v, dv, alpha):
    """The largest step <= alpha keeping v + step dv >= 0."""
    for i in range(v.shape[0]):
        if dv[i] < 0.0 and v[i] + alpha * dv[i] < 0.0:  # divides only where the bound is reached
            alpha = -v[i] / dv[i]
    return alpha


class Rows(NamedTuple):
    """The one-sided rows a'x - s <= b of :func:`solve_banded_qp` (m of them): ``cols`` (m, K)
    their variables' indices, ascending within a row and within the band of each other (a row
    with fewer than K variables repeats one with a zero coefficient), ``vals`` (m, K) their
    coefficients, ``b`` (m,) bounds, ``w`` (m,) slack penalties (> 0 on soft rows), ``soft``
    (m,) bool."""

    cols: np.ndarray
    vals: np.ndarray
    b: np.ndarray
    w: np.ndarray
    soft: np.ndarray


class _Packed(NamedTuple):
    """:class:`Rows` with each row's nonzero coefficients first (their order kept) and their
    count ``nk`` (m,): the loops skip the zeros a row was padded with (~30 % of the entries)."""

    cols: np.ndarray
    vals: np.ndarray
    nk: np.ndarray
    b: np.ndarray
    w: np.ndarray
    soft: np.ndarray


class _Point(NamedTuple):
    """The iterate (x (n,), and per row z, s, lam, mu (m,)), or a direction of it."""

    x: np.ndarray
    z: np.ndarray
    s: np.ndarray
    lam: np.ndarray
    mu: np.ndarray


class _Work(NamedTuple):
    """Per-iteration arrays: residuals rd (n,), rp, rs (m,), H x (n,); the Newton system's
    per-row reciprocals, its band M and factor L, the right-hand sides."""

    rd: np.ndarray
    hx: np.ndarray
    rp: np.ndarray
    rs: np.ndarray
    inv_theta: np.ndarray
    inv_lam: np.ndarray
    inv_mu: np.ndarray
    rho: np.ndarray
    rc1: np.ndarray
    rc2: np.ndarray
    M: np.ndarray
    L: np.ndarray
    inv_diag: np.ndarray
    rhs: np.ndarray


@njit(cache=True)
def _pack(rows):
    m, K = rows.cols.shape
    nk = np.empty(m, np.int64)
    cols_c = np.empty_like(rows.cols)
    vals_c = np.empty_like(rows.vals)
    for i in range(m):
        c = 0
        for k in range(K):
            if rows.vals[i, k] != 0.0:
                cols_c[i, c] = rows.cols[i, k]
                vals_c[i, c] = rows.vals[i, k]
                c += 1
        nk[i] = c
    return _Packed(cols_c, vals_c, nk, rows.b, rows.w, rows.soft)


@njit(cache=True)
def _start(v, r, x0, lam0, delta):
    """Fill the start point ``v``: x = 0 with every complementary pair positive and the slacks'
    dual residual zero (``delta`` <= 0), or the warm start of :func:`solve_banded_qp`. Returns
    the number of complementary pairs."""
    x, z, s, lam, mu = v
    cols, vals, nk, b, w, soft = r
    n_pairs = 0
    warm = delta > 0.0
    if warm:
        for j in range(x.shape[0]):
            x[j] = x0[j]
    for i in range(b.shape[0]):
        if warm:  # the guess, each pair at least delta inside (a'x - s + z = b where it can)
            t = 0.0
            for k in range(nk[i]):
                t += vals[i, k] * x[cols[i, k]]
            if soft[i]:
                s[i] = max(t - b[i], 0.0) + delta
                z[i] = max(b[i] - t + s[i], delta)
                li = min(max(lam0[i], delta * w[i]), (1.0 - delta) * w[i])
                lam[i] = li
                mu[i] = w[i] - li
                n_pairs += 2
            else:
                z[i] = max(b[i] - t, delta)
                lam[i] = max(lam0[i], delta)
                n_pairs += 1
        elif soft[i]:
            s[i] = max(-b[i], 0.0) + 1.0
            z[i] = s[i] + b[i]  # >= 1
            lam[i] = 0.5 * w[i]
            mu[i] = 0.5 * w[i]
            n_pairs += 2
        else:
            z[i] = max(b[i], 1.0)
            lam[i] = 1.0
            n_pairs += 1
    return n_pairs


@njit(cache=True)
def _theta_min(Hb, r):
    """(m,) the smallest Theta_i let into the Newton matrix: Theta_i^-1 |a_i|^2 <= 1e13 max
    diag(H), so the rounding of the factorisation stays far below the step (a row that binds is
    held to ~1e-13 of H's scale; below that the multipliers' update only amplifies rounding)."""
    h_max = 0.0
    for j in range(Hb.shape[0]):
        h_max = max(h_max, Hb[j, 0])
    out = np.empty(r.b.shape[0])
    for i in range(r.b.shape[0]):
        a2 = 0.0
        for k in range(r.nk[i]):
            a2 += r.vals[i, k] * r.vals[i, k]
        out[i] = a2 / (1e13 * h_max)
    return out


@njit(cache=True)
def _residuals(Hb, q, v, r, wk, n_pairs, scale_q):
    """The KKT residuals of ``v`` into ``wk`` (rd, rp, rs); returns (gap (mean
    complementarity), largest primal, slack and dual residual, the dual residual's scale, |x|'s
    largest entry)."""
    x, z, s, lam, mu = v
    cols, vals, nk, b, w, soft = r
    rd, hx, rp, rs = wk.rd, wk.hx, wk.rp, wk.rs
    n = x.shape[0]
    _band_matvec(Hb, x, hx)
    scale_d = scale_q
    for j in range(n):
        rd[j] = hx[j] + q[j]
        scale_d = max(scale_d, abs(hx[j]))
    err_p = 0.0
    err_s = 0.0
    gap = 0.0
    for i in range(b.shape[0]):
        t = 0.0
        li = lam[i]
        for k in range(nk[i]):
            c = cols[i, k]
            t += vals[i, k] * x[c]
            rd[c] += vals[i, k] * li
        rp[i] = t - s[i] + z[i] - b[i]
        rs[i] = w[i] - li - mu[i] if soft[i] else 0.0
        err_p = max(err_p, abs(rp[i]))
        err_s = max(err_s, abs(rs[i]))
        gap += li * z[i] + mu[i] * s[i]
    gap /= n_pairs
    err_d = 0.0
    for j in range(n):
        err_d = max(err_d, abs(rd[j]))
    x_max = 0.0
    for j in range(n):
        x_max = max(x_max, abs(x[j]))
    return gap, err_p, err_s, err_d, scale_d, x_max


@njit(cache=True)
def _newton(Hb, v, r, theta_min, wk):
    """Factor the reduced Newton matrix H + A' Theta^-1 A of ``v`` into ``wk`` (L, inv_diag, and
    the per-row reciprocals); False when it is not positive definite even after a relative
    diagonal shift (near the optimum Theta spans ~30 orders of magnitude and rounding can cost
    the factorisation its last pivots)."""
    _, z, s, lam, mu = v
    cols, vals, nk, _, _, soft = r
    M, inv_lam, inv_mu, inv_theta = wk.M, wk.inv_lam, wk.inv_mu, wk.inv_theta
    n, w1 = Hb.shape
    for j in range(n):
        for k in range(w1):
            M[j, k] = Hb[j, k]
    for i in range(z.shape[0]):  # (reciprocals once: the divisions were most of an iteration's time)
        il = 1.0 / lam[i]
        inv_lam[i] = il
        th = z[i] * il
        if soft[i]:
            im = 1.0 / mu[i]
            inv_mu[i] = im
            th += s[i] * im
        d = 1.0 / max(th, theta_min[i])
        inv_theta[i] = d
        for k1 in range(nk[i]):
            c1 = cols[i, k1]
            v1 = vals[i, k1] * d
            for k2 in range(k1 + 1):
                M[c1, c1 - cols[i, k2]] += v1 * vals[i, k2]
    if _factor(M, wk.L, wk.inv_diag):
        return True
    for j in range(n):
        M[j, 0] *= 1.0 + 1e-10
    return _factor(M, wk.L, wk.inv_diag)


@njit(cache=True)
def _direction(v, r, wk, d, aff, centre, corrector):
    """The Newton direction of ``v`` into ``d``: the predictor (affine), or -- ``corrector`` --
    Mehrotra's corrector from the predictor ``aff`` with the centring term ``centre`` (sigma x
    gap). Returns the largest step <= 1 that keeps every pair nonnegative."""
    _, z, s, lam, mu = v
    cols, vals, nk, _, _, soft = r
    rd, rp, rs, rho, rc1, rc2, rhs = wk.rd, wk.rp, wk.rs, wk.rho, wk.rc1, wk.rc2, wk.rhs
    inv_lam, inv_mu, inv_theta = wk.inv_lam, wk.inv_mu, wk.inv_theta
    dx, dz, ds, dlam, dmu = d
    m = z.shape[0]
    for i in range(m):
        if not corrector:
            rc1[i] = lam[i] * z[i]
            rc2[i] = mu[i] * s[i]
        else:
            rc1[i] = lam[i] * z[i] + aff.lam[i] * aff.z[i] - centre
            rc2[i] = mu[i] * s[i] + aff.mu[i] * aff.s[i] - centre
        t = rp[i] - rc1[i] * inv_lam[i]
        if soft[i]:
            t += (rc2[i] + s[i] * rs[i]) * inv_mu[i]
        rho[i] = t
    for j in range(rhs.shape[0]):
        rhs[j] = -rd[j]
    for i in range(m):
        f = rho[i] * inv_theta[i]
        for k in range(nk[i]):
            rhs[cols[i, k]] -= vals[i, k] * f
    _solve_factored(wk.L, wk.inv_diag, rhs, dx)
    for i in range(m):
        t = 0.0
        for k in range(nk[i]):
            t += vals[i, k] * dx[cols[i, k]]
        dl = (t + rho[i]) * inv_theta[i]
        dlam[i] = dl
        dz[i] = (-rc1[i] - z[i] * dl) * inv_lam[i]
        if soft[i]:
            dm = rs[i] - dl
            dmu[i] = dm
            ds[i] = (-rc2[i] - s[i] * dm) * inv_mu[i]
    alpha = _step_to_boundary(z, dz, 1.0)
    alpha = _step_to_boundary(lam, dlam, alpha)
    alpha = _step_to_boundary(s, ds, alpha)
    return _step_to_boundary(mu, dmu, alpha)


@njit(cache=True)
def _centring(v, d, alpha, n_pairs, gap, aff):
    """Mehrotra's sigma from the predictor ``d`` and its step ``alpha`` (the complementarity it
    would reach against ``gap``); ``d`` is kept in ``aff`` for the corrector."""
    _, z, s, lam, mu = v
    g_aff = 0.0
    for i in range(z.shape[0]):
        g_aff += (lam[i] + alpha * d.lam[i]) * (z[i] + alpha * d.z[i]) + (mu[i] + alpha * d.mu[i]) * (s[i] + alpha * d.s[i])
        aff.lam[i] = d.lam[i]
        aff.z[i] = d.z[i]
        aff.mu[i] = d.mu[i]
        aff.s[i] = d.s[i]
    g_aff /= n_pairs
    return (g_aff / gap) ** 3 if gap > 0.0 else 0.0


@njit(cache=True)
def _move(v, d, alpha, soft):
    """v += alpha d (the slack pairs of soft rows only); returns the largest change of x."""
    step = 0.0
    for j in range(v.x.shape[0]):
        v.x[j] += alpha * d.x[j]
        step = max(step, abs(alpha * d.x[j]))
    for i in range(v.z.shape[0]):
        v.z[i] += alpha * d.z[i]
        v.lam[i] += alpha * d.lam[i]
        if soft[i]:
            v.s[i] += alpha * d.s[i]
            v.mu[i] += alpha * d.mu[i]
    return step


@njit(cache=True)
def solve_banded_qp(Hb, q, rows, tol, max_iter, x0, lam0, delta):
    """Solve the QP of the module docstring.

    Hb (n, p + 1) lower band of H (Hb[i, k] = H(i, i - k)); q (n,); ``rows`` the m one-sided rows
    (:class:`Rows`). Converged: the mean complementarity below ``tol`` x max(1, w), the primal
    and slack residuals below 1e-9 of their scales, and either the dual residual below 1e-9 of
    |Hx| + |q| or a last step that moved x by less than 1e-9 (1 + |x|). (The second because the
    dual residual stops falling -- and then grows -- in float64 once the barrier terms span ~30
    orders of magnitude: the multipliers of the active rows carry the rounding, not x.)

    Start: x = 0 with every row's z and lam positive (``delta`` <= 0), or -- 0 < ``delta`` < 0.5,
    a warm start -- x = ``x0`` (n,), each row's multiplier ``lam0`` (m,) (0 for a row the guess
    has none for) and z, s the row's values at x0, every one moved at least ``delta`` into the
    interior (a soft row's lam into [delta w, (1 - delta) w]). From the answer of a similar
    problem (the refinement's second pass, linearised at the first's answer) that takes ~30 %
    fewer iterations than the cold start; the answer is the same to the tolerance.
    Returns (x (n,), s (m,) slacks, status, iterations, lam (m,) the rows' multipliers)."""
    n = Hb.shape[0]
    r = _pack(rows)
    m = r.b.shape[0]
    v = _Point(np.zeros(n), np.empty(m), np.zeros(m), np.empty(m), np.zeros(m))
    d = _Point(np.empty(n), np.empty(m), np.zeros(m), np.empty(m), np.zeros(m))
    aff = _Point(np.empty(0), np.empty(m), np.zeros(m), np.empty(m), np.zeros(m))
    wk = _Work(np.empty(n), np.empty(n), np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.zeros(m),
               np.empty(m), np.empty(m), np.empty(m), np.empty_like(Hb), np.empty_like(Hb), np.empty(n), np.empty(n))
    n_pairs = _start(v, r, x0, lam0, delta)
    scale_q = 1.0
    for j in range(n):
        scale_q = max(scale_q, abs(q[j]))
    scale_b = 1.0
    scale_w = 1.0
    for i in range(m):
        scale_b = max(scale_b, abs(r.b[i]))
        scale_w = max(scale_w, r.w[i])
    theta_min = _theta_min(Hb, r)
    sigma = 0.0
    step = np.inf  # the last iteration's largest change of x
    for it in range(max_iter):
        gap, err_p, err_s, err_d, scale_d, x_max = _residuals(Hb, q, v, r, wk, n_pairs, scale_q)
        if gap <= tol * scale_w and err_p <= 1e-9 * scale_b and err_s <= 1e-9 * scale_w \
                and (err_d <= 1e-9 * scale_d or step <= 1e-9 * (1.0 + x_max)):
            return v.x, v.s, SOLVED, it, v.lam
        if not _newton(Hb, v, r, theta_min, wk):
            return v.x, v.s, NOT_PD, it, v.lam
        # predictor (affine) and corrector directions share the factorisation
        alpha = _direction(v, r, wk, d, aff, 0.0, False)
        sigma = _centring(v, d, alpha, n_pairs, gap, aff)
        alpha = _direction(v, r, wk, d, aff, sigma * gap, True)
        step = _move(v, d, min(1.0, 0.99 * alpha), r.soft)
    return v.x, v.s, MAX_ITER, max_iter, v.lam


@njit(cache=True)
def solve_two_sided(band, c, data, h_l, h_u, keep, x_warm, lam_warm, delta):
    """The refinement QP as its caller writes it, solved by :func:`solve_banded_qp`: rows
    h_l <= G x <= h_u (either side may be infinite) with G's values ``data`` laid out as
    ``band`` (:class:`Band`) says; only the rows where ``keep`` (m,) is True are kept. The cost
    is 1/2 x'Hx + c'x over the caller's columns. Each finite side becomes a one-sided row (soft
    where its slack loosens it, at the slack's price in ``c`` per unit of the row). ``delta`` >
    0: start from the answer of a similar problem, ``x_warm`` (n_all,) and ``lam_warm`` (m, 2),
    the multipliers of each row's upper and lower side (:func:`solve_banded_qp`'s warm start).
    Returns (x (n_all,) in the caller's columns, slacks included, status, the multipliers
    (m, 2) of the kept rows, zero elsewhere, the iterations)."""
    pos, slack_pos, slack_col, cols_all, orig = band.pos, band.slack_pos, band.slack_col, band.cols, band.orig
    K = cols_all.shape[1]
    m_all = h_l.shape[0]
    nr = 0
    for r in range(m_all):
        if keep[r]:
            nr += int(h_u[r] < np.inf) + int(h_l[r] > -np.inf)
    m = nr
    cols = np.empty((m, K), np.int64)
    vals = np.empty((m, K))
    b = np.empty(m)
    w = np.zeros(m)
    soft = np.zeros(m, np.bool_)
    scol = np.full(m, -1, np.int64)
    sscale = np.ones(m)
    row_of = np.full(m, -1, np.int64)  # the caller's row and side of each one-sided row
    side_of = np.zeros(m, np.int64)
    lam0 = np.zeros(m)
    i = 0
    for r in range(m_all):
        if not keep[r]:
            continue
        sc = data[slack_pos[r]] if slack_pos[r] >= 0 else 0.0
        for side in range(2):
            bound = h_u[r] if side == 0 else -h_l[r]
            if not bound < np.inf:
                continue
            sign = 1.0 if side == 0 else -1.0
            for k in range(K):
                cols[i, k] = cols_all[r, k]
                vals[i, k] = sign * data[pos[r, k]] if pos[r, k] >= 0 else 0.0
            b[i] = bound
            row_of[i], side_of[i] = r, side
            if delta > 0.0:
                lam0[i] = lam_warm[r, side]
            if sign * sc < 0.0:  # the slack loosens this side
                soft[i] = True
                sscale[i] = abs(sc)
                w[i] = c[slack_col[r]] / abs(sc)
                scol[i] = slack_col[r]
            i += 1
    n = orig.shape[0]
    q = np.empty(n)
    x0 = np.zeros(n)
    for j in range(n):
        q[j] = c[orig[j]]
        if delta > 0.0:
            x0[j] = x_warm[orig[j]]
    x_int, s, status, iters, lam = solve_banded_qp(band.Hb, q, Rows(cols, vals, b, w, soft), band.tol, band.max_iter,
                                                   x0, lam0, delta)
    x = np.zeros(band.n_all)
    for j in range(n):
        x[orig[j]] = x_int[j]
    lam_rows = np.zeros((m_all, 2))
    for i in range(m):  # a slack column shared by two sides of one interval: the larger
        if soft[i]:
            x[scol[i]] = max(x[scol[i]], s[i] / sscale[i])
        if row_of[i] >= 0:
            lam_rows[row_of[i], side_of[i]] = lam[i]
    return x, status, lam_rows, iters
