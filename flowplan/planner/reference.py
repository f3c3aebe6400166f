"""Reference planners: no network, the same :class:`~flowplan.planner.planner.Planner`
interface. A learned method that loses to one of these is a defect, not a result.

- ``goal-spline``: the ego follows the cubic Hermite curve from its current state to the goal
  state (position and velocity at the last step, the paper's protocol); agents keep their
  velocity.
- ``route-spline``: the ego along its route's centre line, its arc length on the 1-D Hermite
  to the goal's projection (:func:`~flowplan.paths.reference.route_following`: the reference of
  the route-following trajectory space); agents keep their velocity.
- ``constant-velocity``: the ego and every agent keep their current velocity (the goal is unused).

Both are deterministic: all K samples are the same curve; NFE 0.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, Sample
from flowplan.data.types import Scenario
from flowplan.paths.reference import constant_velocity, reference_futures
from flowplan.planner.planner import Goal, Plan, assemble_plan, goal_vector, sample_of
from flowplan.planner.state import PlanState

KINDS = ("goal-spline", "route-spline", "constant-velocity")


class ReferencePlanner:
    """Plans with a closed-form reference (see the module docstring); ``features`` fixes how
    agents are chosen and framed (the 5 nearest within 10 m, as for the learned methods)."""

    expert = False

    def __init__(self, kind: str, features: FeatureConfig, name: str | None = None):
        if kind not in KINDS:
            raise FlowplanError(f"reference planner {kind!r}: one of {', '.join(KINDS)}")
        self.kind, self.features, self.name = kind, features, name or kind

    def describe(self) -> dict:
        return {"name": self.name, "method": self.kind, "steps": 0, "refine": "none"}

    def warm_up(self, scene=None, goal: Goal | None = None, num_samples: int = 1) -> None:
        """Nothing to pay ahead."""

    def plan(self, scene: Scenario | Sample, goal: Goal | None = None, num_samples: int = 1,
             seed: int | None = None, state: PlanState | None = None) -> Plan:
        if num_samples < 1:
            raise FlowplanError("num_samples must be >= 1")
        t0 = time.perf_counter()
        cache = None if state is None else state.caches.map_features
        lanes = None if state is None or goal is None or goal.route is not None else state.caches.lanes.get(scene)
        sample = scene if isinstance(scene, Sample) else sample_of(scene, self.features, goal=goal,
                                                                    map_cache=cache, future=False, lanes=lanes)
        g = sample.goal if goal is None else goal_vector(sample, goal)
        b = collate([sample.arrays()])
        t1 = time.perf_counter()
        tf = self.features.future
        ego_now, agents_now = b.ego_history[:, -1].double(), b.agents_history[:, :, -1].double()
        goal_t = torch.from_numpy(np.asarray(g, np.float64))[None]
        if self.kind == "goal-spline":
            fut = reference_futures(ego_now, goal_t, agents_now, tf)
        elif self.kind == "route-spline":
            fut = reference_futures(ego_now, goal_t, agents_now, tf, route=(b.route.double(), b.route_valid))
        else:
            fut = torch.cat([constant_velocity(ego_now[:, None, :2], ego_now[:, None, 2:4], tf),
                             constant_velocity(agents_now[..., :2], agents_now[..., 2:4], tf)], 1)
        states = fut.expand(num_samples, -1, -1, -1).numpy().copy()
        t2 = time.perf_counter()
        timings = {"features": (t1 - t0) * 1e3, "encode": 0.0, "sample": (t2 - t1) * 1e3, "qp": 0.0,
                   "total": (time.perf_counter() - t0) * 1e3}
        return assemble_plan(sample, g, states, states[:, 0, :, :2].copy(), ["not_refined"] * num_samples,
                             np.zeros(num_samples, np.int64), [np.zeros(1)] * num_samples, timings)


class LogPlanner:
    """The ``log`` method: the expert drives (log replay: the logged ego; SUMO: SUMO's own driver
    model in the ego's seat). The simulator moves the ego itself (``expert = True``), so it has no
    plan of its own to give outside the closed loop."""

    expert = True

    def __init__(self, name: str = "log"):
        self.name = name

    def describe(self) -> dict:
        return {"name": self.name, "method": "log", "steps": 0, "refine": "none"}

    def warm_up(self, scene=None, goal: Goal | None = None, num_samples: int = 1) -> None:
        """Nothing to pay ahead."""

    def plan(self, scene, goal=None, num_samples: int = 1, seed: int | None = None,
             state: PlanState | None = None) -> Plan:
        raise FlowplanError("the log method is the simulator's expert: it drives only in the closed loop "
                            "(flowplan drive)")
