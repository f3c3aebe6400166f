"""Planning tick after tick (closed loop, deployment): :class:`OnlinePlanner` keeps what does
not change between consecutive calls on the same drive and times every tick.

What is kept, and why it is safe:

- the map's ego-independent features (every polyline concatenated, split at gaps, cut into
  chunks: :class:`~flowplan.data.features.StaticMap`), per map object -- a drive observes one
  map at every tick; only the ego-frame transform and the nearest-chunk choice run per tick.
  The features are bit for bit those of a cold call.
- the network graphs of a graph backend (``torch-graph``: traced once per input shape) and the
  QP's fixed sparsity pattern and solver set-up -- these live in the wrapped planner for its
  lifetime.
- the QP's working set (``carry_qp_rows``, on by default): each tick's first working set also
  holds the rows the last tick's plan ended with, moved on by the steps between the ticks
  (:meth:`~flowplan.refine.qp.QPRefiner.shift_rows`). The working set still ends only when no
  row is violated, so the answer is the same QP optimum -- equal to a cold call's to the
  solver's tolerance (~1e-6 m), not bit for bit; it halved the solves of the paper preset's
  online ticks (docs/planner.md). ``carry_qp_rows=False``: bit for bit a cold call's plans.

Not kept: the scene encoding. The encoder sees the map in the ego frame, which moves every
tick, so its map tokens change with the ego's pose; caching them would change the plan.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flowplan.core.constants import DT, FUTURE
from flowplan.data.features import MapCache
from flowplan.data.types import Scenario
from flowplan.planner.planner import Goal, Plan
from flowplan.planner.state import PlanCaches, PlanState

#: the stages of a tick, as :attr:`Plan.timings_ms` names them
TICK_STAGES = ("features", "encode", "sample", "qp", "total")


class OnlinePlanner:
    """A :class:`~flowplan.planner.planner.Planner` for a sequence of ticks: the object a drive
    keeps. Each tick it hands the wrapped planner a :class:`~flowplan.planner.state.PlanState`
    -- the drive's caches and, when the tick continues the last one (the same scene and ego,
    1 to Tf / 2 steps later), the last plan -- and keeps the plan it gets back. ``plan`` returns
    what the wrapped planner's ``plan`` returns for the same call (to the QP solver's tolerance
    with ``carry_qp_rows``, bit for bit without); ``ticks`` records each call's stage timings
    (ms) for :meth:`latency`."""

    def __init__(self, planner, cache_size: int = 4, carry_qp_rows: bool = True):
        self.planner = planner
        self._base = PlanState(carry_qp_rows=carry_qp_rows, caches=PlanCaches(MapCache(cache_size)))
        self.ticks: list[dict[str, float]] = []
        self._last: tuple[str, int, float, Plan] | None = None  # scenario id, ego track, time (s), plan

    @staticmethod
    def of(planner) -> "OnlinePlanner":
        """``planner`` itself if already online, else wrapped."""
        return planner if isinstance(planner, OnlinePlanner) else OnlinePlanner(planner)

    @property
    def name(self) -> str:
        return self.planner.name

    @property
    def expert(self) -> bool:
        """Whether the wrapped method is the simulator's expert (the ``log`` method)."""
        return self.planner.expert

    @property
    def caches(self) -> PlanCaches:
        return self._base.caches

    def state_for(self, scene) -> PlanState:
        """The :class:`~flowplan.planner.state.PlanState` a plan of ``scene`` takes now."""
        if not isinstance(scene, Scenario) or not len(scene.timestamps) or self._last is None:
            return self._base
        sid, ego, then, plan = self._last
        steps = round((float(scene.timestamps[scene.current_time_index]) - then) / DT)
        if sid != scene.scenario_id or ego != int(scene.sdc_index) or not 1 <= steps <= FUTURE // 2:
            return self._base
        return replace(self._base, previous=plan, steps=steps)

    def plan(self, scene, goal: Goal | None = None, num_samples: int = 1, seed: int | None = None) -> Plan:
        plan = self.planner.plan(scene, goal=goal, num_samples=num_samples, seed=seed, state=self.state_for(scene))
        if isinstance(scene, Scenario) and len(scene.timestamps):
            self._last = (scene.scenario_id, int(scene.sdc_index), float(scene.timestamps[scene.current_time_index]),
                          plan)
        self.ticks.append(dict(plan.timings_ms))
        return plan

    def describe(self) -> dict:
        return self.planner.describe()

    def warm_up(self, scene, goal: Goal | None = None, num_samples: int = 1) -> None:
        """The wrapped planner's one-time costs before the first timed tick (nothing recorded;
        the plans that follow are the same either way)."""
        self.planner.warm_up(scene, goal, num_samples)

    def latency(self, skip: int = 0) -> dict[str, dict[str, float]]:
        """Per stage: p50 / p90 / p99 / mean / max (ms) over the recorded ticks after the first
        ``skip`` (warm-up: a graph backend traces on its first calls)."""
        ticks = self.ticks[skip:]
        out = {}
        for stage in TICK_STAGES:
            xs = np.array([t[stage] for t in ticks if stage in t], np.float64)
            if len(xs):
                out[stage] = {"p50": float(np.percentile(xs, 50)), "p90": float(np.percentile(xs, 90)),
                              "p99": float(np.percentile(xs, 99)), "mean": float(xs.mean()),
                              "max": float(xs.max()), "n": int(len(xs))}
        return out


__all__ = ["OnlinePlanner", "TICK_STAGES"]
