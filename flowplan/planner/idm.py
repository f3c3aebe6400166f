"""The Intelligent Driver Model along a route: the classic strong baseline (nuPlan's IDM
planner, PDM's centre line + IDM) and the reactive agents of log replay.

IDM (Treiber et al. 2000): a = a_max [1 - (v / v0)^delta - (s* / s)^2], with the desired gap
s* = s0 + v T + v (v - v_lead) / (2 sqrt(a_max b)). Leaders on the route are found by
projecting agents onto its centre line; a red light is a standing leader at its stop line.

Shapes: Tf future steps (dt = 0.1 s), R route points, N agents.
"""

from __future__ import annotations

import time

import numpy as np

from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, Sample, rotate_to_ego, to_ego_frame
from flowplan.data.idm import IDM_PRESETS, IdmParams, idm_goal, route_profile
from flowplan.data.lanes import LaneIndex, Polyline
from flowplan.data.types import Scenario
from flowplan.paths.reference import constant_velocity
from flowplan.planner.planner import Goal, Plan, assemble_plan, sample_of
from flowplan.planner.state import PlanState


def route_goal(route: Polyline, scenario: Scenario, ego: int, index: LaneIndex | None = None,
               params: IdmParams = IDM_PRESETS["planner"], steps: int = 80) -> tuple[Goal, np.ndarray, np.ndarray]:
    """The closed loop's goal from a route: :func:`~flowplan.data.idm.idm_goal` as a :class:`Goal`
    (with the route), and the profile's arc lengths and speeds (steps,) from the ego's projection."""
    g = idm_goal(route, scenario, ego, index, params, steps)
    return Goal(float(g.xy[0]), float(g.xy[1]), g.heading, g.speed, route=route.xy), g.s, g.v


def safety_envelope(route: Polyline, scenario: Scenario, ego: int, index: LaneIndex | None = None,
                    steps: int = 80, params: IdmParams = IDM_PRESETS["envelope"]) -> np.ndarray:
    """(steps,) the arc length along ``route`` (from the ego's projection) a brisk IDM driver
    (:data:`IDM_PRESETS` "envelope") reaches by each step behind the route's leader and red lights,
    with the speed limit (x 1.1) and curves capping its speed: the most a plan may progress."""
    _, s_rel, _ = route_profile(route, scenario, ego, index, params, steps, limit_scale=1.1, lat_accel=3.5)
    return s_rel


class IdmPlanner:
    """Route centre line + IDM speed (the ``idm`` method): the ego's plan runs along the goal's
    ``route`` at the speeds of :func:`route_goal`; agents keep their velocity. Needs a scene
    (map, agents, signals), not a prepared sample; without a route in the goal it follows the
    lane graph from the ego's lane."""

    name = "idm"
    expert = False

    def __init__(self, features: FeatureConfig, params: IdmParams = IDM_PRESETS["planner"], name: str = "idm"):
        self.features, self.params, self.name = features, params, name

    def describe(self) -> dict:
        return {"name": self.name, "method": "idm", "steps": 0, "refine": "none",
                "idm": {k: getattr(self.params, k) for k in IdmParams.__dataclass_fields__}}

    def warm_up(self, scene=None, goal: Goal | None = None, num_samples: int = 1) -> None:
        """Nothing to pay ahead."""

    def plan(self, scene: Scenario | Sample, goal: Goal | None = None, num_samples: int = 1,
             seed: int | None = None, state: PlanState | None = None) -> Plan:
        if isinstance(scene, Sample):
            raise FlowplanError("the idm planner needs a scene (map, agents, lights), not a prepared sample")
        if num_samples < 1:
            raise FlowplanError("num_samples must be >= 1")
        state = PlanState() if state is None else state
        t0 = time.perf_counter()
        tr, cur, ego = scene.tracks, scene.current_time_index, scene.sdc_index
        index = state.caches.lanes.get(scene)
        if goal is not None and goal.route is not None and len(goal.route) >= 2:
            route = Polyline.of(goal.route)
        else:
            i = index.nearest(tr.xyz[ego, cur, :2], float(tr.heading[ego, cur]))
            if i >= 0:
                toward = None if goal is None else np.array([goal.x, goal.y])
                route = Polyline.of(index.extend(i, 200.0, toward))
            else:  # no lane here: straight ahead along the ego's heading
                h = float(tr.heading[ego, cur])
                route = Polyline.of(tr.xyz[ego, cur, :2] + np.arange(0, 201)[:, None] * [np.cos(h), np.sin(h)])
        tf = self.features.future
        g, s_rel, speed = route_goal(route, scene, ego, index, self.params, tf)
        sample = sample_of(scene, self.features, goal=g if goal is None else goal, map_cache=state.caches.map_features,
                           future=False)
        s_ego, _ = route.project(tr.xyz[ego, cur, :2])
        xy, h = route.at(s_ego + s_rel, extrapolate=True)
        origin = sample.origin
        ego_states = np.concatenate([to_ego_frame(xy, origin),
                                     rotate_to_ego(np.stack([speed * np.cos(h), speed * np.sin(h)], -1), origin[2])], -1)
        b = collate([sample.arrays()])
        agents_now = b.agents_history[:, :, -1].double()
        agents = constant_velocity(agents_now[..., :2], agents_now[..., 2:4], tf)[0].numpy()
        states = np.concatenate([ego_states[None], agents], 0)[None].repeat(num_samples, 0)
        t1 = time.perf_counter()
        timings = {"features": 0.0, "encode": 0.0, "sample": (t1 - t0) * 1e3, "qp": 0.0, "total": (t1 - t0) * 1e3}
        return assemble_plan(sample, sample.goal, states, states[:, 0, :, :2].copy(), ["not_refined"] * num_samples,
                             np.zeros(num_samples, np.int64), [np.zeros(1)] * num_samples, timings)


__all__ = ["IdmPlanner", "route_goal", "safety_envelope"]
