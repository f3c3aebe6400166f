"""SUMO closed loop: the planner drives one vehicle (the ego) through libsumo while all
other traffic, the lights and the pedestrians are SUMO's and react to it.

A *scene* of the seeded catalogue (:data:`CATALOGUE`: unprotected left turn, merge,
crosswalk with pedestrians, stop-and-go, signalised intersection) is one of the generator's
networks, a seeded demand, and the first vehicle after the warm-up whose next manoeuvre is
of that kind. A :class:`SumoSession` warms the scene up once, saves SUMO's state at the start
and reloads it for every method, so all methods drive the same traffic from the same
moment. ``log`` (the expert) is SUMO's own driver model in the ego's seat.

The ego's plan is tracked on the bicycle model (:mod:`flowplan.sim.vehicle`) and the new
pose is applied with ``moveToXY`` (keepRoute=2: the ego may leave its lane; SUMO maps it to
the nearest lane so the others see it), its speed with ``setSpeed``; SUMO's own speed and
lane-change control of the ego are switched off.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from flowplan.core.constants import DT, FUTURE, HISTORY
from flowplan.core.errors import FlowplanError
from flowplan.data.lanes import LaneIndex, Polyline, RoadEdges
from flowplan.data.sumo.convert import SIGNAL_TABLE, front_to_centre, sumo_angle_to_heading
from flowplan.data.sumo.generate import default_cache
from flowplan.data.sumo.network import NetworkSpec, SumoError, build, extract_map
from flowplan.data.sumo.simulate import SDC_TYPES, DemandSpec, make_demand
from flowplan.data.types import ObjectType, SignalStates
from flowplan.planner.idm import route_goal
from flowplan.planner.planner import Goal
from flowplan.sim.replay import NotDrivable
from flowplan.sim.rollout import EgoLost
from flowplan.sim.vehicle import EgoState
from flowplan.sim.world import World

#: scene kinds, the networks each is drawn on, and its demand (vehicles / h / km of lane)
CATALOGUE = {
    "unprotected-left": (("grid", "random", "spider"), 160.0),
    "merge": (("town",), 170.0),  # the generated networks give every road the same priority: no minor road
    "crosswalk": (("grid", "town", "random"), 150.0),
    "stop-and-go": (("grid", "spider", "random"), 260.0),
    "signalised": (("grid", "spider", "town"), 160.0),
}
WARMUP_S = 40.0  # traffic builds up before an ego is looked for ...
SEARCH_S = 120.0  # ... for at most this long
KEEP_RADIUS = 90.0  # objects this close to the ego are recorded
MAP_RADIUS = 260.0  # the map around the ego's start (it drives < 200 m in 8 s)
MIN_ROUTE_M = 120.0  # an ego needs this much route left


@dataclass(frozen=True)
class SumoScene:
    """One catalogue scene: its kind, the network (kind and variant), the demand's seed and density."""

    index: int
    kind: str
    network: str
    variant: int
    seed: int
    density: float

    @property
    def name(self) -> str:
        return f"sumo-{self.index:04d}-{self.kind}"


def catalogue(n: int, seed: int = 0, kinds: tuple[str, ...] | None = None) -> list[SumoScene]:
    """``n`` seeded scenes, the catalogue's kinds in turn (the same ``n`` and ``seed``, the same scenes)."""
    kinds = tuple(kinds or CATALOGUE)
    for k in kinds:
        if k not in CATALOGUE:
            raise FlowplanError(f"unknown scene kind {k!r}: choose from {', '.join(CATALOGUE)}")
    rng = np.random.default_rng([seed, 15])
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        nets, density = CATALOGUE[kind]
        out.append(SumoScene(i, kind, nets[(i // len(kinds)) % len(nets)], int(rng.integers(0, 7)),
                             int(rng.integers(1, 2 ** 31 - 1)) % 100000, density))
    return out


# ---------------------------------------------------------------------- ego choice


class _Topology:
    """What the catalogue asks of a vehicle's next manoeuvre (from sumolib's network)."""

    def __init__(self, net_path: Path):
        import sumolib

        self.net = sumolib.net.readNet(str(net_path), withInternal=True, withPedestrianConnections=True)
        # junctions with pedestrian crossings: crossings are internal edges named ":<junction>_c<k>"
        self.crossing_nodes = {e.getID()[1:].rsplit("_", 1)[0] for e in self.net.getEdges(withInternal=True)
                               if e.getFunction() == "crossing"}

    def manoeuvre(self, edge_id: str, next_edge_id: str):
        """(direction char, junction type, ego edge priority, the junction's top incoming priority,
        junction id) of going from ``edge_id`` to ``next_edge_id``, or None."""
        try:
            e, n = self.net.getEdge(edge_id), self.net.getEdge(next_edge_id)
        except KeyError:
            return None
        conns = e.getConnections(n)
        if not conns:
            return None
        node = e.getToNode()
        top = max((x.getPriority() for x in node.getIncoming() if x.getFunction() == ""), default=e.getPriority())
        return conns[0].getDirection(), node.getType(), e.getPriority(), top, node.getID()


def _fits(kind: str, ls, topo: _Topology, v: str) -> bool:
    """Whether vehicle ``v`` is about to do a manoeuvre of catalogue ``kind``."""
    lane = ls.vehicle.getLaneID(v)
    if not lane or lane.startswith(":"):
        return False
    route, idx = ls.vehicle.getRoute(v), ls.vehicle.getRouteIndex(v)
    if idx < 0 or idx + 1 >= len(route):
        return False
    left = ls.lane.getLength(lane) - ls.vehicle.getLanePosition(v)
    rest = left + sum(ls.lane.getLength(f"{e}_0") for e in route[idx + 1: idx + 6] if not e.startswith(":"))
    if rest < MIN_ROUTE_M:
        return False
    m = topo.manoeuvre(route[idx], route[idx + 1])
    if m is None:
        return False
    for a, b in zip(route[idx: idx + 4], route[idx + 1: idx + 5]):  # no U-turn at a dead end ahead
        later = topo.manoeuvre(a, b)
        if later is not None and later[0] in ("t", "T"):
            return False
    direction, jtype, prio, top, node = m
    speed = ls.vehicle.getSpeed(v)
    if kind == "stop-and-go":
        lead = ls.vehicle.getLeader(v, 30.0)
        return speed < 4.0 and lead is not None and lead[1] < 15.0
    if left > 60.0 or left < 8.0:
        return False
    if kind == "unprotected-left":
        return direction in ("l", "L") and jtype != "traffic_light"
    if kind == "signalised":
        return jtype == "traffic_light"
    if kind == "merge":
        return jtype in ("priority", "priority_stop", "zipper") and prio < top and direction in ("s", "r", "R", "l")
    if kind == "crosswalk":
        if node not in topo.crossing_nodes:
            return False
        jx, jy = topo.net.getNode(node).getCoord()
        return any(np.hypot(*(np.array(ls.person.getPosition(p)) - (jx, jy))) < 35.0 for p in ls.person.getIDList())
    raise FlowplanError(f"unknown scene kind {kind!r}")


# ------------------------------------------------------------------------ session


@dataclass
class _Snapshot:
    """All actors at one step: name -> (x, y centre, heading, speed, type, length, width)."""

    step: int
    actors: dict
    tls: str


class SumoSession:
    """One catalogue scene in one libsumo process: warm up and choose the ego; then :meth:`sim`
    gives a fresh :class:`SumoSim` at that start for each method. Each drive after the first
    restarts SUMO and replays the warm-up (seeded: the same traffic, the same ego at the same
    step; checked) -- reloading a saved state instead crashed libsumo 1.28 inside
    ``simulationStep`` after a few reloads of one town scene. libsumo runs one simulation per
    process: close a session before opening the next."""

    def __init__(self, scene: SumoScene, *, ticks: int = FUTURE, cache_dir: Path | None = None,
                 work_dir: Path | None = None):
        import libsumo as ls

        self.ls, self.scene, self.ticks = ls, scene, ticks
        spec = NetworkSpec.variant(scene.network, scene.variant)
        self.net = build(spec, Path(cache_dir) if cache_dir else default_cache())
        self.netmap = extract_map(self.net)
        self._work = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix=f"flowplan-{scene.name}-"))
        self._own_work = work_dir is None
        self._work.mkdir(parents=True, exist_ok=True)
        end_s = WARMUP_S + SEARCH_S + ticks * DT + 30
        files = make_demand(self.net, self._work, DemandSpec(seed=scene.seed, density=scene.density, end_s=end_s),
                            self.netmap)
        vtypes, *routes = files
        self._cmd = ["sumo", "-n", str(self.net), "-a", str(vtypes), "-r", ",".join(map(str, routes)),
                     "--step-length", str(DT), "--seed", str(scene.seed), "--no-step-log", "true", "--no-warnings",
                     "true", "--lanechange.duration", "3.0", "--ignore-route-errors", "true", "--time-to-teleport",
                     "45", "--collision.action", "warn", "--pedestrian.model", "striping", "--threads", "1",
                     "--error-log", os.devnull]
        self.lane_code = {str(n): i for i, n in enumerate(self.netmap.lane_names) if n}
        self.tls_ids = [str(t) for t in self.netmap.tls_ids]
        self.expert_xy: np.ndarray | None = None
        self.expert_valid: np.ndarray | None = None
        self._open, self._drives = False, 0
        self._start()
        self._topo = _Topology(self.net)
        try:
            self._prepare()
        except BaseException:
            self.close()
            raise

    def _start(self) -> None:
        if self._open:
            self.ls.close()
            self._open = False
        try:
            self.ls.start(self._cmd)
        except Exception as e:
            raise SumoError(f"sumo failed to start on {self.net.parent.name}: {e}") from None
        self._open = True

    # -------------------------------------------------------------- observation
    def snapshot(self, step: int) -> _Snapshot:
        ls = self.ls
        actors = {}
        for v in ls.vehicle.getIDList():
            x, y = ls.vehicle.getPosition(v)
            h = float(sumo_angle_to_heading(ls.vehicle.getAngle(v)))
            length, width = ls.vehicle.getLength(v), ls.vehicle.getWidth(v)
            cx, cy = front_to_centre(x, y, h, length)
            vclass = ls.vehicle.getVehicleClass(v)
            otype = ObjectType.CYCLIST if vclass == "bicycle" else ObjectType.VEHICLE
            actors[v] = (float(cx), float(cy), h, ls.vehicle.getSpeed(v), int(otype), length, width)
        for p in ls.person.getIDList():
            x, y = ls.person.getPosition(p)
            if not (abs(x) < 1e7 and abs(y) < 1e7):
                continue  # between stages: no position
            h = float(sumo_angle_to_heading(ls.person.getAngle(p)))
            actors[p] = (float(x), float(y), h, max(0.0, ls.person.getSpeed(p)), int(ObjectType.PEDESTRIAN),
                         ls.person.getLength(p), ls.person.getWidth(p))
        tls = "".join(ls.trafficlight.getRedYellowGreenState(t) for t in self.tls_ids)
        return _Snapshot(step, actors, tls)

    def _prepare(self) -> None:
        ls, scene = self.ls, self.scene
        topo = self._topo
        history: deque[_Snapshot] = deque(maxlen=HISTORY + 1)
        warm, search = int(WARMUP_S / DT), int((WARMUP_S + SEARCH_S) / DT)
        rng = np.random.default_rng([scene.seed, scene.index])
        ego = None
        for step in range(search):
            ls.simulationStep()
            if step >= warm - HISTORY - 1:
                history.append(self.snapshot(step))
            if step >= warm and step % 10 == 0:
                cands = [v for v in ls.vehicle.getIDList() if ls.vehicle.getTypeID(v).split("@")[0] in SDC_TYPES
                         and all(v in s.actors for s in history)]
                rng.shuffle(cands)
                ego = next((v for v in cands if _fits(scene.kind, ls, topo, v)), None)
                if ego is not None:
                    break
        if ego is None:
            raise NotDrivable("no_ego_for_kind", f"{scene.name}: no vehicle about to do a {scene.kind} "
                              f"in {SEARCH_S:.0f} s")
        if getattr(self, "ego_name", None) is not None:  # a replay of the warm-up for a later drive
            if (ego, step) != (self.ego_name, self.start_step):
                raise SumoError(f"{scene.name}: the warm-up did not repeat ({ego} at {step}, "
                                f"first {self.ego_name} at {self.start_step})")
            self.history = list(history)
            return
        self.ego_name, self.start_step, self.history = ego, step, list(history)
        lens = [len(ls.trafficlight.getRedYellowGreenState(t)) for t in self.tls_ids]
        self.tls_offsets = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64) if lens else np.zeros(0, np.int64)
        self.route_edges = list(ls.vehicle.getRoute(ego))[ls.vehicle.getRouteIndex(ego):]
        self.route = self._route_polyline(ls.vehicle.getLaneID(ego))
        x, y, *_ = history[-1].actors[ego]
        self.map = self.netmap.crop(np.array([x, y]), MAP_RADIUS, np.zeros(3))
        self.lanes = LaneIndex(self.map)
        self.edges = RoadEdges.of(self.map, self.lanes)
        #: traffic-light links that control a lane of the map (the map is fixed for the session)
        self.signal_links = np.nonzero(np.isin(self.netmap.link_feature, self.map.lanes.feature_id))[0]

    def _route_polyline(self, lane: str) -> Polyline:
        """The centre line of the ego's remaining route: its lane, then through the junctions
        (internal lanes) onto each next edge of the route (a lane change where the current
        lane does not continue)."""
        nm = self.netmap
        pts = [nm.points[nm.offsets[self.lane_code[lane]]: nm.offsets[self.lane_code[lane] + 1], :2]]
        cur = self.lane_code[lane]
        total = 0.0
        for nxt in self.route_edges[1:]:
            path = self._lanes_to_edge(cur, nxt)
            if path is None:  # change to a sibling lane that continues
                edge = str(nm.lane_names[cur]).rsplit("_", 1)[0]
                sib = [i for n, i in self.lane_code.items() if n.rsplit("_", 1)[0] == edge and i != cur]
                path = next((p for p in (self._lanes_to_edge(s, nxt) for s in sib) if p is not None), None)
                if path is None:
                    break
            for f in path:
                seg = nm.points[nm.offsets[f]: nm.offsets[f + 1], :2]
                pts.append(seg)
                total += float(np.linalg.norm(np.diff(seg, axis=0), axis=1).sum())
            cur = path[-1]
            if total > 400.0:
                break
        return Polyline.of(np.concatenate(pts))

    def _lanes_to_edge(self, start: int, edge: str, depth: int = 3) -> list[int] | None:
        """Lane features from ``start`` (excluded) through internal lanes to a lane of ``edge``."""
        nm = self.netmap
        frontier = [(start, [])]
        for _ in range(depth):
            nxt = []
            for f, path in frontier:
                for e in nm.exit[f]:
                    name = str(nm.lane_names[e])
                    if name.rsplit("_", 1)[0] == edge:
                        return path + [int(e)]
                    if name.startswith(":"):
                        nxt.append((int(e), path + [int(e)]))
            frontier = nxt
        return None

    def set_expert(self, ego_xy: np.ndarray) -> None:
        """The expert's drive (the ``log`` rollout's ego positions from the start): every later
        drive's progress and log divergence are measured against it."""
        steps = HISTORY + 1 + self.ticks
        xy, valid = np.zeros((steps, 2)), np.zeros(steps, bool)
        n = min(len(ego_xy), steps - HISTORY)
        xy[HISTORY: HISTORY + n], valid[HISTORY: HISTORY + n] = ego_xy[:n], True
        self.expert_xy, self.expert_valid = xy, valid

    def sim(self, *, expert: bool = False) -> "SumoSim":
        """A fresh drive from the start (the second and later calls restart SUMO and replay the warm-up)."""
        if self._drives:
            self._start()
            self._prepare()
        self._drives += 1
        return SumoSim(self, expert=expert)

    def close(self) -> None:
        if getattr(self, "_open", False):
            try:
                self.ls.close()
            except Exception:
                pass
            self._open = False
        if self._own_work:
            shutil.rmtree(self._work, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SumoSim:
    """One drive in a :class:`SumoSession` (see the module docstring); the world's step 0 is
    10 steps before the start, so the planner has its history at ``t0 = 10``."""

    kind = "sumo"

    def __init__(self, session: SumoSession, expert: bool = False):
        self.session, self.ls = session, session.ls
        self.ticks = session.ticks
        self.t0 = self.t = HISTORY
        steps = HISTORY + 1 + self.ticks
        self.world = World(session.scene.name, steps, session.map)
        self.lanes, self.edges = session.lanes, session.edges
        self.route = session.route
        self._ids: dict[str, int] = {}
        for k, snap in enumerate(session.history):
            self._write(k, snap)
        self.ego = self.world.row(self._ids[session.ego_name])
        self.world.sdc = self.ego
        self.ego_size = self.world.size[self.ego, self.t0].astype(np.float64).copy()
        if session.expert_xy is None:  # the expert's own drive: its path is its own
            self.expert_xy, self.expert_valid = np.zeros((steps, 2)), np.zeros(steps, bool)
        else:
            self.expert_xy, self.expert_valid = session.expert_xy, session.expert_valid
        if not expert:
            self.ls.vehicle.setSpeedMode(session.ego_name, 0)
            self.ls.vehicle.setLaneChangeMode(session.ego_name, 0)

    def describe(self) -> dict:
        s = self.session.scene
        return {"sim": self.kind, "agents": "sumo", "goal": "route", "ticks": self.ticks, "start": self.t0,
                "scene": asdict(s), "ego": self.session.ego_name, "start_s": round(self.session.start_step * DT, 1)}

    def _write(self, k: int, snap: _Snapshot) -> None:
        """Record the actors near the ego of snapshot ``snap`` at world step ``k``."""
        w = self.world
        ego = snap.actors.get(self.session.ego_name)
        centre = np.array(ego[:2]) if ego else None
        for name, (x, y, h, v, otype, length, width) in snap.actors.items():
            if name not in self._ids:
                if centre is not None and np.hypot(x - centre[0], y - centre[1]) > KEEP_RADIUS:
                    continue
                self._ids[name] = len(self._ids)
            r = w.row(self._ids[name], otype)
            w.set(r, k, (x, y), h, (v * np.cos(h), v * np.sin(h)), (length, width, 1.5))
        w.add_signals(self._signals(k, snap.tls))

    def _signals(self, k: int, tls: str) -> SignalStates:
        nm, sel = self.session.netmap, self.session.signal_links
        if len(sel) == 0 or not tls:
            return SignalStates.empty()
        offsets = self.session.tls_offsets
        chars = np.frombuffer(tls.encode("ascii"), np.uint8)[offsets[nm.link_tls[sel]] + nm.link_index[sel]]
        feats, first = np.unique(nm.link_feature[sel], return_index=True)
        return SignalStates(step=np.full(len(feats), k, np.int32), lane_id=feats.astype(np.int64),
                            state=SIGNAL_TABLE[chars[first]], stop_point=nm.link_stop[sel][first].astype(np.float64))

    def ego_state(self) -> EgoState:
        w, t = self.world, self.t
        h = float(w.heading[self.ego, t])
        return EgoState(float(w.xyz[self.ego, t, 0]), float(w.xyz[self.ego, t, 1]), h,
                        float(np.hypot(*w.velocity[self.ego, t].astype(np.float64))))

    def goal(self, obs=None) -> Goal:
        """Where an IDM driver on the ego's SUMO route would be in 8 s (see :func:`route_goal`)."""
        obs = self.world.observe(self.t) if obs is None else obs
        g, _, _ = route_goal(self.route, obs, self.ego, self.lanes)
        return g

    def advance(self, ego: EgoState | None) -> None:
        ls, name = self.ls, self.session.ego_name
        if self.t + 1 >= self.world.num_steps:
            raise FlowplanError("sumo: the drive has no more steps")
        if name not in ls.vehicle.getIDList():
            raise EgoLost(f"{name} left the simulation")
        if ego is not None:
            length = float(self.ego_size[0])
            fx, fy = ego.x + 0.5 * length * np.cos(ego.heading), ego.y + 0.5 * length * np.sin(ego.heading)
            angle = (90.0 - np.degrees(ego.heading)) % 360.0
            try:
                ls.vehicle.moveToXY(name, "", -1, float(fx), float(fy), float(angle), keepRoute=2)
                ls.vehicle.setSpeed(name, float(ego.v))
            except Exception as e:
                raise EgoLost(f"sumo could not place the ego: {e}") from None
        ls.simulationStep()
        self.t += 1
        snap = self.session.snapshot(self.t)
        if name not in snap.actors:
            raise EgoLost(f"{name} left the simulation")
        if ego is not None:  # the world holds the ego where the bicycle put it, not SUMO's lane-mapped pose
            snap.actors[name] = (ego.x, ego.y, ego.heading, ego.v, int(ObjectType.VEHICLE), *self.ego_size[:2])
        self._write(self.t, snap)

    def close(self) -> None:
        pass


__all__ = ["CATALOGUE", "SumoScene", "SumoSession", "SumoSim", "catalogue"]
