"""What a method does to its ego samples after generation: the refinement QP (the
flow methods, paper section IV-C), capped gradient guidance (consistency-guided),
or nothing. One call per plan on all K samples, in the ego frame (the ego sits at
the origin facing +x)."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from flowplan.data.lanes import Polyline
from flowplan.refine import QPConfig, QPRefiner
from flowplan.refine.guidance import GuidanceConfig, guide


class NoRefinement:
    def describe(self) -> str:
        return "none"

    def refine(self, ego_xy: np.ndarray, goal_xy: np.ndarray, velocity: np.ndarray | None = None):
        """(refined (K, Tf, 2), status per sample) of ego samples (K, Tf, 2), the goal (2,) and the
        ego's velocity now (2,), all in the ego frame."""
        return ego_xy.copy(), ["not_refined"] * len(ego_xy)


class QPRefinement:
    """The QP of :mod:`flowplan.refine.qp` on each sample (set up once per horizon)."""

    def __init__(self, cfg: QPConfig = QPConfig(), horizon: int = 80):
        self.cfg = cfg
        self.refiner = QPRefiner(cfg, horizon)
        self._rows: list[np.ndarray | None] = []  # per sample: the working set the last call ended with
        self._steps: int | None = None

    def describe(self) -> str:
        return "qp"

    def config(self) -> dict:
        return asdict(self.cfg)

    def carry_rows(self, steps: int | None) -> None:
        """For the next call only: it continues the last one ``steps`` steps later on the same
        drive (an online planner's tick; None: it does not), so each sample's first working set
        also gets the rows the last call's same sample ended with, moved on by ``steps``
        (:meth:`~flowplan.refine.qp.QPRefiner.shift_rows`). The answers do not change; the
        working set's rounds do (docs/planner.md)."""
        self._steps = steps

    def refine(self, ego_xy, goal_xy, velocity=None):
        steps, self._steps = self._steps, None
        last = self._rows if steps is not None else []
        out, status, self._rows = ego_xy.copy(), [], []
        for i in range(len(ego_xy)):
            hint = self.refiner.shift_rows(last[i], steps) if i < len(last) and last[i] is not None else None
            r = self.refiner.refine(ego_xy[i], np.zeros(2), goal=goal_xy, heading=0.0, velocity=velocity,
                                    rows_hint=hint)
            self._rows.append(r.rows)
            out[i] = r.positions
            status.append(r.status)
        return out, status


class GuidanceRefinement:
    """Covariant gradient steps on the constraint cost (:func:`flowplan.refine.guidance.guide`)."""

    def __init__(self, cfg: GuidanceConfig = GuidanceConfig()):
        self.cfg = cfg

    def describe(self) -> str:
        return f"guidance ({self.cfg.optimizer}, {self.cfg.max_iters} iterations)"

    def refine(self, ego_xy, goal_xy, velocity=None):
        out, status = ego_xy.copy(), []
        for i in range(len(ego_xy)):
            out[i], iters, _ = guide(ego_xy[i], np.zeros(2), goal_xy, self.cfg)
            status.append(f"guided: {iters} iterations")
        return out, status


class RouteRefinement:
    """The sample's speed profile along the route's centre line, then ``inner`` (the QP): each
    plan point k moves to the route point as far along the route as the plan has travelled by
    step k, plus the plan's own lateral offset from the route clipped to +-``half_width``. The
    network keeps the longitudinal decisions (when to yield, stop, go) and the lane geometry
    comes from the map: the closed loop's answer to goal-conditioned plans that cut corners
    (the network never sees the route). Without a route it is ``inner`` alone."""

    uses_route = True

    def __init__(self, inner, half_width: float = 0.25, guard: bool = False):
        self.inner, self.half_width, self.guard = inner, half_width, guard

    def describe(self) -> str:
        g = ", capped by the safety envelope" if self.guard else ""
        return f"route corridor (+-{self.half_width:g} m){g}, then {self.inner.describe()}"

    def config(self) -> dict:
        return {"half_width": self.half_width, "guard": self.guard,
                **(self.inner.config() if hasattr(self.inner, "config") else {})}

    def carry_rows(self, steps: int | None) -> None:
        """``inner``'s :meth:`QPRefinement.carry_rows`, where it has one."""
        if hasattr(self.inner, "carry_rows"):
            self.inner.carry_rows(steps)

    def refine(self, ego_xy, goal_xy, velocity=None, route: np.ndarray | None = None,
               envelope: np.ndarray | None = None):
        """``envelope`` (Tf,): with ``guard``, the most distance along the route by each step."""
        if route is None or len(route) < 2:
            return self.inner.refine(ego_xy, goal_xy, velocity)
        line = Polyline.of(route)
        s0, _ = line.project(np.zeros(2))
        out = ego_xy.copy()
        for i in range(len(ego_xy)):
            path = np.concatenate([np.zeros((1, 2)), ego_xy[i]])
            travelled = np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))
            if self.guard and envelope is not None and len(envelope) == len(travelled):
                travelled = np.minimum(travelled, envelope)
            _, d = line.project(ego_xy[i])
            xy, h = line.at(s0 + travelled, extrapolate=True)
            off = np.clip(d, -self.half_width, self.half_width)
            out[i] = xy + off[:, None] * np.stack([-np.sin(h), np.cos(h)], -1)
        g = goal_xy
        return self.inner.refine(out, g, velocity)
