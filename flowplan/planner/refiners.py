"""What a method does to its ego samples after generation: the refinement QP (the
flow methods, paper section IV-C), capped gradient guidance (consistency-guided),
the route corridor, or nothing. One call per plan on all K samples, in the ego frame (the ego
sits at the origin facing +x), with one signature: ``refine(ego_xy, ctx) -> Refined``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from flowplan.core.constants import DT
from flowplan.core.geometry import heading_along
from flowplan.data.features import AgentChannel, Sample, State, context_constant_velocity
from flowplan.data.lanes import Polyline
from flowplan.data.types import Scenario
from flowplan.planner.state import PlanCaches
from flowplan.refine import QPConfig, QPRefiner
from flowplan.refine.qp import Obstacles, discs_of_boxes
from flowplan.refine.guidance import GuidanceConfig, guide


@dataclass(frozen=True)
class RefineContext:
    """What a refinement reads besides the samples. Ego frame: ``goal`` (2,), ``velocity`` (2,)
    the ego's velocity now (None: the plans' own), ``route`` (R, 2) the route's centre line
    (None: none). ``carried``: per sample the QP working set the drive's plan of ``steps`` steps
    ago ended with (empty: none), which the QP adds to its first one. ``scene`` (the observed scenario, None for a prepared sample), ``route_world`` (R, 2)
    and ``caches``: for refinements that read the scene (the guarded corridor's envelope).
    ``obstacles``: per sample the other road users of its own joint prediction
    (:func:`predicted_obstacles`; empty: none), which a QP with clearance rows keeps behind."""

    goal: np.ndarray
    velocity: np.ndarray | None = None
    route: np.ndarray | None = None
    carried: tuple = ()
    steps: int = 0
    scene: Scenario | None = None
    route_world: np.ndarray | None = None
    caches: PlanCaches | None = None
    obstacles: tuple = ()


#: seconds for which the context agents beyond the predicted slots are obstacles, at their
#: constant velocity (:func:`predicted_obstacles`)
CONTEXT_HORIZON = 3.0


def predicted_obstacles(agents: np.ndarray, sample: Sample) -> tuple[Obstacles, ...]:
    """Per sample the :class:`~flowplan.refine.qp.Obstacles` of the road users it observes, ego
    frame: the agents it predicts where ``agents`` (K, N_o, Tf, 4) -- that sample's predicted
    :class:`State` of the agent slots, the N_o nearest within R_o (the paper's) -- puts them, for
    the whole horizon; every other context agent at its constant velocity (the agents' reference)
    for the first CONTEXT_HORIZON s. Each is a box of its observed length and width heading along
    its velocity (:func:`~flowplan.core.geometry.heading_along`); empty slots are not obstacles.
    The short horizon is where constant velocity is good enough and where the slots' R_o leaves a
    blind spot: at 15 m/s R_o = 10 m is 0.7 s. (Context agents at constant velocity over the
    whole 8 s stopped open-loop plans that the expert drove, minFDE at K = 1 2.39 m against 0.48
    on the demo's 100 scenes; docs/closed_loop.md.)"""
    ctx = sample.ctx_history[:, -1].astype(np.float64)  # (C, 8) the last history step
    slot_ctx = np.asarray(sample.agents_ctx_index, np.int64)
    ok = sample.agents_valid.astype(bool) & (slot_ctx >= 0)
    tf = agents.shape[2]
    rest, cv = context_constant_velocity(sample, tf)  # (R,), (R, Tf, 4)
    others = ~np.isin(rest, slot_ctx[ok])
    rest, cv = rest[others], cv[others]
    rows = np.concatenate([np.maximum(slot_ctx, 0), rest])
    still = np.arctan2(ctx[rows, AgentChannel.SIN_H], ctx[rows, AgentChannel.COS_H])
    soon = np.arange(tf) < round(CONTEXT_HORIZON / DT)
    valid = np.concatenate([np.broadcast_to(ok[:, None], (len(ok), tf)),
                            np.broadcast_to(soon[None], (len(rest), tf))])
    ego = sample.ctx_history[0, -1]
    ego_size = (float(ego[AgentChannel.LENGTH]), float(ego[AgentChannel.WIDTH]))
    out = []
    for states in np.asarray(agents, np.float64):
        states = np.concatenate([states, cv])
        heading = heading_along(states[..., [State.VX, State.VY]], still[:, None])
        out.append(discs_of_boxes(states[..., :2], heading, ctx[rows, AgentChannel.LENGTH], ctx[rows, AgentChannel.WIDTH],
                                  valid, ego_size))
    return tuple(out)


class Refined(NamedTuple):
    """positions (K, Tf, 2) refined ego samples; status per sample; rows per sample the QP
    working set its refinement ended with (None: none), empty without a QP -- what the next
    tick of a drive carries (:class:`~flowplan.planner.state.PlanState`); solves: the QP's
    interior-point solves."""

    positions: np.ndarray
    status: list[str]
    rows: tuple = ()
    solves: int = 0


class NoRefinement:
    #: whether :meth:`refine` reads ``ctx.obstacles`` (the planner builds them only then)
    reads_obstacles = False

    def describe(self) -> str:
        return "none"

    def config(self) -> dict:
        return {}

    def warm_up(self) -> None:
        """Pay first-call costs now (numba's compile or cache load), not inside a drive's first tick."""

    def refine(self, ego_xy: np.ndarray, ctx: RefineContext) -> Refined:
        return Refined(ego_xy.copy(), ["not_refined"] * len(ego_xy))


class QPRefinement:
    """The QP of :mod:`flowplan.refine.qp` on each sample (set up once per horizon); sample i's
    first working set also holds ``ctx.carried[i]`` (the rows the last tick's sample i ended
    with), moved on by ``ctx.steps`` (:meth:`~flowplan.refine.qp.QPRefiner.shift_rows`), which
    changes the solver's rounds, not the answer."""

    def __init__(self, cfg: QPConfig = QPConfig(), horizon: int = 80):
        self.cfg = cfg
        self.refiner = QPRefiner(cfg, horizon)
        self.reads_obstacles = cfg.clearance is not None

    def describe(self) -> str:
        return "qp" if self.cfg.clearance is None else f"qp, clear of the predicted agents by {self.cfg.clearance:g} m"

    def config(self) -> dict:
        return asdict(self.cfg)

    def warm_up(self) -> None:
        self.refiner.warm_up()

    def refine(self, ego_xy: np.ndarray, ctx: RefineContext) -> Refined:
        out, status, rows, solves = ego_xy.copy(), [], [], 0
        for i in range(len(ego_xy)):
            last = ctx.carried[i] if i < len(ctx.carried) else None
            hint = None if last is None else self.refiner.shift_rows(last, ctx.steps)
            obstacles = ctx.obstacles[i] if i < len(ctx.obstacles) else None
            r = self.refiner.refine(ego_xy[i], np.zeros(2), goal=ctx.goal, heading=0.0, velocity=ctx.velocity,
                                    rows_hint=hint, obstacles=obstacles)
            out[i] = r.positions
            status.append(r.status)
            rows.append(r.rows)
            solves += r.solves
        return Refined(out, status, tuple(rows), solves)


class GuidanceRefinement:
    """Covariant gradient steps on the constraint cost (:func:`flowplan.refine.guidance.guide`)."""

    reads_obstacles = False

    def __init__(self, cfg: GuidanceConfig = GuidanceConfig()):
        self.cfg = cfg

    def describe(self) -> str:
        return f"guidance (covariant, {self.cfg.max_iters} iterations)"

    def config(self) -> dict:
        return asdict(self.cfg)

    def warm_up(self) -> None:
        pass

    def refine(self, ego_xy: np.ndarray, ctx: RefineContext) -> Refined:
        out, status = ego_xy.copy(), []
        for i in range(len(ego_xy)):
            out[i], iters, _ = guide(ego_xy[i], np.zeros(2), ctx.goal, self.cfg)
            status.append(f"guided: {iters} iterations")
        return Refined(out, status)


#: (route, scene, ego track, lane index, steps) -> (steps,) the most distance along the route by
#: each step (:func:`flowplan.planner.idm.safety_envelope`)
Envelope = Callable[..., np.ndarray]


class RouteRefinement:
    """The sample's speed profile along the route's centre line, then ``inner``: each plan point
    k moves to the route point as far along the route as the plan has travelled by step k, plus
    the plan's own lateral offset from the route clipped to +-``half_width``. The network keeps
    the longitudinal decisions (when to yield, stop, go) and the lane geometry comes from the
    map. With an ``envelope`` function (the guarded variant) the distance is also capped by a
    safety envelope behind the route's leader and red lights, computed here from the scene.
    Without a route it is ``inner`` alone."""

    def __init__(self, inner, half_width: float = 0.25, envelope: Envelope | None = None):
        self.inner, self.half_width, self.envelope = inner, half_width, envelope
        self.reads_obstacles = inner.reads_obstacles

    def describe(self) -> str:
        g = ", capped by the safety envelope" if self.envelope is not None else ""
        return f"route corridor (+-{self.half_width:g} m){g}, then {self.inner.describe()}"

    def config(self) -> dict:
        return {"half_width": self.half_width, "guard": self.envelope is not None, **self.inner.config()}

    def warm_up(self) -> None:
        self.inner.warm_up()

    def cap(self, ctx: RefineContext, steps: int) -> np.ndarray | None:
        """(steps,) the envelope of the scene in ``ctx``, or None (no envelope, scene or route)."""
        if self.envelope is None or ctx.scene is None or ctx.route_world is None or len(ctx.route_world) < 2:
            return None
        lanes = (ctx.caches or PlanCaches()).lanes.get(ctx.scene)
        return self.envelope(Polyline.of(ctx.route_world), ctx.scene, ctx.scene.sdc_index, lanes, steps)

    def refine(self, ego_xy: np.ndarray, ctx: RefineContext) -> Refined:
        route = ctx.route
        if route is None or len(route) < 2:
            return self.inner.refine(ego_xy, ctx)
        line = Polyline.of(route)
        s0, _ = line.project(np.zeros(2))
        envelope = self.cap(ctx, ego_xy.shape[1])
        out = ego_xy.copy()
        for i in range(len(ego_xy)):
            path = np.concatenate([np.zeros((1, 2)), ego_xy[i]])
            travelled = np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))
            if envelope is not None and len(envelope) == len(travelled):
                travelled = np.minimum(travelled, envelope)
            _, d = line.project(ego_xy[i])
            xy, h = line.at(s0 + travelled, extrapolate=True)
            off = np.clip(d, -self.half_width, self.half_width)
            out[i] = xy + off[:, None] * np.stack([-np.sin(h), np.cos(h)], -1)
        return self.inner.refine(out, ctx)
