"""Traffic demand and simulation: mixed traffic in SUMO, logged as flat arrays.

Demand: seeded random trips for vehicles (a type distribution of cars with
Krauss, IDM and EIDM car-following, vans, trucks, buses and bicycles) and for
pedestrians walking the sidewalks and crossings. Lane
changes take ``lane_change_s`` seconds (SUMO's default is a one-step jump),
and standing vehicles never move sideways (``lcMaxSpeedLatStanding=0``).

The simulation runs in-process with ``libsumo`` at 0.1 s steps; every actor's
state at every step is appended to a :class:`SimLog` (flat records sorted by
step). A vehicle that SUMO teleports out of a jam is absent from the log
while teleporting, so the gap makes every window that needs it invalid.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowplan.core.constants import DT
from flowplan.data.sumo.convert import front_to_centre, sumo_angle_to_heading
from flowplan.data.sumo.network import NetworkMap, SumoError
from flowplan.data.types import ObjectType

#: (id, vClass, probability, car-following model, length, width, height, extra attributes)
VEHICLE_TYPES = (
    ("car", "passenger", 0.40, "Krauss", 4.6, 1.9, 1.5, 'sigma="0.5"'),
    ("car_idm", "passenger", 0.22, "IDM", 4.4, 1.8, 1.5, ""),
    ("car_eidm", "passenger", 0.10, "EIDM", 4.8, 1.9, 1.6, ""),
    ("van", "delivery", 0.10, "IDM", 5.6, 2.1, 2.3, ""),
    ("truck", "truck", 0.06, "Krauss", 9.5, 2.5, 3.4, 'sigma="0.3"'),
    ("bus", "bus", 0.05, "IDM", 12.0, 2.55, 3.1, ""),
    ("bike", "bicycle", 0.07, "Krauss", 1.7, 0.65, 1.7, 'maxSpeed="6"'),
)
#: types that may be chosen as the self-driving car
SDC_TYPES = ("car", "car_idm", "car_eidm", "van")
#: a larger move within one 0.1 s step (> 150 km/h) is a teleport, not driving
MAX_STEP_M = 4.2


def _vtypes_xml() -> str:
    rows = []
    for tid, vclass, prob, cf, length, width, height, extra in VEHICLE_TYPES:
        rows.append(
            f'    <vType id="{tid}" vClass="{vclass}" probability="{prob}" carFollowModel="{cf}" '
            f'length="{length}" width="{width}" height="{height}" speedFactor="normc(1,0.1,0.6,1.4)" '
            f'lcMaxSpeedLatStanding="0" lcStrategic="1" lcCooperative="1" {extra}/>'
        )
    return '<additional>\n  <vTypeDistribution id="mix">\n' + "\n".join(rows) + "\n  </vTypeDistribution>\n" \
        '  <vType id="ped" vClass="pedestrian" length="0.5" width="0.6" height="1.75"/>\n</additional>\n'


@dataclass(frozen=True)
class DemandSpec:
    seed: int
    density: float = 80.0  # vehicles per hour per km of road (randomTrips --insertion-density)
    ped_period: float = 1.0  # s between pedestrian departures
    end_s: float = 300.0


def _pairs(rng, w_src: np.ndarray, w_dst: np.ndarray, mid: np.ndarray, n: int,
           min_dist: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` (origin, destination) edge pairs drawn by weight, at least ``min_dist`` apart."""
    src = rng.choice(len(w_src), size=3 * n + 10, p=w_src / w_src.sum())
    dst = rng.choice(len(w_dst), size=3 * n + 10, p=w_dst / w_dst.sum())
    ok = (src != dst) & (np.linalg.norm(mid[src] - mid[dst], axis=1) >= min_dist)
    return src[ok][:n], dst[ok][:n]


def make_demand(net: Path, work: Path, d: DemandSpec, netmap: NetworkMap) -> list[Path]:
    """Write seeded vehicle and pedestrian trips (+ the vType file); returns the files to load.

    Like SUMO's randomTrips.py (which we measured at ~0.5-2 s per call, a
    quarter of a job): Poisson departures at ``density`` vehicles per hour per
    km of road lane, origins and destinations weighted by lane length with
    border edges 5x as likely (through traffic), at least 150 m apart, and
    only where a route exists (see ``NetworkMap.edge_origin``): an unroutable
    trip would otherwise drive to the end of its first edge and wait there
    until SUMO teleports it, which we measured as the main source of
    stationary egos. SUMO routes each trip when it departs.
    """
    work.mkdir(parents=True, exist_ok=True)
    vtypes = work / "vtypes.add.xml"
    vtypes.write_text(_vtypes_xml())
    rng = np.random.default_rng([d.seed, 11])
    names, mid = netmap.edge_names, netmap.edge_mid
    weight = netmap.edge_lane_km * np.where(netmap.edge_fringe, 5.0, 1.0)
    w_src, w_dst = weight * netmap.edge_origin, weight * netmap.edge_dest
    rate = d.density * netmap.edge_lane_km[netmap.edge_origin | netmap.edge_dest].sum() / 3600.0
    veh = work / "veh.trips.xml"
    rows = ["<routes>"]
    if w_src.sum() > 0 and w_dst.sum() > 0 and rate > 0:
        n = int(rng.poisson(rate * d.end_s))
        src, dst = _pairs(rng, w_src, w_dst, mid, n, 150.0)
        times = np.sort(rng.uniform(0, d.end_s, len(src)))
        rows += [f'  <trip id="v{i}" type="mix" depart="{t:.1f}" from="{names[a]}" to="{names[b]}" '
                 f'departLane="best" departSpeed="max"/>' for i, (t, a, b) in enumerate(zip(times, src, dst))]
    veh.write_text("\n".join(rows + ["</routes>\n"]))
    ped = work / "ped.trips.xml"
    rows = ["<routes>"]
    walk_w = netmap.edge_walk.astype(float)
    if walk_w.sum() > 0:
        n = int(d.end_s / d.ped_period)
        src, dst = _pairs(rng, walk_w, walk_w, mid, n, 80.0)
        times = np.sort(rng.uniform(0, d.end_s, len(src)))
        rows += [f'  <person id="p{i}" type="ped" depart="{t:.1f}"><walk from="{names[a]}" to="{names[b]}"/>'
                 f"</person>" for i, (t, a, b) in enumerate(zip(times, src, dst))]
    ped.write_text("\n".join(rows + ["</routes>\n"]))
    return [vtypes, veh, ped]


@dataclass(frozen=True)
class SimLog:
    """What happened in one simulation, as flat records sorted by step.

    Actors (A): name (A,) str, object_type (A,) int8, vtype (A,) str,
    size (A, 3) float32 length/width/height, sdc_ok (A,) bool.
    Records (R): step (R,) int32, actor (R,) int32, x, y (R,) float64 box
    centre, heading (R,) float32 rad, speed (R,) float32 m/s, lane (R,) int32
    lane feature id of the NetworkMap (-1: unknown / pedestrian).
    TLS: tls_state (num_steps, S) uint8, the concatenated SUMO state strings
    of all traffic lights (``NetworkMap.tls_ids`` order); tls_offset (num_tls,)
    start of each light in a row. step_starts (num_steps + 1,) record offsets.
    """

    name: np.ndarray
    object_type: np.ndarray
    vtype: np.ndarray
    size: np.ndarray
    sdc_ok: np.ndarray
    step: np.ndarray
    actor: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    lane: np.ndarray
    tls_state: np.ndarray
    tls_offset: np.ndarray
    step_starts: np.ndarray
    teleports: int
    num_steps: int


def simulate(net: Path, demand_files: list[Path], netmap: NetworkMap, *, seed: int, end_s: float,
             lane_change_s: float = 3.0, gridlock_s: float = 90.0) -> SimLog:
    """Run SUMO for ``end_s`` seconds at 0.1 s and log every actor.

    Raises :class:`SumoError` on a SUMO failure or on gridlock (more than 85%
    of vehicles standing for ``gridlock_s`` seconds).
    """
    import libsumo as ls
    from traci import constants as tc

    vtypes, *routes = demand_files
    cmd = ["sumo", "-n", str(net), "-a", str(vtypes), "-r", ",".join(map(str, routes)), "--step-length", str(DT),
           "--seed", str(seed), "--no-step-log", "true", "--no-warnings", "true", "--lanechange.duration",
           str(lane_change_s), "--ignore-route-errors", "true", "--time-to-teleport", "45", "--end", str(end_s),
           "--collision.action", "warn", "--pedestrian.model", "striping", "--threads", "1",
           "--error-log", os.devnull]
    try:
        ls.start(cmd)
    except Exception as e:  # libsumo raises its own TraCIException
        raise SumoError(f"sumo failed to start on {net.name}: {e}") from None
    lane_code = {str(n): i for i, n in enumerate(netmap.lane_names) if n}
    veh_vars = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED, tc.VAR_LANE_ID]
    ped_vars = [tc.VAR_POSITION, tc.VAR_ANGLE, tc.VAR_SPEED]
    actors: dict[str, int] = {}
    a_type, a_vtype, a_size, a_sdc = [], [], [], []
    steps, ids, xs, ys, angles, speeds, lanes = [], [], [], [], [], [], []
    tls_rows = []
    tls_ids = [str(t) for t in netmap.tls_ids]
    teleports = 0
    tls_len: list[int] = []
    stand_since = None
    n_steps = int(round(end_s / DT))
    type_of = {"pedestrian": ObjectType.PEDESTRIAN, "bicycle": ObjectType.CYCLIST}

    def register(name: str, vtype: str, vclass: str, dims) -> int:
        actors[name] = len(a_type)
        a_type.append(int(type_of.get(vclass, ObjectType.VEHICLE)))
        a_vtype.append(vtype)
        a_size.append(dims)
        a_sdc.append(vtype in SDC_TYPES)
        return actors[name]

    def log_step(step: int, results: dict, lane_of) -> None:
        """Append one record per actor of a getAllSubscriptionResults() dict."""
        for name, d in results.items():
            pos = d[tc.VAR_POSITION]
            steps.append(step)
            ids.append(actors[name])
            xs.append(pos[0])
            ys.append(pos[1])
            angles.append(d[tc.VAR_ANGLE])
            speeds.append(d[tc.VAR_SPEED])
            lanes.append(lane_of(d))

    try:
        for step in range(n_steps):
            ls.simulationStep()
            for v in ls.simulation.getDepartedIDList():
                ls.vehicle.subscribe(v, veh_vars)
                vt = ls.vehicle.getTypeID(v)
                register(v, vt.split("@")[0], ls.vehicle.getVehicleClass(v),
                         (ls.vehicle.getLength(v), ls.vehicle.getWidth(v), ls.vehicle.getHeight(v)))
            for p in ls.simulation.getDepartedPersonIDList():
                ls.person.subscribe(p, ped_vars)
                register(p, "ped", "pedestrian", (ls.person.getLength(p), ls.person.getWidth(p), 1.75))
            teleports += ls.simulation.getStartingTeleportNumber()
            vres = ls.vehicle.getAllSubscriptionResults()
            log_step(step, vres, lambda d: lane_code.get(d[tc.VAR_LANE_ID], -1))
            log_step(step, ls.person.getAllSubscriptionResults(), lambda d: -1)
            standing = sum(d[tc.VAR_SPEED] < 0.1 for d in vres.values())
            row = [ls.trafficlight.getRedYellowGreenState(t) for t in tls_ids]
            if step == 0:
                tls_len = [len(r) for r in row]
            elif [len(r) for r in row] != tls_len:
                raise SumoError(f"traffic light state length changed at step {step} on {net.parent.name}")
            tls_rows.append("".join(row))
            if len(vres) > 20 and standing > 0.85 * len(vres):
                stand_since = step if stand_since is None else stand_since
                if (step - stand_since) * DT > gridlock_s:
                    raise SumoError(f"gridlock on {net.parent.name}: {standing} of {len(vres)} vehicles "
                                    f"standing for {gridlock_s:.0f} s at t={step / 10:.0f} s")
            else:
                stand_since = None
    except SumoError:
        raise
    except Exception as e:
        raise SumoError(f"sumo failed on {net.parent.name} at step {step}: {e}") from None
    finally:
        try:
            ls.close()
        except Exception:
            pass
    return _pack(actors, a_type, a_vtype, a_size, a_sdc, steps, ids, xs, ys, angles, speeds, lanes, tls_rows,
                 tls_len, teleports, n_steps)


def _pack(actors, a_type, a_vtype, a_size, a_sdc, steps, ids, xs, ys, angles, speeds, lanes, tls_rows, tls_len,
          teleports, n_steps) -> SimLog:
    size = np.array(a_size, np.float32).reshape(-1, 3)
    otype = np.array(a_type, np.int8)
    step = np.array(steps, np.int32)
    actor = np.array(ids, np.int32)
    heading = sumo_angle_to_heading(np.array(angles))
    length = size[actor, 0] if len(actor) else np.zeros(0)
    is_ped = otype[actor] == ObjectType.PEDESTRIAN if len(actor) else np.zeros(0, bool)
    cx, cy = front_to_centre(np.array(xs), np.array(ys), heading, np.where(is_ped, 0.0, length))
    # A teleport can move a vehicle far within one step, without a gap in the
    # log. Drop any record more than MAX_STEP_M from the same actor's previous
    # step, so the jump becomes a gap and no window uses it.
    # libsumo reports INVALID_DOUBLE_VALUE (-2**30) for some states (e.g. a person between stages):
    # never let such a record through as a position or a speed
    sp = np.asarray(speeds, np.float64)
    keep = np.isfinite(cx) & np.isfinite(cy) & (np.abs(cx) < 1e7) & (np.abs(cy) < 1e7) & (np.abs(sp) < 150)
    if len(step):
        order = np.lexsort((step, actor))
        order = order[keep[order]]  # jumps are measured between records that are themselves sane
        a_s, s_s = actor[order], step[order]
        jump = np.hypot(np.diff(cx[order]), np.diff(cy[order])) > MAX_STEP_M
        same = (a_s[1:] == a_s[:-1]) & (s_s[1:] == s_s[:-1] + 1)
        keep[order[1:][jump & same]] = False
    step, actor, cx, cy = step[keep], actor[keep], cx[keep], cy[keep]
    heading, speeds, lanes = heading[keep], np.asarray(speeds)[keep], np.asarray(lanes)[keep]
    # steps are appended in order, so records are sorted by step already
    step_starts = np.searchsorted(step, np.arange(n_steps + 1)).astype(np.int64)
    widths = [len(r) for r in tls_rows[:1]] or [0]
    tls_state = np.frombuffer("".join(tls_rows).encode("ascii"), np.uint8).reshape(n_steps, widths[0]) \
        if widths[0] else np.zeros((n_steps, 0), np.uint8)
    return SimLog(
        name=np.array(list(actors), dtype=str), object_type=otype, vtype=np.array(a_vtype, dtype=str), size=size,
        sdc_ok=np.array(a_sdc, bool), step=step, actor=actor, x=cx, y=cy, heading=heading.astype(np.float32),
        speed=np.array(speeds, np.float32), lane=np.array(lanes, np.int32), tls_state=tls_state,
        tls_offset=np.concatenate([[0], np.cumsum(tls_len)[:-1]]).astype(np.int64) if tls_len else np.zeros(0, np.int64),
        step_starts=step_starts, teleports=int(teleports),
        num_steps=n_steps,
    )
