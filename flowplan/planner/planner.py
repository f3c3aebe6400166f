"""The planner interface and the generative planner behind every method: scene ->
encoder (once) -> K samples of the joint future (ego plan + N_o agent
predictions) -> refinement of the ego plans -> world frame (paper Fig. 2,
docs/design.md section 4). What a plan carries from the plan before it on the same drive comes
in as data (:class:`~flowplan.planner.state.PlanState`); a planner keeps none of it.

Shapes: K samples, N_o predicted agents, Tf future steps (dt = 0.1 s).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.data.features import (FeatureConfig, GoalChannel, MapCache, Sample, SkipCounter, State,
                                    from_ego_frame, make_sample, to_ego_frame)
from flowplan.data.lanes import LaneIndex
from flowplan.data.types import Scenario
from flowplan.model.inputs import EncoderInputs
from flowplan.model.space import TrajectorySpace
from flowplan.planner.refiners import NoRefinement, RefineContext, predicted_obstacles
from flowplan.planner.select import SampleSelector
from flowplan.planner.state import PlanState

@dataclass(frozen=True)
class Goal:
    """A goal in the world frame; heading None: from the ego's position now towards
    the goal; speed None: the ego's speed now (the goal channels hold a velocity)."""

    x: float
    y: float
    heading: float | None = None
    speed: float | None = None
    #: (R, 2) world-frame centre line of the route the goal lies on (the ego's lane sequence),
    #: what the networks see as their route and what planners that follow lanes follow (``idm``, the
    #: route corridor); None: the lanes from the ego's towards the goal (:func:`route_towards`)
    route: np.ndarray | None = field(default=None, compare=False)

    def pose(self, ego_xy: np.ndarray, ego_speed: float) -> np.ndarray:
        """(5,) world pose x, y, heading, vx, vy, filling a missing heading / speed from the ego now."""
        heading = float(np.arctan2(self.y - ego_xy[1], self.x - ego_xy[0])) if self.heading is None else self.heading
        speed = float(ego_speed) if self.speed is None else float(self.speed)
        return np.array([self.x, self.y, heading, speed * np.cos(heading), speed * np.sin(heading)], np.float64)


@dataclass(frozen=True)
class Plan:
    """One plan. World-frame arrays use the scenario's coordinates; ego-frame ones the
    frame of ``origin`` (x, y, heading of the ego now).

    ego_plan_world / _ego (Tf, 2): the selected sample after QP refinement
    (the selected sample is the one whose refined end is nearest the goal);
    ego_plan_unrefined_world / _ego (Tf, 2): the same sample before refinement;
    ego_samples_world (K, Tf, 2) refined, ego_samples_unrefined_world (K, Tf, 2),
    ego_samples_ego (K, Tf, 2) refined in the ego frame;
    ego_states_ego (K, Tf, 4) the sampled ego states (x, y, vx, vy) in the ego frame;
    agents_pred_world (K, N_o, Tf, 2), agents_pred_ego (K, N_o, Tf, 4);
    agents_valid (N_o,) the slot holds an agent (the 5 nearest within 10 m now);
    nfe (K,), step_times: per sample the visited flow times (nfe + 1,);
    qp_status (K,) strings; timings_ms: features, encode, sample, qp, total;
    qp_rows: per sample the QP working set its refinement ended with (None: none; empty without
    a QP), which the next tick of a drive may carry (:class:`~flowplan.planner.state.PlanState`);
    qp_solves: the QP's interior-point solves.
    """

    scenario_id: str
    ego_track: int
    origin: np.ndarray
    goal_world: np.ndarray
    goal_ego: np.ndarray
    selected: int
    ego_plan_world: np.ndarray
    ego_plan_ego: np.ndarray
    ego_plan_unrefined_world: np.ndarray
    ego_plan_unrefined_ego: np.ndarray
    ego_samples_world: np.ndarray
    ego_samples_unrefined_world: np.ndarray
    ego_samples_ego: np.ndarray
    ego_states_ego: np.ndarray
    agents_pred_world: np.ndarray
    agents_pred_ego: np.ndarray
    agents_valid: np.ndarray
    nfe: np.ndarray
    step_times: list[np.ndarray]
    qp_status: list[str]
    timings_ms: dict[str, float] = field(default_factory=dict)
    qp_rows: tuple = field(default=(), repr=False, compare=False)
    qp_solves: int = 0

    def to_json(self) -> dict:
        """A JSON-ready dict (lists of floats; world frame first)."""
        r = lambda a: np.round(np.asarray(a, dtype=np.float64), 4).tolist()  # noqa: E731
        return {
            "scenario_id": self.scenario_id, "ego_track": self.ego_track, "origin": r(self.origin),
            "goal_world": r(self.goal_world), "selected_sample": self.selected,
            "ego_plan_world": r(self.ego_plan_world), "ego_plan_unrefined_world": r(self.ego_plan_unrefined_world),
            "ego_samples_world": r(self.ego_samples_world),
            "ego_samples_unrefined_world": r(self.ego_samples_unrefined_world),
            "agents_pred_world": r(self.agents_pred_world), "agents_valid": self.agents_valid.tolist(),
            "nfe": self.nfe.tolist(),
            "step_sizes": [r(np.diff(t)) for t in self.step_times], "qp_status": list(self.qp_status),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
        }


#: how the first of the K samples starts: at the noise's mode (zero), or a random draw as the others
FIRST_SAMPLE = ("mode", "random")


@runtime_checkable
class Planner(Protocol):
    """What every method offers (after nuPlan's planner interface): one call from a scene
    (a :class:`~flowplan.data.types.Scenario`, whose SDC is planned at its current step, or a
    prepared :class:`~flowplan.data.features.Sample`) and an optional goal to a :class:`Plan`;
    ``state`` is what the drive carries from its last plan (:class:`~flowplan.planner.state.PlanState`;
    None: nothing). ``name`` is the method's registry name; ``describe()`` its generator and
    refinement as plain values; ``warm_up`` pays one-time costs before a drive. The same seed
    and state give the same plan, bit for bit."""

    name: str

    def plan(self, scene: Scenario | Sample, goal: Goal | None = None, num_samples: int = 1,
             seed: int | None = None, state: PlanState | None = None) -> Plan: ...

    def describe(self) -> dict: ...

    def warm_up(self, scene: Scenario, goal: Goal | None = None, num_samples: int = 1) -> None: ...


class ScenePlanner:
    """A generative planner: features -> the backend's encoder (once per plan) -> K samples of
    the joint future from the ``generator`` -> ``refiner`` on the ego samples -> world frame
    (paper Fig. 2). Every registered method is one of these with its own generator and
    refiner (:mod:`flowplan.planner.registry`); build one with :func:`~flowplan.planner.build_planner`."""

    expert = False

    def __init__(self, backend, features: FeatureConfig, space: TrajectorySpace, generator, refiner=None, *,
                 name: str = "custom", first_sample: str = "mode", selector: SampleSelector | None = None,
                 conditioning: str = "goal"):
        if first_sample not in FIRST_SAMPLE:
            raise FlowplanError(f"first_sample {first_sample!r}: one of {', '.join(FIRST_SAMPLE)}")
        self.first_sample = first_sample
        self.backend = backend
        self.features = features
        self.generator = generator
        self.refiner = refiner if refiner is not None else NoRefinement()
        self.name = name
        self.space = space.eval()
        #: the plan's steps and predicted agents: the trajectory space's
        self.future, self.num_agents = space.future, space.slots - 1
        #: picks the driven sample by the scored prediction (None: the one nearest the goal), and
        #: plans with at least its K samples
        self.selector = selector
        #: "goal": the network sees the goal pose; "route": the route alone (an all-zero goal vector)
        self.conditioning = conditioning

    # ------------------------------------------------------------------ inputs
    def sample_of(self, scenario: Scenario, ego: int | None = None) -> Sample:
        """The model input for ``ego`` (default: the SDC) of a scenario."""
        return sample_of(scenario, self.features, ego)

    @staticmethod
    def goal_vector(sample: Sample, goal: Goal) -> np.ndarray:
        """(6,) ego-frame goal vector of a world-frame :class:`Goal` (:func:`goal_vector`)."""
        return goal_vector(sample, goal)

    def noise(self, k: int, gen) -> torch.Tensor:
        """(K, 1 + N_o, L, 4) standard normal in the trajectory space (L = Tf for the paper's
        layout), drawn on the CPU: the same noise on every device. ``first_sample="mode"``: the
        first sample starts at the noise's mode (zero), the planner's single best guess -- at K = 1
        a random draw from even a perfect model is about sqrt(2) times as far from the truth as the
        distribution's centre; the other K - 1 samples are the same random draws either way."""
        z = torch.randn((k, 1 + self.num_agents, self.space.length, 4), generator=gen)
        if self.first_sample == "mode":
            z[0] = 0.0
        return z

    def warm_up(self, scene: Scenario | None = None, goal: Goal | None = None, num_samples: int = 1) -> None:
        """Pay first-call costs for plans of up to ``num_samples`` samples now, not in the first
        tick of a drive: the torch-compile backend compiles its velocity step for every batch size
        the sampler can meet (the adaptive one drops finished samples), the QP's kernels load,
        and a graph backend that has traced nothing yet plans ``scene`` once (and forgets it).
        The plans that follow are the same either way."""
        self.backend.precompile(tuple(self.noise(num_samples, None).shape))
        self.refiner.warm_up()
        if scene is not None and self.backend.needs_warm_up:
            self.plan(scene, goal=goal, num_samples=num_samples, seed=0)

    def describe(self) -> dict:
        """The generator and refinement in plain values (for benchmark and evaluation records)."""
        return {"name": self.name, **self.generator.describe(), "refine": self.refiner.describe(),
                "first_sample": self.first_sample, **(self.selector.describe() if self.selector else {})}

    # -------------------------------------------------------------------- plan
    def plan(self, scene: Scenario | Sample, goal: Goal | None = None, num_samples: int = 1,
             seed: int | None = None, state: PlanState | None = None) -> Plan:
        """Plan for the SDC of a scenario (or a prepared sample). ``goal`` replaces the
        sample's goal (paper Fig. 3); ``seed`` fixes the sampler noise (bit-identical plans);
        ``state`` what the drive carries from its last plan: its caches and, where it continues
        that plan, the QP working sets."""
        if num_samples < 1:
            raise FlowplanError("num_samples must be >= 1")
        state = PlanState() if state is None else state
        caches = state.caches
        t_start = time.perf_counter()
        sample = scene if isinstance(scene, Sample) else sample_of(
            scene, self.features, goal=goal, map_cache=caches.map_features, future=False,
            lanes=caches.lanes.get(scene) if goal is not None and goal.route is None else None)
        g = sample.goal if goal is None else self.goal_vector(sample, goal)
        batch = collate([sample.arrays()])
        t_feat = time.perf_counter()
        goal_t = torch.from_numpy(np.asarray(g, np.float32))[None]
        if self.conditioning == "route":
            goal_t = torch.zeros_like(goal_t)  # no goal: the network plans from its route
        inputs = EncoderInputs.of(batch)
        ctx = self.generator.context(self.backend, inputs, goal_t)
        reference = self.space.reference_of(batch, goal_t)  # (1, S, Tf, 4), or None
        t_enc = time.perf_counter()
        k = max(num_samples, self.selector.samples) if self.selector is not None else num_samples
        gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        z0 = self.noise(k, gen)
        res = self.generator.generate(self.backend, ctx, z0.to(self.backend.device), gen)
        ref = None if reference is None else reference.expand(k, -1, -1, -1)
        with torch.no_grad():
            states = self.space.decode(res.z.cpu(), ref, goal_t).numpy().astype(np.float64)  # (K, 1 + N_o, Tf, 4)
        t_samp = time.perf_counter()
        ego = states[:, 0]
        goal_xy = np.asarray(g[:2], np.float64)
        route = None if goal is None or goal.route is None else np.asarray(goal.route, np.float64)
        carried = state.previous.qp_rows if state.continues and state.carry_qp_rows else ()
        ctx = RefineContext(goal_xy, sample.ego_history[-1, [State.VX, State.VY]].astype(np.float64),
                            None if route is None else to_ego_frame(route, sample.origin), carried,
                            state.steps or 0, scene if isinstance(scene, Scenario) else None, route, caches,
                            predicted_obstacles(states[:, 1:], sample) if self.refiner.reads_obstacles else ())
        refined = self.refiner.refine(ego[..., :2], ctx)
        positions, selected = refined.positions, None
        if self.selector is not None:
            edges = caches.lanes.edges(scene) if isinstance(scene, Scenario) else None
            chosen = self.selector.select(positions, states[:, 1:], sample, goal_xy, edges, ctx.route)
            selected, positions = chosen.selected, positions.copy()
            positions[selected] = chosen.plan  # the sample's path, braked where the selector chose so
        t_qp = time.perf_counter()
        timings = {"features": (t_feat - t_start) * 1e3, "encode": (t_enc - t_feat) * 1e3,
                   "sample": (t_samp - t_enc) * 1e3, "qp": (t_qp - t_samp) * 1e3,
                   "total": (time.perf_counter() - t_start) * 1e3}
        plan = assemble_plan(sample, g, states, positions, refined.status, res.nfe.numpy(),
                             [t.numpy() for t in res.times], timings, selected)
        return replace(plan, qp_rows=refined.rows, qp_solves=refined.solves)


def sample_of(scenario: Scenario, features: FeatureConfig, ego: int | None = None, goal: Goal | None = None,
              map_cache: MapCache | None = None, future: bool = True, lanes: LaneIndex | None = None) -> Sample:
    """The model input for track ``ego`` (default: the SDC) of a scenario at its current step, or
    a one-line error saying why not. With a ``goal`` the scene needs no recorded future (online
    planning: the closed loop plans from history, map and signals only); ``future=False`` (with a
    goal) does not read the recorded future at all (a plan needs none). The route the network
    sees: without a goal the logged one (as in training); with one, ``goal.route``, or where the
    goal has none the lanes from the ego's towards the goal (:func:`route_towards`)."""
    ego = scenario.sdc_index if ego is None else ego
    skips = SkipCounter()
    pose, route = None, None
    if goal is not None:
        cur = scenario.current_time_index
        pose = goal.pose(scenario.tracks.xyz[ego, cur, :2],
                         float(np.hypot(*scenario.tracks.velocity[ego, cur].astype(np.float64))))
        route = goal.route if goal.route is not None else route_towards(scenario, ego, pose[:2], lanes)
    s = make_sample(scenario, ego, features, skips, goal=pose, map_cache=map_cache, future=future or goal is None,
                    route=route, lanes=lanes)
    if s is None:
        reason = ", ".join(skips.counts) or "unknown"
        raise FlowplanError(f"scenario {scenario.scenario_id}: cannot plan for track {ego} ({reason})")
    return s


#: metres of lanes ahead in a route found towards a goal (the training routes extend 150 m past their end)
ROUTE_AHEAD = 200.0


def route_towards(scenario: Scenario, ego: int, goal_xy: np.ndarray, lanes: LaneIndex | None = None) -> np.ndarray | None:
    """(R, 2) world-frame lane centre line from the ego's lane forward, at each fork the exit
    nearest the goal (:meth:`~flowplan.data.lanes.LaneIndex.extend`); None where no lane is near
    the ego heading its way (then the network plans without a route)."""
    lanes = lanes if lanes is not None else LaneIndex(scenario.map)
    cur = scenario.current_time_index
    i = lanes.nearest(scenario.tracks.xyz[ego, cur, :2], float(scenario.tracks.heading[ego, cur]))
    return None if i < 0 else lanes.extend(i, ROUTE_AHEAD, toward=np.asarray(goal_xy, np.float64))


def goal_vector(sample: Sample, goal: Goal) -> np.ndarray:
    """(6,) ego-frame :class:`GoalChannel` vector of a world-frame :class:`Goal`."""
    origin = sample.origin
    xy = to_ego_frame(np.array([goal.x, goal.y], np.float64), origin)
    heading = np.arctan2(xy[1], xy[0]) if goal.heading is None else goal.heading - origin[2]
    now = sample.ego_history[-1]
    speed = float(np.hypot(now[State.VX], now[State.VY])) if goal.speed is None else goal.speed
    g = np.zeros(len(GoalChannel), np.float32)
    g[GoalChannel.X], g[GoalChannel.Y] = xy
    g[GoalChannel.COS_H], g[GoalChannel.SIN_H] = np.cos(heading), np.sin(heading)
    g[GoalChannel.VX], g[GoalChannel.VY] = speed * np.cos(heading), speed * np.sin(heading)
    return g


def assemble_plan(sample: Sample, g: np.ndarray, states: np.ndarray, refined: np.ndarray, status: list[str],
                  nfe: np.ndarray, times: list[np.ndarray], timings: dict[str, float], selected: int | None = None) -> Plan:
    """The :class:`Plan` of K samples: states (K, 1 + N_o, Tf, 4) as generated (ego frame),
    refined (K, Tf, 2) ego positions, the goal vector ``g`` used; the selected sample is
    ``selected``, or (None) the one whose refined end is nearest the goal."""
    ego = states[:, 0]
    goal_xy = np.asarray(g[:2], np.float64)
    sel = int(np.argmin(np.linalg.norm(refined[:, -1] - goal_xy, axis=1))) if selected is None else int(selected)
    origin = sample.origin
    agents = states[:, 1:]
    goal_world = np.array([*from_ego_frame(goal_xy, origin),
                           np.arctan2(g[GoalChannel.SIN_H], g[GoalChannel.COS_H]) + origin[2]])
    return Plan(
        scenario_id=sample.scenario_id, ego_track=int(sample.ego_track), origin=origin.copy(),
        goal_world=goal_world, goal_ego=np.asarray(g, np.float64), selected=sel,
        ego_plan_world=from_ego_frame(refined[sel], origin), ego_plan_ego=refined[sel],
        ego_plan_unrefined_world=from_ego_frame(ego[sel, :, :2], origin), ego_plan_unrefined_ego=ego[sel, :, :2],
        ego_samples_world=from_ego_frame(refined, origin),
        ego_samples_unrefined_world=from_ego_frame(ego[..., :2], origin), ego_samples_ego=refined,
        ego_states_ego=ego,
        agents_pred_world=from_ego_frame(agents[..., :2], origin), agents_pred_ego=agents,
        agents_valid=sample.agents_valid.astype(bool), nfe=nfe, step_times=times, qp_status=status,
        timings_ms=timings)


__all__ = ["Goal", "Plan", "Planner", "ScenePlanner", "assemble_plan", "goal_vector", "sample_of"]
