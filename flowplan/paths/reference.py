"""Reference futures from the current state alone (torch, batched): the constant-velocity
extrapolation every predictor is held to, the cubic Hermite curve from the ego's current
state to its goal state (the goal-conditioned reference a learned planner must beat), and the
ego along its route's centre line (:func:`route_following`). They are the baselines of the
evaluation and the origin of the residual trajectory space (:mod:`flowplan.model.space`).

Times t_k = k dt, k = 1..Tf, after the current step (t = 0). Shapes: (..., Tf, 4) states
(x, y, vx, vy) in the frame of the inputs.
"""

from __future__ import annotations

import functools

import torch

from flowplan.core.constants import DT


def _times(tf: int, dt: float, like: torch.Tensor) -> torch.Tensor:
    return torch.arange(1, tf + 1, device=like.device, dtype=like.dtype) * dt


def constant_velocity(p0: torch.Tensor, v0: torch.Tensor, tf: int, dt: float = DT) -> torch.Tensor:
    """p0, v0 (..., 2) -> (..., Tf, 4): p0 + v0 t at constant velocity v0."""
    t = _times(tf, dt, p0)[:, None]
    pos = p0[..., None, :] + v0[..., None, :] * t
    return torch.cat([pos, v0[..., None, :].expand_as(pos)], -1)


@functools.lru_cache(maxsize=16)
def _hermite_basis(tf: int, dt: float, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """(2 Tf, 4): rows 0..Tf-1 map (p0, v0, p1, v1) to the positions at t_1..t_Tf, rows Tf.. to
    the velocities (the Hermite basis functions and their derivatives; computed once per shape)."""
    T = tf * dt
    s = torch.arange(1, tf + 1, dtype=torch.float64) * dt / T  # (Tf,) in (0, 1]
    pos = torch.stack([2 * s**3 - 3 * s**2 + 1, (s**3 - 2 * s**2 + s) * T, -2 * s**3 + 3 * s**2, (s**3 - s**2) * T], -1)
    vel = torch.stack([(6 * s**2 - 6 * s) / T, 3 * s**2 - 4 * s + 1, (-6 * s**2 + 6 * s) / T, 3 * s**2 - 2 * s], -1)
    return torch.cat([pos, vel]).to(dtype=dtype, device=device)


def hermite(p0: torch.Tensor, v0: torch.Tensor, p1: torch.Tensor, v1: torch.Tensor, tf: int,
            dt: float = DT) -> torch.Tensor:
    """(..., Tf, 4): the cubic with p(0) = p0, p'(0) = v0, p(T) = p1, p'(T) = v1, T = Tf dt,
    sampled at t_1..t_Tf (positions and their exact derivatives). One product with the basis
    of :func:`_hermite_basis` (the planner computes a reference every tick)."""
    coef = torch.stack([p0, v0, p1, v1], -2)  # (..., 4, 2)
    both = torch.matmul(_hermite_basis(tf, float(dt), p0.dtype, p0.device), coef)  # (..., 2 Tf, 2)
    return torch.cat([both[..., :tf, :], both[..., tf:, :]], -1)


def reference_futures(ego_now: torch.Tensor, goal: torch.Tensor, agents_now: torch.Tensor, tf: int,
                      dt: float = DT, route: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """(B, 1 + A, Tf, 4): the ego's Hermite curve to its goal state -- or with ``route`` (points
    (B, R, 2), valid (B, R)) the ego along its route (:func:`route_following`) -- and each agent's
    constant velocity. ego_now (B, 4) and agents_now (B, A, 4) states (x, y, vx, vy); goal (B, 6)
    :class:`~flowplan.data.features.GoalChannel` (x, y, cos, sin, vx, vy)."""
    if route is None:
        ego = hermite(ego_now[:, :2], ego_now[:, 2:4], goal[:, 0:2], goal[:, 4:6], tf, dt)
    else:
        ego = route_following(ego_now, goal, route[0], route[1], tf, dt)
    agents = constant_velocity(agents_now[..., :2], agents_now[..., 2:4], tf, dt)
    return torch.cat([ego[:, None], agents], 1)


def has_goal(goal: torch.Tensor) -> torch.Tensor:
    """(B,) bool: which goal vectors (B, 6) hold a goal -- a real goal's cos, sin have unit norm;
    the all-zero vector is "no goal" (route-only conditioning)."""
    return (goal[:, 2] ** 2 + goal[:, 3] ** 2) > 0.5


def _smoothstep(u: torch.Tensor) -> torch.Tensor:
    u = u.clamp(0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _on_route(p: torch.Tensor, a: torch.Tensor, ab: torch.Tensor, length: torch.Tensor, s_start: torch.Tensor):
    """Arc length (B,) and signed lateral offset (B,) (left positive) of points p (B, 2) on the
    nearest segment of routes with segment starts a (B, R-1, 2), vectors ab, lengths and arc
    lengths at their starts (B, R-1)."""
    l2 = (length * length).clamp_min(1e-12)
    ap = p[:, None, :] - a
    u = ((ap * ab).sum(-1) / l2).clamp(0.0, 1.0)
    dist = (ap - u[..., None] * ab).norm(dim=-1)
    k = dist.argmin(-1, keepdim=True)
    u_k = u.gather(1, k)[:, 0]
    s = s_start.gather(1, k)[:, 0] + u_k * length.gather(1, k)[:, 0]
    ab_k = ab.gather(1, k[..., None].expand(-1, -1, 2))[:, 0]
    ap_k = ap.gather(1, k[..., None].expand(-1, -1, 2))[:, 0]
    cross = ab_k[:, 0] * ap_k[:, 1] - ab_k[:, 1] * ap_k[:, 0]
    return s, cross / length.gather(1, k)[:, 0].clamp_min(1e-6)


def route_following(ego_now: torch.Tensor, goal: torch.Tensor, route: torch.Tensor, route_valid: torch.Tensor,
                    tf: int, dt: float = DT, settle: float = 3.0) -> torch.Tensor:
    """(B, Tf, 4): the ego along its route's centre line, the reference in which lane following
    is the default. ego_now (B, 4) x, y, vx, vy; goal (B, 6) :class:`GoalChannel` (all zeros:
    no goal); route (B, R, 2) points ahead of the ego and route_valid (B, R) a prefix (as in a
    :class:`~flowplan.data.features.Sample`); past its last point a route goes on straight.

    Along the route the arc length follows the 1-D cubic Hermite from the ego's speed along the
    route to the goal's projection onto it and the goal's speed (never backwards), or without a
    goal the ego's speed held; across it the ego's lateral offset now decays to zero over
    ``settle`` seconds (smoothstep) while the goal's offset is taken on over the horizon -- or,
    for a goal beyond the route's end (a map that ends before it), only past that end.
    Velocities are the central differences of the positions. Samples whose route has fewer than
    two valid points get the Hermite curve to the goal (:func:`hermite`)."""
    b, r = route_valid.shape
    dtype = ego_now.dtype
    n = route_valid.sum(-1)
    ok = n >= 2
    seg = route[:, 1:] - route[:, :-1]  # (B, R-1, 2)
    seg_ok = route_valid[:, 1:] & route_valid[:, :-1]
    last = (n - 2).clamp_min(0)
    last_seg = seg.gather(1, last[:, None, None].expand(-1, 1, 2))  # (B, 1, 2)
    last_seg = torch.where(last_seg.norm(dim=-1, keepdim=True) > 1e-6, last_seg, torch.tensor([1.0, 0.0], dtype=dtype))
    seg = torch.where(seg_ok[..., None], seg, last_seg)  # straight on past the route's end
    pts = torch.cat([route[:, :1], route[:, :1] + seg.cumsum(1)], 1)
    a, length = pts[:, :-1], seg.norm(dim=-1).clamp_min(1e-6)
    s_start = torch.cat([torch.zeros(b, 1, dtype=dtype), length.cumsum(1)[:, :-1]], 1)
    s_ego, d_ego = _on_route(ego_now[:, :2], a, seg, length, s_start)
    s_goal, d_goal = _on_route(goal[:, :2], a, seg, length, s_start)

    def tangent_at(s):  # (B, ...) arc lengths -> segment index (B, ...) and unit tangents (..., 2)
        k = (torch.searchsorted(s_start.contiguous(), s.contiguous(), right=True) - 1).clamp(0, r - 2)
        return k, seg.gather(1, k[..., None].expand(*k.shape, 2)) / length.gather(1, k)[..., None]

    _, t_ego = tangent_at(s_ego[:, None])
    _, t_goal = tangent_at(s_goal[:, None])
    v_along = (ego_now[:, 2:4] * t_ego[:, 0]).sum(-1)
    goal_on = has_goal(goal)
    vg_along = (goal[:, 4:6] * t_goal[:, 0]).sum(-1)
    t = _times(tf, dt, ego_now)  # (Tf,)
    big_t = tf * dt
    u = t / big_t
    h10, h01, h11 = (u**3 - 2 * u**2 + u) * big_t, -2 * u**3 + 3 * u**2, (u**3 - u**2) * big_t  # Hermite basis, s(0) = 0
    ds_goal = h10 * v_along[:, None] + h01 * (s_goal - s_ego)[:, None] + h11 * vg_along[:, None]
    ds_free = v_along.clamp_min(0.0)[:, None] * t
    ds = torch.where(goal_on[:, None], ds_goal, ds_free).clamp_min(0.0).cummax(-1).values
    s = s_ego[:, None] + ds  # (B, Tf)
    # the goal's offset: over the horizon, or, for a goal beyond the route's end (a map that ends
    # before it), only past that end -- on the mapped route the lane is followed, not cut across
    s_end = s_start.gather(1, last[:, None])[:, 0] + length.gather(1, last[:, None])[:, 0]
    beyond = (s_goal > s_end + 1.0)[:, None]
    take = torch.where(beyond, _smoothstep((s - s_end[:, None]) / (s_goal - s_end).clamp_min(1.0)[:, None]),
                       _smoothstep(u).expand_as(s))
    d = d_ego[:, None] * (1.0 - _smoothstep(t / settle)) + torch.where(goal_on, d_goal, 0.0)[:, None] * take
    k, tan = tangent_at(s)
    base = a.gather(1, k[..., None].expand(-1, -1, 2)) + (s - s_start.gather(1, k))[..., None] * tan
    pos = base + d[..., None] * torch.stack([-tan[..., 1], tan[..., 0]], -1)
    prev = torch.cat([ego_now[:, None, :2], pos[:, :-1]], 1)
    nxt = torch.cat([pos[:, 1:], 2 * pos[:, -1:] - pos[:, -2:-1]], 1)
    vel = (nxt - prev) / (2 * dt)
    out = torch.cat([pos, vel], -1)
    if bool(ok.all()):
        return out
    fallback = hermite(ego_now[:, :2], ego_now[:, 2:4], goal[:, 0:2], goal[:, 4:6], tf, dt)
    return torch.where(ok[:, None, None], out, fallback)
