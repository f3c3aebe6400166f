"""Choosing one of K samples by what the planner itself predicts (``flow-adaptive-select``).

Each sample of a joint model is an ego plan *and* the futures of the predicted agents that go
with it. The selector scores every sample as the closed-loop metrics score a drive
(``docs/closed_loop.md``, PDM-Closed's use of the nuPlan score), with the sample's own predicted
agents standing in for the world:

    score = no_collision x drivable x on_route x (w_p progress + w_t ttc + w_c comfort) / sum(w)

- no_collision: 0 if the ego's box overlaps another object's within ``horizon_s`` and, where
  that contact begins, the ego moves (faster than the metrics' ``STOPPED``) and the object is
  not behind it (a hit from behind is not the ego's fault; the metrics judge a collision where
  it begins, too). The objects: the sample's predicted agents (the model predicts
  the nearest few, within 10 m now) and every object the model sees -- the predicted ones
  included, a second guess beside the network's -- at constant velocity from its state now;
- drivable: 0 if a corner of the ego's box lies more than ``margin_m`` beyond the road edges
  within ``horizon_s`` (:class:`~flowplan.data.lanes.RoadEdges`, the metrics' ruler; 1 without
  a map);
- on_route: 1 while the plan stays within ``route_m`` of the route's centre line over
  ``horizon_s``, 0.5 within twice that, else 0 (1 without a route);
- progress: the plan's distance along the route (its path length without one), over the best
  sample's;
- ttc: 0 if the ego's box, stretched ahead by its speed times ``ttc_s``, overlaps one of those
  objects within ``horizon_s`` (the ego would close on it within ``ttc_s``);
- comfort: the plan passes nuPlan's comfort bounds (:func:`~flowplan.core.comfort.comfortable`).

Ties (within 1e-6) go to the proposal whose at-fault contact comes latest -- where every
proposal scores 0 because each hits something, the one that hits last, which leaves the next
ticks the most time -- then to the one whose end is nearest the goal, the planner's choice
without a selector.

The proposals are the K samples and, for each, the same path driven slower (``slowdowns``: a
fraction of the sample's own speed, reached by braking at up to b m/s^2 from its speed now; a
fraction 0 brakes to a stop: :func:`slowed_variants`; PDM-Closed's proposals likewise vary the
speed along a few paths). The samples of one scene often agree on the speed, so without these a
conflict every sample drives into leaves nothing to choose, and without a fraction above 0 the
choice at a low speed is between the samples and standing still; the path stays the network's.

Shapes: K samples, N predicted agents, T future steps; ego frame unless noted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowplan.core.comfort import comfortable, path_headings
from flowplan.core.constants import DT, STOPPED
from flowplan.core.geometry import box_corners, boxes_overlap, heading_along
from flowplan.data.features import AgentChannel, context_constant_velocity, from_ego_frame
from flowplan.data.lanes import Polyline, RoadEdges


@dataclass(frozen=True)
class SelectConfig:
    """What the selector weighs (module docstring)."""

    samples: int = 8  # K the method plans with when the caller asks for fewer
    #: (fraction of the sample's speed, braking m/s^2) of each slowed variant of a sample (none: ())
    slowdowns: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.0, 2.0), (0.0, 4.0), (0.5, 2.0))
    horizon_s: float = 4.0
    ttc_s: float = 1.0
    margin_m: float = 0.3
    route_m: float = 1.5
    w_progress: float = 5.0
    w_ttc: float = 5.0
    w_comfort: float = 2.0


@dataclass(frozen=True)
class Scored:
    """Per-proposal terms (K', the K samples then their slowed variants), the chosen proposal
    ``best``, the sample its path is from (``selected``) and its positions ``plan`` (T, 2)."""

    score: np.ndarray
    no_collision: np.ndarray
    drivable: np.ndarray
    on_route: np.ndarray
    progress: np.ndarray
    ttc: np.ndarray
    comfort: np.ndarray
    best: int
    selected: int
    plan: np.ndarray


class SampleSelector:
    """Scores the K refined samples of one plan (:func:`score_samples`) and picks the best."""

    def __init__(self, cfg: SelectConfig = SelectConfig()):
        self.cfg = cfg

    @property
    def samples(self) -> int:
        return self.cfg.samples

    def describe(self) -> dict:
        return {"select": "cost", **{k: getattr(self.cfg, k) for k in SelectConfig.__dataclass_fields__}}

    def select(self, ego: np.ndarray, agents: np.ndarray, sample, goal_xy: np.ndarray,
               edges: RoadEdges | None, route: np.ndarray | None) -> Scored:
        """``ego`` (K, T, 2) refined plans, ``agents`` (K, N, T, 4) the predicted agents of each
        sample; ``sample`` the plan's :class:`~flowplan.data.features.Sample` (origin, sizes,
        which slots are filled); ``edges`` world frame; ``route`` (R, 2) ego frame or None."""
        proposals, source = slowed_variants(ego, self.cfg.slowdowns)
        return score_samples(proposals, agents[source], sample, goal_xy, edges, route, self.cfg, source)


def slowed_variants(ego: np.ndarray, slowdowns: tuple[tuple[float, float], ...]) -> tuple[np.ndarray, np.ndarray]:
    """(K (1 + V), T, 2) the plans ``ego`` (K, T, 2), then each along its own path with its speed
    v(t) capped at max(f v(t), v0 - b t, 0) for each (f, b) of ``slowdowns`` (v0 its first step's
    speed, t the step's time), and (K (1 + V),) the plan each proposal follows the path of."""
    k, t = ego.shape[:2]
    paths = np.concatenate([np.zeros((k, 1, 2)), ego], 1)
    ds = np.linalg.norm(np.diff(paths, axis=1), axis=-1)  # (K, T)
    arc = np.concatenate([np.zeros((k, 1)), np.cumsum(ds, 1)], 1)  # (K, T + 1), non-decreasing
    v0 = ds[:, :1] / DT
    out = [ego]
    for f, b in slowdowns:
        cap = np.maximum(f * ds, np.clip(v0 - b * np.arange(1, t + 1) * DT, 0.0, None) * DT)
        s = np.cumsum(np.minimum(ds, cap), 1)
        out.append(np.stack([np.stack([np.interp(s[i], arc[i], paths[i, :, d]) for d in (0, 1)], -1)
                             for i in range(k)]))
    return np.concatenate(out), np.tile(np.arange(k), len(slowdowns) + 1)


def _others(agents: np.ndarray, sample, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The objects the ego must not hit over ``steps`` steps: the predicted agents of each
    sample, and every context object (the predicted ones too) at constant velocity from its
    state now (the model predicts only the nearest few, within the paper's R_o, and a
    prediction can be wrong). Returns (boxes (K, M, S, 4, 2), centres (K, M, S, 2), filled (M,))."""
    k, n = agents.shape[:2]
    ctx = sample.ctx_history[:, -1].astype(np.float64)  # (C, 8) every object now; row 0 the ego
    size = ctx[:, [AgentChannel.LENGTH, AgentChannel.WIDTH]]
    h_now = np.arctan2(ctx[:, AgentChannel.SIN_H], ctx[:, AgentChannel.COS_H])
    rows = np.asarray(sample.agents_ctx_index, np.int64)[:n]
    predicted = np.asarray(sample.agents_valid, bool)[:n] & (rows >= 0)
    rest, cv = context_constant_velocity(sample, steps)  # (M',), (M', S, 4)
    xy = np.concatenate([agents[:, predicted, :steps, :2], np.broadcast_to(cv[..., :2], (k,) + cv.shape[:2] + (2,))], 1)
    v = np.concatenate([agents[:, predicted, :steps, 2:4], np.broadcast_to(cv[..., 2:], (k,) + cv.shape[:2] + (2,))], 1)
    rows_all = np.concatenate([rows[predicted], rest])
    h = heading_along(v, h_now[rows_all][None, :, None])
    length = np.broadcast_to(size[rows_all, None, 0], h.shape)
    width = np.broadcast_to(size[rows_all, None, 1], h.shape)
    filled = (size[rows_all] > 0).all(-1)
    return box_corners(xy, h, length, width), xy, filled


def _overlapping(a: np.ndarray, a_centre: np.ndarray, a_radius: np.ndarray, b: np.ndarray, b_centre: np.ndarray,
                 b_radius: np.ndarray) -> np.ndarray:
    """(K, M, S) whether box a[k, s] (K, S, 4, 2) overlaps b[k, m, s] (K, M, S, 4, 2): the
    separating-axis test only where the two boxes' circles (centres, half-diagonals) meet."""
    near = np.linalg.norm(a_centre[:, None] - b_centre, axis=-1) <= a_radius[:, None] + b_radius
    out = np.zeros(near.shape, bool)
    if near.any():
        i = np.nonzero(near)
        out[i] = boxes_overlap(a[i[0], i[2]], b[i])
    return out


def _at_fault(hit: np.ndarray, moving: np.ndarray, behind: np.ndarray) -> np.ndarray:
    """(K,) the step of a proposal's first contact (K, M, S) with some object that is its own
    doing -- the ego moves then and the object is not behind it -- or S where there is none.
    Judged where the contact begins, as the metrics judge a collision: a car that runs into the
    ego from behind has its centre past the ego's rear a few steps later, and a contact that
    began from behind stays the other's."""
    steps = hit.shape[2]
    first = np.argmax(hit, axis=2)[..., None]  # (K, M, 1) the first step of each contact
    begins = np.take_along_axis(hit, first, 2)[..., 0]
    own = np.take_along_axis(np.broadcast_to(moving, hit.shape) & ~behind, first, 2)[..., 0]
    return np.where(begins & own, first[..., 0], steps).min(1)


def score_samples(ego: np.ndarray, agents: np.ndarray, sample, goal_xy: np.ndarray, edges: RoadEdges | None,
                  route: np.ndarray | None, cfg: SelectConfig = SelectConfig(),
                  source: np.ndarray | None = None) -> Scored:
    """The selector's terms and choice (module docstring) among the proposals ``ego`` (K', T, 2)
    with their predicted agents (K', N, T, 4); ``source`` (K',) the sample each came from
    (default: each is its own)."""
    k, t = ego.shape[:2]
    steps = min(t, max(1, int(round(cfg.horizon_s / DT))))
    ego_len = float(sample.ctx_history[0, -1, AgentChannel.LENGTH]) or 4.6
    ego_wid = float(sample.ctx_history[0, -1, AgentChannel.WIDTH]) or 1.9
    paths = np.concatenate([np.zeros((k, 1, 2)), ego], 1)  # the ego now is the frame's origin
    heading0 = 0.0  # the ego frame's x axis is the ego's heading
    heads = path_headings(paths, heading0)  # (K, T)
    speed = np.linalg.norm(np.diff(paths, axis=1), axis=-1) / DT  # (K, T)
    boxes = box_corners(ego, heads, np.full((k, t), ego_len), np.full((k, t), ego_wid))  # (K, T, 4, 2)

    no_col, ttc = np.ones(k), np.ones(k)
    contact = np.full(k, steps)  # the step of each proposal's first at-fault contact (none: steps)
    ab, centres, filled = _others(agents, sample, steps)
    if filled.any():
        ab, centres = ab[:, filled], centres[:, filled]  # (K, M, S, 4, 2), (K, M, S, 2)
        radius = np.linalg.norm(ab[..., 0, :] - centres, axis=-1)  # (K, M, S) half-diagonals
        # a hit from behind, or while the ego stands, is not the ego's doing
        u = np.stack([np.cos(heads[:, :steps]), np.sin(heads[:, :steps])], -1)
        behind = ((centres - ego[:, None, :steps]) * u[:, None]).sum(-1) < -0.5 * ego_len
        moving = speed[:, None, :steps] > STOPPED
        reach = speed[:, :steps] * cfg.ttc_s  # (K, S)
        ahead = ego[:, :steps] + 0.5 * reach[..., None] * u
        stretched = box_corners(ahead, heads[:, :steps], ego_len + reach, np.full_like(reach, ego_wid))
        # the stretched box holds the ego's: the ego can only hit what it closes on
        close = _overlapping(stretched, ahead, 0.5 * np.hypot(ego_len + reach, ego_wid), ab, centres, radius)
        over = np.zeros_like(close)
        if close.any():
            i = np.nonzero(close)
            over[i] = boxes_overlap(boxes[i[0], i[2]], ab[i])
        contact = _at_fault(over, moving, behind)
        no_col = (contact >= steps).astype(np.float64)
        ttc = (_at_fault(close, moving, behind) >= steps).astype(np.float64)

    # the road edges and the route judge a path: a sample's over its first horizon_s, and a slowed
    # variant (a prefix of its sample's path) has its sample's verdict -- judged over the stretch it
    # reaches in 8 s, a slow proposal would stay clear of a problem a fast one meets further on
    base = k if source is None else int(source.max()) + 1
    source = np.arange(k) if source is None else np.asarray(source)
    if not np.array_equal(source[:base], np.arange(base)):
        raise ValueError("score_samples: the samples must come first, in order")
    drivable = np.ones(k)
    if edges is not None and not edges.empty:
        near = boxes[:base, :steps]
        corners = from_ego_frame(near.reshape(-1, 2), sample.origin).reshape(near.shape)
        reach = float(np.linalg.norm(near, axis=-1).max()) + 20.0  # every edge within 10 m of a corner
        sd = edges.near(sample.origin[None, :2], reach).signed_distance(corners)
        drivable = (1.0 - ((np.abs(sd) <= 10.0) & (sd > cfg.margin_m)).any((1, 2)))[source]

    on_route, along = np.ones(k), np.linalg.norm(np.diff(paths, axis=1), axis=-1).sum(1)
    if route is not None and len(route) >= 2:
        line = Polyline.of(route)
        _, d = line.project(ego[:base, :steps])  # (samples, S)
        s_end, _ = line.project(ego[:, -1])  # (K',)
        s0, _ = line.project(np.zeros(2))
        worst = np.abs(d).max(1)[source]
        on_route = np.where(worst <= cfg.route_m, 1.0, np.where(worst <= 2 * cfg.route_m, 0.5, 0.0))
        along = np.clip(s_end - float(s0), 0.0, None)
    best = along.max()
    progress = along / best if best > 1.0 else np.ones(k)
    comfy = comfortable(paths, heading0=heading0).astype(np.float64)

    w = cfg.w_progress + cfg.w_ttc + cfg.w_comfort
    score = no_col * drivable * on_route * (cfg.w_progress * progress + cfg.w_ttc * ttc + cfg.w_comfort * comfy) / w
    to_goal = np.linalg.norm(ego[:, -1] - np.asarray(goal_xy, np.float64)[None], axis=1)
    top = np.nonzero(score >= score.max() - 1e-6)[0]
    top = top[contact[top] == contact[top].max()]  # where every proposal hits: the latest contact
    best_i = int(top[np.argmin(to_goal[top])])
    sel = int(source[best_i])
    return Scored(score, no_col, drivable, on_route, progress, ttc, comfy, best_i, sel, ego[best_i])


__all__ = ["SampleSelector", "Scored", "SelectConfig", "score_samples", "slowed_variants"]
