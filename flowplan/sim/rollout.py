"""One rollout function for every simulator and planner: observe -> plan (every
``replan_every`` steps) -> track the plan on the bicycle model -> advance the simulator;
and :class:`Rollout`, what one drive leaves behind (saved as one ``.npz``).

Shapes: T = ticks + 1 steps (the start included), A other objects, Tf plan steps, N_o
predicted agents, P lane points kept for the metrics, R route points.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Protocol

import numpy as np

from flowplan.core.constants import DT, FUTURE, NUM_AGENTS
from flowplan.core.errors import FlowplanError
from flowplan.core.io import atomic_path
from flowplan.data.lanes import LaneIndex, Polyline, RoadEdges
from flowplan.planner.online import OnlinePlanner
from flowplan.planner.planner import Goal
from flowplan.sim.vehicle import EgoState, Tracker, VehicleModel, step
from flowplan.sim.world import World

FORMAT = "flowplan-rollout"
#: the planner's stages timed per tick (``Plan.timings_ms``)
STAGES = ("features", "encode", "sample", "qp")
VERSION = 2  # 2: road edges


class Simulator(Protocol):
    """What :func:`rollout` drives: a world, the current step ``t`` (from ``t0``), ``ticks`` steps
    to run, the ego's row and size, the expert's path and lane route (for the metrics)."""

    kind: str
    world: World
    t0: int
    t: int
    ticks: int
    ego: int
    ego_size: np.ndarray
    route: Polyline
    lanes: LaneIndex
    edges: RoadEdges
    expert_xy: np.ndarray  # (T_world, 2)
    expert_valid: np.ndarray  # (T_world,)

    def ego_state(self) -> EgoState: ...

    def goal(self, obs) -> Goal: ...

    def advance(self, ego: EgoState | None) -> None: ...

    def describe(self) -> dict: ...

    def close(self) -> None: ...


class EgoLost(FlowplanError):
    """The simulator lost the ego (SUMO removed it at the network's border)."""


@dataclass
class Rollout:
    """One closed-loop drive (world frame, SI units, dt = 0.1 s).

    ego_xy (T, 2), ego_heading (T,), ego_speed (T,), ego_accel (T,), ego_kappa (T,) applied
    actions; ego_size (2,) length, width. Other objects: agent_id (A,), agent_type (A,),
    agent_xy (A, T, 2), agent_heading (A, T), agent_velocity (A, T, 2), agent_size (A, 2),
    agent_valid (A, T). expert_xy (T, 2), expert_valid (T,): the expert's positions at the
    same steps (the log; SUMO's own driver). route_xy (R, 2) the expert's lane route.
    lane_xy (P, 2), lane_tangent (P, 2), lane_speed_limit (P,) m/s (0: unknown): the lane
    points near the drive. edge_xy (E, 2), edge_polyline (E,): the road edges near the drive,
    oriented with the road on their left (:class:`~flowplan.data.lanes.RoadEdges`; None in
    rollouts written before version 2, whose drivable area reads lanes only); lane_end (P,) int8
    where the map ends at a lane point (:meth:`~flowplan.data.lanes.LaneIndex.map_end`). Per tick: plan_xy (T - 1, Tf, 2) the tracked plan, plan_valid
    (T - 1,) (False where the tick reused an older plan or the expert drove), pred_xy
    (T - 1, N_o, Tf, 2), pred_valid (T - 1, N_o), nfe (T - 1,), latency_ms (T - 1,) the
    planner's wall time, stage_ms (T - 1, 4) its features / encode / sample / qp parts. meta: scenario, simulator, method, status ("ok", "ego_lost",
    "non_finite"), steps driven.
    """

    ego_xy: np.ndarray
    ego_heading: np.ndarray
    ego_speed: np.ndarray
    ego_accel: np.ndarray
    ego_kappa: np.ndarray
    ego_size: np.ndarray
    agent_id: np.ndarray
    agent_type: np.ndarray
    agent_xy: np.ndarray
    agent_heading: np.ndarray
    agent_velocity: np.ndarray
    agent_size: np.ndarray
    agent_valid: np.ndarray
    expert_xy: np.ndarray
    expert_valid: np.ndarray
    route_xy: np.ndarray
    lane_xy: np.ndarray
    lane_tangent: np.ndarray
    lane_speed_limit: np.ndarray
    plan_xy: np.ndarray
    plan_valid: np.ndarray
    pred_xy: np.ndarray
    pred_valid: np.ndarray
    nfe: np.ndarray
    latency_ms: np.ndarray
    meta: dict = field(default_factory=dict)
    stage_ms: np.ndarray | None = None  # (T - 1, 4) features, encode, sample, qp (NaN: not reported)
    edge_xy: np.ndarray | None = None
    edge_polyline: np.ndarray | None = None
    lane_end: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return int(self.ego_xy.shape[0])

    def save(self, path: Path) -> None:
        """Write atomically (a killed run never leaves half a file)."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta" and getattr(self, f.name) is not None}
        meta = json.dumps({"format": FORMAT, "version": VERSION, **self.meta})
        with atomic_path(Path(path)) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, meta=np.array(meta), **arrays)

    @property
    def edges(self) -> RoadEdges:
        if self.edge_xy is None:
            return RoadEdges(np.zeros((0, 2)), np.zeros(0, np.int64))
        return RoadEdges(self.edge_xy, self.edge_polyline)

    @staticmethod
    def is_current(path: Path) -> bool:
        """A rollout file of this version exists at ``path`` (an older one is driven again)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                return json.loads(str(z["meta"])).get("version") == VERSION
        except Exception:
            return False

    @staticmethod
    def load(path: Path) -> "Rollout":
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                if meta.get("format") != FORMAT:
                    raise FlowplanError(f"{path}: not a flowplan rollout")
                kw = {f.name: z[f.name] for f in fields(Rollout) if f.name != "meta" and f.name in z}
        except FlowplanError:
            raise
        except Exception as e:
            raise FlowplanError(f"{path}: cannot read rollout ({type(e).__name__}: {e})") from None
        return Rollout(**kw, meta=meta)


def _record(sim: Simulator, t_end: int, radius: float = 80.0):
    """The world's objects near the ego over [t0, t_end] as Rollout arrays."""
    w, t0 = sim.world, sim.t0
    sl = slice(t0, t_end + 1)
    n = w.num_agents
    ego_xy = w.xyz[sim.ego, sl, :2]
    valid = w.valid[:n, sl].copy()
    dist = np.linalg.norm(w.xyz[:n, sl, :2] - ego_xy[None], axis=-1)
    near = (valid & (dist < radius)).any(axis=1)
    near[sim.ego] = False
    rows = np.nonzero(near)[0]
    size = np.zeros((len(rows), 2), np.float32)
    for j, r in enumerate(rows):
        size[j] = w.size[r, sl][valid[r]][0, :2]
    return dict(agent_id=w.id[rows].copy(), agent_type=w.object_type[rows].copy(), agent_xy=w.xyz[rows, sl, :2].copy(),
                agent_heading=w.heading[rows, sl].copy(), agent_velocity=w.velocity[rows, sl].copy(), agent_size=size,
                agent_valid=valid[rows])


def _lanes_near(index: LaneIndex, path: np.ndarray, radius: float = 60.0):
    if index.empty:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, np.float32), np.zeros(0, np.int8)
    sub = path[:: max(1, len(path) // 30)]
    dist = np.min(np.linalg.norm(index.points[:, None] - sub[None], axis=-1), axis=1)
    keep = dist < radius
    limit = index.speed_limit(np.nonzero(keep)[0]).astype(np.float32)
    return index.points[keep], index.tangent[keep], limit, index.map_end()[keep]


def rollout(sim: Simulator, planner, *, replan_every: int = 1, num_samples: int = 1, seed: int = 0,
            tracker: Tracker = Tracker(), model: VehicleModel = VehicleModel(), meta: dict | None = None,
            on_tick=None) -> Rollout:
    """Drive ``sim`` for its ``ticks`` steps with ``planner`` (any :class:`Planner`, the IDM
    planner, or the ``log`` method's :class:`~flowplan.planner.reference.LogPlanner`). The planner sees only :meth:`World.observe` and the
    simulator's goal; its plan is tracked on the bicycle model. A lost ego or a non-finite
    state ends the drive early with that status (the metrics count it)."""
    if replan_every < 1:
        raise FlowplanError("replan_every must be >= 1")
    planner = OnlinePlanner.of(planner)  # the map's static features once per drive, not per tick
    expert = planner.expert
    ticks = sim.ticks
    tf = FUTURE
    plan_xy = np.zeros((ticks, tf, 2))
    plan_valid = np.zeros(ticks, bool)
    pred_xy = np.zeros((ticks, NUM_AGENTS, tf, 2))
    pred_valid = np.zeros((ticks, NUM_AGENTS), bool)
    nfe = np.zeros(ticks, np.int32)
    latency = np.full(ticks, np.nan)
    stages = np.full((ticks, len(STAGES)), np.nan)
    accel = np.zeros(ticks + 1)
    kappa = np.zeros(ticks + 1)
    ego = sim.ego_state()
    if not expert:  # one-time costs (a graph backend's traces, the QP's kernels) before the drive
        obs = sim.world.observe(sim.t)
        planner.warm_up(obs, sim.goal(obs), num_samples)
    status, current, age = "ok", None, 0
    done = 0
    for k in range(ticks):
        if not expert and (current is None or age >= replan_every):
            obs = sim.world.observe(sim.t)
            goal = sim.goal(obs)
            t_start = time.perf_counter()
            plan = planner.plan(obs, goal=goal, num_samples=num_samples, seed=seed + k)
            latency[k] = (time.perf_counter() - t_start) * 1e3
            stages[k] = [plan.timings_ms.get(name, np.nan) for name in STAGES]
            current, age = np.asarray(plan.ego_plan_world, np.float64), 0
            plan_xy[k], plan_valid[k] = current[:tf], True
            sel = plan.selected
            na = min(NUM_AGENTS, plan.agents_pred_world.shape[1])
            pred_xy[k, :na] = plan.agents_pred_world[sel, :na, :tf]
            pred_valid[k, :na] = plan.agents_valid[:na]
            nfe[k] = int(np.asarray(plan.nfe)[sel])
        try:
            if expert:
                sim.advance(None)
                new = sim.ego_state()
            else:
                a, kp = tracker.command(ego, current[age:] if age < len(current) - 1 else current[-2:], DT)
                new = step(ego, a, kp, model, DT)
                age += 1
                if not np.isfinite([new.x, new.y, new.heading, new.v]).all():
                    status = "non_finite"
                    break
                sim.advance(new)
        except EgoLost:
            status = "ego_lost"
            break
        accel[k + 1], kappa[k + 1] = new.a, new.kappa
        ego = new
        done = k + 1
        if on_tick is not None:
            on_tick(k)
    t_end = sim.t0 + done
    w, sl = sim.world, slice(sim.t0, t_end + 1)
    ego_xy = w.xyz[sim.ego, sl, :2].copy()
    ego_heading = w.heading[sim.ego, sl].astype(np.float64)
    ego_speed = np.linalg.norm(w.velocity[sim.ego, sl].astype(np.float64), axis=-1)
    if not (np.isfinite(ego_xy).all() and np.isfinite(ego_speed).all()):
        status = "non_finite"
    if expert:  # the expert's actions, from its states (the bicycle inverse)
        accel[1: done + 1] = np.diff(ego_speed) / DT
    lanes = _lanes_near(sim.lanes, ego_xy)
    edges = sim.edges.near(ego_xy)
    n = done + 1
    info = {"scenario": sim.world.scenario_id, **sim.describe(), "method": planner.name,
            "planner": planner.describe(), "status": status, "steps": done, "replan_every": replan_every,
            "num_samples": num_samples, "seed": seed, "vehicle": asdict(model), "tracker": asdict(tracker),
            "dt": DT, **(meta or {})}
    return Rollout(ego_xy=ego_xy, ego_heading=ego_heading, ego_speed=ego_speed, ego_accel=accel[:n],
                   ego_kappa=kappa[:n], ego_size=np.asarray(sim.ego_size[:2], np.float64),
                   **_record(sim, t_end), expert_xy=sim.expert_xy[sl].copy(), expert_valid=sim.expert_valid[sl].copy(),
                   route_xy=sim.route.xy.copy(), lane_xy=lanes[0], lane_tangent=lanes[1], lane_speed_limit=lanes[2],
                   plan_xy=plan_xy[:done], plan_valid=plan_valid[:done], pred_xy=pred_xy[:done],
                   pred_valid=pred_valid[:done], nfe=nfe[:done], latency_ms=latency[:done], meta=info,
                   stage_ms=stages[:done], edge_xy=edges.xy, edge_polyline=edges.polyline,
                   lane_end=lanes[3])


__all__ = ["EgoLost", "Rollout", "Simulator", "rollout"]
