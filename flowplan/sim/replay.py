"""WOMD log replay (closed_loop.md, "Loop"): the ego starts at the current step (index 10)
and is driven for 80 steps; the other objects either replay their log (``agents="log"``,
non-reactive; an object without a valid log state at a step is absent there) or follow
their own logged paths with IDM (``agents="idm"``, reactive: vehicles and cyclists valid at
the start that move in the log; pedestrians, parked objects and objects overlapping another
at the start stay on their log, as in nuPlan and Waymax).

Works on any WOMD scenario: generated, the shared real files, a user's. A scene that cannot
be driven raises :class:`NotDrivable` with a short reason the caller counts.
"""

from __future__ import annotations

from dataclasses import dataclass

from functools import cached_property

import numpy as np

from flowplan.core.constants import CURRENT_INDEX, DT, FUTURE
from flowplan.core.errors import FlowplanError
from flowplan.core.geometry import box_corners, boxes_overlap
from flowplan.data.lanes import LaneIndex, Polyline, RoadEdges, route_along
from flowplan.data.types import ObjectType, Scenario
from flowplan.data.idm import IDM_PRESETS, IdmParams, idm_accel
from flowplan.planner.idm import route_goal
from flowplan.planner.planner import Goal
from flowplan.sim.vehicle import EgoState, from_track
from flowplan.sim.world import World

AGENT_MODES = ("log", "idm")
GOAL_MODES = ("log", "route")


class NotDrivable(FlowplanError):
    """A scene the closed loop cannot drive; ``reason`` is a short key for the skip counts."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}{': ' + detail if detail else ''}")
        self.reason = reason


@dataclass
class _Reactive:
    """An IDM agent on its logged path: row in the world, path, arc position, speed, desired speed."""

    row: int
    path: Polyline
    s: float
    v: float
    v0: float


class ReplaySim:
    """Log replay of one scenario. ``goal="log"``: the goal is the logged ego pose 8 s ahead (the
    paper's; past the log's end it moves on along the route at the logged final speed);
    ``goal="route"``: where an IDM driver on the expert's lane route would be in 8 s."""

    kind = "replay"

    def __init__(self, scenario: Scenario, *, agents: str = "log", goal: str = "log", ticks: int = FUTURE,
                 start: int = CURRENT_INDEX, idm: IdmParams = IDM_PRESETS["waymax"]):
        if agents not in AGENT_MODES:
            raise FlowplanError(f"agents {agents!r}: one of {', '.join(AGENT_MODES)}")
        if goal not in GOAL_MODES:
            raise FlowplanError(f"goal {goal!r}: one of {', '.join(GOAL_MODES)}")
        self.scenario, self.agents_mode, self.goal_mode, self.idm = scenario, agents, goal, idm
        tr = scenario.tracks
        ego = scenario.sdc_index
        self.t0 = start
        if not (0 <= ego < tr.num_agents) or tr.object_type[ego] != ObjectType.VEHICLE:
            raise NotDrivable("no_valid_sdc", "the SDC is not a vehicle")
        if start >= scenario.num_steps - 1 or not tr.valid[ego, start]:
            raise NotDrivable("no_valid_sdc", f"the SDC is not valid at step {start}")
        self.ticks = min(ticks, scenario.num_steps - 1 - start)
        self.world = World.of_scenario(scenario)
        self.ego = ego
        self.t = start
        self.lanes = LaneIndex(scenario.map)
        if self.lanes.empty:
            raise NotDrivable("no_lanes", "the map has no lanes")
        ok = tr.valid[ego, start:]
        steps = start + np.nonzero(ok)[0]
        self.expert_xy = tr.xyz[ego, :, :2].copy()
        self.expert_valid = tr.valid[ego].copy()
        route = route_along(self.lanes, tr.xyz[ego, steps, :2], tr.heading[ego, steps])
        if route is None or route.length < 1.0:
            raise NotDrivable("no_lane_near_ego", "no heading-aligned lane within 4 m of the SDC")
        self.route = route
        self.ego_size = tr.size[ego, start].astype(np.float64).copy()
        self._last_log = int(steps[-1])
        self._reactive: list[_Reactive] = self._reactive_agents() if agents == "idm" else []
        # the ego's logged future is the expert's, not the world's: the sim writes the ego from now on
        self.world.valid[ego, start + 1:] = False

    @cached_property
    def edges(self) -> RoadEdges:
        """The map's road edges (the metrics' ruler), built when the rollout asks: a scene probed
        for drivability only never pays for them."""
        return RoadEdges.of(self.world.map, self.lanes)

    def describe(self) -> dict:
        return {"sim": self.kind, "agents": self.agents_mode, "goal": self.goal_mode, "ticks": self.ticks,
                "start": self.t0, "reactive_agents": len(self._reactive)}

    # ------------------------------------------------------------------ agents
    def _reactive_agents(self) -> list[_Reactive]:
        tr, t0 = self.scenario.tracks, self.t0
        cand = []
        for i in range(tr.num_agents):
            if i == self.ego or not tr.valid[i, t0] or tr.object_type[i] not in (ObjectType.VEHICLE, ObjectType.CYCLIST):
                continue
            speed = np.hypot(tr.velocity[i, tr.valid[i], 0], tr.velocity[i, tr.valid[i], 1])
            if speed.max(initial=0.0) < 0.5:
                continue  # parked: stays on its log
            cand.append(i)
        if not cand:
            return []
        boxes = box_corners(tr.xyz[cand, t0, :2], tr.heading[cand, t0], tr.size[cand, t0, 0], tr.size[cand, t0, 1])
        n = len(cand)
        over = boxes_overlap(np.broadcast_to(boxes[:, None], (n, n, 4, 2)), np.broadcast_to(boxes[None], (n, n, 4, 2)))
        np.fill_diagonal(over, False)
        out = []
        for j, i in enumerate(cand):
            if over[j].any():
                continue  # articulated / overlapping at the start: log (Waymax)
            steps = np.nonzero(tr.valid[i, t0:])[0] + t0
            xy = tr.xyz[i, steps, :2]
            h_end = float(tr.heading[i, steps[-1]])
            ext = xy[-1] + np.arange(1, 51)[:, None] * np.array([np.cos(h_end), np.sin(h_end)])
            path = Polyline.of(np.concatenate([xy, ext]), spacing=0.5)
            v = float(np.hypot(*tr.velocity[i, t0].astype(np.float64)))
            v_top = float(np.hypot(tr.velocity[i, steps, 0], tr.velocity[i, steps, 1]).max())
            out.append(_Reactive(i, path, 0.0, v, max(v_top + 1.0, 3.0)))
        return out

    def _step_reactive(self, t: int) -> None:
        """Move the IDM agents from step ``t`` to ``t + 1`` (leaders seen at step ``t``)."""
        w = self.world
        n = w.num_agents
        here = w.valid[:n, t].copy()
        xy = w.xyz[:n, t, :2]
        vel = w.velocity[:n, t].astype(np.float64)
        width = w.size[:n, t, 1].astype(np.float64)
        length = w.size[:n, t, 0].astype(np.float64)
        for r in self._reactive:
            me = r.row
            others = np.nonzero(here & (np.arange(n) != me) & (np.linalg.norm(xy - xy[me], axis=1) < 60.0))[0]
            gap, v_lead = np.inf, 0.0
            if len(others):
                s, d = r.path.project(xy[others])
                ahead = (s > r.s) & (np.abs(d) < 0.5 * (width[others] + width[me]) + 0.3)
                if ahead.any():
                    j = np.nonzero(ahead)[0][np.argmin(s[ahead])]
                    o = others[j]
                    gap = float(s[j] - r.s - 0.5 * (length[o] + length[me]))
                    _, h = r.path.at(np.array(s[j]))
                    v_lead = max(0.0, float(vel[o, 0] * np.cos(h) + vel[o, 1] * np.sin(h)))
            a = float(idm_accel(r.v, gap, v_lead, self.idm, r.v0))
            nv = max(0.0, r.v + a * DT)
            r.s = min(r.s + 0.5 * (r.v + nv) * DT, r.path.length)
            r.v = nv if r.s < r.path.length else 0.0
            p, h = r.path.at(np.array(r.s))
            w.set(me, t + 1, p, float(h), r.v * np.array([np.cos(h), np.sin(h)]), w.size[me, t])

    # ------------------------------------------------------------------- loop
    def ego_state(self) -> EgoState:
        w, t = self.world, self.t
        return from_track(w.xyz[self.ego, t, :2], float(w.heading[self.ego, t]), w.velocity[self.ego, t])

    def goal(self, obs=None) -> Goal:
        """The goal the planner is given at the current step (see the class docstring), with the
        route. ``obs``: the scene observed now, if the caller has it (default: observed here)."""
        t, tf = self.t, FUTURE
        if self.goal_mode == "route":
            g, _, _ = route_goal(self.route, self.world.observe(self.t) if obs is None else obs, self.ego, self.lanes)
            return g
        tr = self.scenario.tracks
        if t + tf <= self._last_log and tr.valid[self.ego, t + tf]:
            k = t + tf
            v = float(np.hypot(*tr.velocity[self.ego, k].astype(np.float64)))
            return Goal(float(tr.xyz[self.ego, k, 0]), float(tr.xyz[self.ego, k, 1]), float(tr.heading[self.ego, k]),
                        v, route=self.route.xy)
        k = self._last_log
        v_end = float(np.hypot(*tr.velocity[self.ego, k].astype(np.float64)))
        end = tr.xyz[self.ego, k, :2].astype(np.float64)
        ahead = v_end * (t + tf - k) * DT
        s_end, _ = self.route.project(end)
        on_route, _ = self.route.at(np.asarray(s_end), extrapolate=True)
        if np.hypot(*(end - on_route)) > 1.0:
            # the log runs on past the route's end (a map cropped around the scene ends before the
            # drive does): projecting would pull the goal back to where the lanes stop, behind the
            # log's end; continue straight from the logged end pose instead
            h = float(tr.heading[self.ego, k])
            return Goal(float(end[0] + ahead * np.cos(h)), float(end[1] + ahead * np.sin(h)), h, v_end,
                        route=self.route.xy)
        xy, h = self.route.at(np.array(s_end + ahead), extrapolate=True)
        return Goal(float(xy[0]), float(xy[1]), float(h), v_end, route=self.route.xy)

    def advance(self, ego: EgoState | None) -> None:
        """Step the world from ``t`` to ``t + 1``: the ego to ``ego`` (None: replay the expert's
        logged state), the reactive agents by IDM; logged agents are already there."""
        t, w = self.t, self.world
        if t + 1 >= w.num_steps:
            raise FlowplanError("log replay: the scenario has no more steps")
        if self._reactive:
            self._step_reactive(t)
        if ego is None:
            tr = self.scenario.tracks
            if tr.valid[self.ego, t + 1]:
                w.set(self.ego, t + 1, tr.xyz[self.ego, t + 1, :2], float(tr.heading[self.ego, t + 1]),
                      tr.velocity[self.ego, t + 1], tr.size[self.ego, t + 1])
            else:  # the log ends: the expert stands where it was last seen
                w.set(self.ego, t + 1, w.xyz[self.ego, t, :2], float(w.heading[self.ego, t]), np.zeros(2),
                      w.size[self.ego, t])
        else:
            w.set(self.ego, t + 1, ego.xy, ego.heading, ego.velocity, self.ego_size)
        self.t = t + 1

    def close(self) -> None:
        pass


__all__ = ["AGENT_MODES", "GOAL_MODES", "NotDrivable", "ReplaySim"]
