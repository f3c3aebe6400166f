"""Road networks: build them with SUMO, convert their map to WOMD kinds once.

A :class:`NetworkSpec` names a network (generated grid / spider / random, or a
real OSM-derived network shipped in the ``eclipse-sumo`` wheel). ``build``
runs ``netgenerate`` (+ ``netconvert`` to place traffic lights) and caches the
result by a hash of the spec and the SUMO version. ``extract_map`` converts
the SUMO network into a :class:`NetworkMap`: flat arrays of WOMD map features
(lane centrelines including junction-internal paths, road lines, road edges,
crosswalks, stop signs) plus the traffic-light link table, also cached.
``NetworkMap.crop`` cuts the features around a point into
:class:`~flowplan.data.types.MapFeatures` for one scenario.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from flowplan.data.sumo.convert import MPS_TO_MPH, offset_polyline, resample_polyline
from flowplan.data.types import (
    LaneType,
    Lanes,
    MapFeatures,
    MapKind,
    Polylines,
    Ragged,
    RoadEdgeType,
    RoadLineType,
    StopSigns,
)
from flowplan.core.errors import FlowplanError

KINDS = ("grid", "spider", "random", "town")
#: real OSM-derived networks inside the eclipse-sumo wheel (tools/game)
TOWN_NETS = {"town": "DRT/osm.net.xml"}


class SumoError(FlowplanError):
    """A SUMO tool failed (the message carries its stderr tail)."""


def sumo_home() -> Path:
    try:
        import sumo  # the eclipse-sumo wheel
    except ImportError as e:  # pragma: no cover - dependency
        raise FlowplanError("eclipse-sumo is not installed: pip install eclipse-sumo") from e
    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str) -> str:
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise FlowplanError(f"SUMO tool {name} not found in {path.parent}")
    return str(path)


def sumo_version() -> str:
    import sumo

    return getattr(sumo, "__version__", "unknown")


def run_tool(cmd: list[str], what: str, timeout: float = 300) -> None:
    """Run a SUMO tool; a failure or a hang becomes a :class:`SumoError`."""
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        raise SumoError(f"{what}: timed out after {timeout:.0f} s") from None
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-3:]
        raise SumoError(f"{what} failed (exit {r.returncode}): {' | '.join(tail)}")


@dataclass(frozen=True)
class NetworkSpec:
    """One road network. ``kind`` in :data:`KINDS`; the rest only for generated ones."""

    kind: str
    seed: int = 0
    lanes: int = 2  # max lanes per direction (1-4); random per edge if random_lanes
    random_lanes: bool = True
    size: int = 4  # grid junctions per side / spider circles / random iterations scale
    block: float = 160.0  # grid block length / spider radius step / random min distance
    tls_share: float = 0.6  # share of >= 3-way junctions with traffic lights (rest: stop signs)
    allway_stop_share: float = 0.3  # of the stop-controlled ones, all-way stop
    turn_lanes: int = 1

    def key(self) -> str:
        blob = json.dumps({"spec": asdict(self), "sumo": sumo_version(), "v": 9}, sort_keys=True)
        return f"{self.kind}-{hashlib.sha1(blob.encode()).hexdigest()[:12]}"

    @staticmethod
    def variant(kind: str, seed: int) -> "NetworkSpec":
        """A seeded variant of ``kind``: lane counts, sizes and control mix drawn from ``seed``."""
        if kind not in KINDS:
            raise FlowplanError(f"unknown network kind {kind!r}; choose from {', '.join(KINDS)}")
        if kind == "town":
            return NetworkSpec("town", seed=0, lanes=0, random_lanes=False, size=0, block=0, tls_share=0,
                               allway_stop_share=0, turn_lanes=0)
        rng = np.random.default_rng([seed, KINDS.index(kind)])
        return NetworkSpec(
            kind=kind,
            seed=int(seed),
            lanes=int(rng.integers(1, 5)),
            random_lanes=bool(rng.random() < 0.7),
            size=int(rng.integers(3, 5)) if kind != "random" else int(rng.integers(25, 45)),
            block=float(rng.choice([120.0, 150.0, 180.0])) if kind != "random" else float(rng.choice([90.0, 120.0])),
            tls_share=float(rng.uniform(0.4, 0.8)),
            allway_stop_share=float(rng.uniform(0.2, 0.5)),
            turn_lanes=int(rng.integers(0, 2)),
        )


def build(spec: NetworkSpec, cache_dir: Path) -> Path:
    """Build (or reuse from ``cache_dir``) the ``.net.xml`` of ``spec``."""
    out_dir = Path(cache_dir) / spec.key()
    net = out_dir / "net.net.xml"
    if net.exists():
        return net
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / f".build-{os.getpid()}"
    tmp.mkdir(exist_ok=True)
    try:
        if spec.kind in TOWN_NETS:
            src = sumo_home() / "tools" / "game" / TOWN_NETS[spec.kind]
            if not src.exists():
                raise SumoError(f"real network {src} missing from the eclipse-sumo wheel")
            _cut_town(src, tmp / "net.net.xml")
        else:
            _generate(spec, tmp)
        os.replace(tmp / "net.net.xml", net)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return net


def _cut_town(src: Path, out: Path, half: float = 550.0) -> None:
    """Keep the ~1.1 km square around the median traffic light of a real network:
    the busy centre of the town, small enough to simulate quickly."""
    import sumolib

    net = sumolib.net.readNet(str(src))
    xy = np.array([n.getCoord() for n in net.getNodes() if n.getType().startswith("traffic_light")])
    if len(xy) == 0:
        shutil.copyfile(src, out)
        return
    cx, cy = np.median(xy, axis=0)
    box = f"{cx - half:.1f},{cy - half:.1f},{cx + half:.1f},{cy + half:.1f}"
    run_tool([sumo_binary("netconvert"), "-s", str(src), "--keep-edges.in-boundary", box,
              "--keep-edges.components", "1", "--no-warnings", "true", "-o", str(out)], f"netconvert cut {src.name}")


def _generate(spec: NetworkSpec, tmp: Path) -> None:
    raw = tmp / "raw.net.xml"
    common = ["--seed", str(spec.seed), "--no-turnarounds", "true", "-L", str(max(1, min(spec.lanes, 4))),
              "--default.lanewidth", "3.4", "-j", "priority_stop", "--sidewalks.guess", "true",
              "--no-warnings", "true", "--default.speed", "13.89"]
    if spec.random_lanes:
        common.append("--random-lanenumber")
    if spec.turn_lanes:
        common += ["--turn-lanes", str(spec.turn_lanes), "--turn-lanes.length", "30"]
    if spec.kind == "grid":
        shape = ["--grid", "--grid.number", str(spec.size), "--grid.length", str(spec.block),
                 "--grid.attach-length", str(spec.block * 0.6)]
    elif spec.kind == "spider":
        shape = ["--spider", "--spider.arm-number", str(4 + spec.size), "--spider.circle-number", str(spec.size),
                 "--spider.space-radius", str(spec.block * 0.7), "--spider.omit-center", "true"]
    else:
        shape = ["--rand", "--rand.iterations", str(spec.size), "--rand.min-distance", str(spec.block),
                 "--rand.max-distance", str(spec.block * 2.2), "--rand.min-angle", "60", "--rand.grid",
                 "--rand.connectivity", "0.9"]
    run_tool([sumo_binary("netgenerate"), *shape, *common, "-o", str(raw)], f"netgenerate {spec.key()}")
    # choose signalised and all-way-stop junctions among those with >= 3 approaches (seeded)
    import sumolib

    n = sumolib.net.readNet(str(raw))
    big = sorted(x.getID() for x in n.getNodes() if len(x.getIncoming()) >= 3)
    rng = np.random.default_rng([spec.seed, 99])
    tls = [j for j in big if rng.random() < spec.tls_share]
    rest = [j for j in big if j not in tls]
    allway = [j for j in rest if rng.random() < spec.allway_stop_share]
    cmd = [sumo_binary("netconvert"), "-s", str(raw), "--crossings.guess", "true", "--no-warnings", "true",
           "--tls.default-type", "static", "--tls.left-green.time", "6", "--tls.green.time", "18", "-o", str(tmp / "net.net.xml")]
    if tls:
        cmd += ["--tls.set", ",".join(tls)]
    if allway:
        # a plain-xml node patch changes the type of existing nodes
        nod = tmp / "allway.nod.xml"
        nod.write_text("<nodes>\n" + "".join(f'  <node id="{j}" type="allway_stop"/>\n' for j in allway)
                       + "</nodes>\n")
        cmd += ["-n", str(nod)]
    run_tool(cmd, f"netconvert {spec.key()}")


# ------------------------------------------------------------- map extraction


@dataclass(frozen=True)
class NetworkMap:
    """All map features of one network as flat arrays (network coordinates).

    F features: kind (F,) int8 :class:`MapKind`; type (F,) int16 sub-type;
    speed_mph (F,) float32 (lanes); interpolating (F,) bool (lanes);
    offsets (F + 1,) int64 into points (P, 3) float64; entry / exit: Ragged
    over F of feature ids (lanes); stop_lanes: Ragged over F (stop signs).
    Feature id = index. lane_names: (F,) SUMO lane id ('' for non-lanes).
    Traffic-light links K: link_tls (K,) int32 index into tls_ids,
    link_index (K,) int32 position in the TLS state string, link_feature
    (K,) int64 controlled lane feature, link_stop (K, 3) stop point.
    Normal edges E (for demand): edge_names (E,), edge_mid (E, 2), edge_lane_km
    (E,) road lane length in km, edge_fringe (E,) bool (at the network
    border), edge_origin / edge_dest (E,) bool a car trip may start / end
    there (routable through the largest strongly connected part of the road
    graph), edge_walk (E,) bool has a sidewalk.
    """

    kind: np.ndarray
    type: np.ndarray
    speed_mph: np.ndarray
    interpolating: np.ndarray
    offsets: np.ndarray
    points: np.ndarray
    entry: Ragged
    exit: Ragged
    stop_lanes: Ragged
    lane_names: np.ndarray
    tls_ids: np.ndarray
    link_tls: np.ndarray
    link_index: np.ndarray
    link_feature: np.ndarray
    link_stop: np.ndarray
    edge_names: np.ndarray
    edge_mid: np.ndarray
    edge_lane_km: np.ndarray
    edge_fringe: np.ndarray
    edge_origin: np.ndarray
    edge_dest: np.ndarray
    edge_walk: np.ndarray

    @property
    def num_features(self) -> int:
        return int(self.kind.shape[0])

    def save(self, path: Path) -> None:
        arrays = {}
        for name, value in self.__dict__.items():
            if isinstance(value, Ragged):
                arrays[f"{name}__values"], arrays[f"{name}__offsets"] = value.values, value.offsets
            else:
                arrays[name] = value
        tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
        np.savez(tmp, **arrays)
        os.replace(tmp, path)

    @staticmethod
    def load(path: Path) -> "NetworkMap":
        with np.load(path, allow_pickle=False) as z:
            kw = {}
            for name in NetworkMap.__dataclass_fields__:
                if f"{name}__values" in z:
                    kw[name] = Ragged(z[f"{name}__values"], z[f"{name}__offsets"])
                else:
                    kw[name] = z[name]
        return NetworkMap(**kw)

    def _grid(self):
        """Points bucketed in 50 m cells (built lazily, once per map)."""
        g = self.__dict__.get("_grid_cache")
        if g is None:
            cell = 50.0
            ij = np.floor(self.points[:, :2] / cell).astype(np.int64)
            key = ij[:, 0] * 1_000_003 + ij[:, 1]
            order = np.argsort(key, kind="stable")
            g = (cell, key[order], order, np.repeat(np.arange(self.num_features), np.diff(self.offsets)))
            object.__setattr__(self, "_grid_cache", g)
        return g

    def crop(self, centre: np.ndarray, radius: float, offset: np.ndarray) -> MapFeatures:
        """Features within ``radius`` of ``centre`` (network coords), shifted by ``offset``.

        Polylines keep only their points inside the radius (a feature needs
        >= 2 such points); crosswalk polygons and stop signs are kept whole
        when any point is inside.
        """
        cell, keys, order, feat_of_point = self._grid()
        lo = np.floor((np.asarray(centre[:2]) - radius) / cell).astype(np.int64)
        hi = np.floor((np.asarray(centre[:2]) + radius) / cell).astype(np.int64)
        cand = []
        for i in range(lo[0], hi[0] + 1):
            a = np.searchsorted(keys, i * 1_000_003 + lo[1])
            b = np.searchsorted(keys, i * 1_000_003 + hi[1], side="right")
            cand.append(order[a:b])
        cand = np.sort(np.concatenate(cand)) if cand else np.zeros(0, np.int64)
        pts = self.points[cand]
        d2 = (pts[:, 0] - centre[0]) ** 2 + (pts[:, 1] - centre[1]) ** 2
        inside_pts = cand[d2 <= radius * radius]
        hits = np.bincount(feat_of_point[inside_pts], minlength=self.num_features)
        whole = (self.kind == MapKind.CROSSWALK) | (self.kind == MapKind.STOP_SIGN)
        keep_feat = np.where(whole, hits >= 1, hits >= 2)
        kept_ids = np.nonzero(keep_feat)[0]
        # points kept: inside points of kept polylines + all points of kept whole features
        part = inside_pts[keep_feat[feat_of_point[inside_pts]] & ~whole[feat_of_point[inside_pts]]]
        whole_ids = kept_ids[whole[kept_ids]]
        whole_pts = np.concatenate([np.arange(self.offsets[f], self.offsets[f + 1]) for f in whole_ids]) \
            if len(whole_ids) else np.zeros(0, np.int64)
        sel_pts = np.sort(np.concatenate([part, whole_pts]))
        sel_feat = feat_of_point[sel_pts]
        shifted = self.points[sel_pts] + offset

        def polylines(kind: MapKind) -> tuple[Polylines, np.ndarray]:
            ids = kept_ids[self.kind[kept_ids] == kind]
            m = self.kind[sel_feat] == kind
            counts = np.bincount(sel_feat[m], minlength=self.num_features)[ids]
            offsets = np.zeros(len(ids) + 1, np.int64)
            np.cumsum(counts, out=offsets[1:])
            return Polylines(ids.astype(np.int64), self.type[ids].astype(np.int16), shifted[m], offsets), ids

        def ragged_subset(r: Ragged, ids: np.ndarray, allowed: np.ndarray) -> Ragged:
            """Rows ``ids`` of ``r`` keeping only values in ``allowed`` (vectorised)."""
            lens = r.offsets[ids + 1] - r.offsets[ids]
            idx = np.repeat(r.offsets[ids], lens) + (np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens))
            vals = r.values[idx]
            ok = np.isin(vals, allowed)
            row = np.repeat(np.arange(len(ids)), lens)
            offsets = np.zeros(len(ids) + 1, np.int64)
            np.cumsum(np.bincount(row[ok], minlength=len(ids)), out=offsets[1:])
            return Ragged(vals[ok].astype(np.int64), offsets)

        lane_p, lane_ids = polylines(MapKind.LANE)
        lanes = Lanes(lane_p.feature_id, lane_p.type, lane_p.points, lane_p.offsets,
                      speed_limit_mph=self.speed_mph[lane_ids].astype(np.float32),
                      interpolating=self.interpolating[lane_ids].astype(bool),
                      entry_lanes=ragged_subset(self.entry, lane_ids, lane_ids),
                      exit_lanes=ragged_subset(self.exit, lane_ids, lane_ids))
        stop_ids = kept_ids[self.kind[kept_ids] == MapKind.STOP_SIGN]
        stop_signs = StopSigns(stop_ids.astype(np.int64), self.points[self.offsets[stop_ids]].reshape(-1, 3) + offset,
                               ragged_subset(self.stop_lanes, stop_ids, lane_ids))
        empty = Polylines.empty()
        return MapFeatures(
            lanes=lanes,
            road_lines=polylines(MapKind.ROAD_LINE)[0],
            road_edges=polylines(MapKind.ROAD_EDGE)[0],
            crosswalks=polylines(MapKind.CROSSWALK)[0],
            speed_bumps=empty,
            driveways=empty,
            stop_signs=stop_signs,
        )


#: the conversion's version, in the cache's name (2: left road edges wound with the road on their left)
MAP_VERSION = 2


def extract_map(net_path: Path, spacing: float = 1.0) -> NetworkMap:
    """Convert a SUMO network into WOMD map kinds (cached next to the net file)."""
    cache = Path(net_path).with_name(f"map-v{MAP_VERSION}-{spacing:g}.npz")
    if cache.exists():
        return NetworkMap.load(cache)
    m = _extract(Path(net_path), spacing)
    m.save(cache)
    return m


def _is_road(lane) -> bool:
    return lane.allows("passenger") or lane.allows("bus") or lane.allows("truck")


def _extract(net_path: Path, spacing: float) -> NetworkMap:
    import sumolib

    net = sumolib.net.readNet(str(net_path), withInternal=True, withPedestrianConnections=True)
    feats: list[dict] = []
    lane_fid: dict[str, int] = {}

    def add(kind: MapKind, pts, typ=0, **extra) -> int:
        fid = len(feats)
        pts = np.asarray(pts, np.float64)
        if pts.shape[1] == 2:
            pts = np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)
        if kind in (MapKind.LANE, MapKind.ROAD_LINE, MapKind.ROAD_EDGE):
            pts = resample_polyline(pts, spacing)
        feats.append(dict(kind=kind, type=typ, points=pts, **extra))
        return fid

    edges = sorted(net.getEdges(), key=lambda e: e.getID())
    # lane centrelines: normal and junction-internal lanes that vehicles use
    for e in edges:
        if e.getFunction() not in ("", "normal", "internal"):
            continue
        internal = e.getFunction() == "internal"
        for lane in e.getLanes():
            if not _is_road(lane) or len(lane.getShape()) < 2:
                continue
            speed = lane.getSpeed()
            typ = LaneType.FREEWAY if speed >= 25 else LaneType.SURFACE_STREET
            lane_fid[lane.getID()] = add(MapKind.LANE, lane.getShape(), int(typ), speed=speed * MPS_TO_MPH,
                                         interp=internal, name=lane.getID())
    # connectivity (lane -> via internal lane -> lane) from every connection
    exits: dict[int, set] = {}
    entries: dict[int, set] = {}
    right_turn_vias = []
    for e in edges:
        for lane in e.getLanes():
            a = lane_fid.get(lane.getID())
            if a is None:
                continue
            for c in lane.getOutgoing():
                nxt = c.getViaLaneID() or c.getToLane().getID()
                b = lane_fid.get(nxt)
                if b is None:
                    continue
                exits.setdefault(a, set()).add(b)
                entries.setdefault(b, set()).add(a)
                if c.getViaLaneID() and c.getDirection() == "r" and _outermost(lane) and _outermost(c.getToLane()):
                    right_turn_vias.append(c.getViaLaneID())
    # road lines and road edges along normal edges
    for e in edges:
        if e.getFunction() not in ("", "normal"):
            continue
        road = [l for l in e.getLanes() if _is_road(l)]
        if not road:
            continue
        for lo, hi in zip(road[:-1], road[1:]):
            add(MapKind.ROAD_LINE, offset_polyline(np.array(lo.getShape()), lo.getWidth() / 2),
                int(RoadLineType.BROKEN_SINGLE_WHITE))
        right, left = road[0], road[-1]
        add(MapKind.ROAD_EDGE, offset_polyline(np.array(right.getShape()), -right.getWidth() / 2),
            int(RoadEdgeType.BOUNDARY))
        opposite = [o for o in e.getToNode().getOutgoing() if o.getToNode() == e.getFromNode()
                    and o.getFunction() in ("", "normal")]
        if opposite:
            if e.getID() < opposite[0].getID():  # one centre line per road
                add(MapKind.ROAD_LINE, offset_polyline(np.array(left.getShape()), left.getWidth() / 2),
                    int(RoadLineType.SOLID_DOUBLE_YELLOW))
        else:  # reversed: WOMD winds road edges with the road on their left
            add(MapKind.ROAD_EDGE, offset_polyline(np.array(left.getShape()), left.getWidth() / 2)[::-1],
                int(RoadEdgeType.BOUNDARY))
    # kerb corners: right boundary of outermost right-turn paths through junctions
    for via in sorted(set(right_turn_vias)):
        lane = net.getLane(via)
        if len(lane.getShape()) >= 2:
            add(MapKind.ROAD_EDGE, offset_polyline(np.array(lane.getShape()), -lane.getWidth() / 2),
                int(RoadEdgeType.BOUNDARY))
    # crosswalks: rectangles around the crossing lanes
    for e in edges:
        if e.getFunction() != "crossing":
            continue
        for lane in e.getLanes():
            shape = np.array(lane.getShape())
            if len(shape) < 2:
                continue
            a, b = shape[0], shape[-1]
            left = offset_polyline(np.stack([a, b]), lane.getWidth() / 2)
            right = offset_polyline(np.stack([a, b]), -lane.getWidth() / 2)
            add(MapKind.CROSSWALK, np.stack([right[0], right[1], left[1], left[0]]))
    # stop signs: one per stop-controlled approach lane
    for node in sorted(net.getNodes(), key=lambda n: n.getID()):
        if node.getType() not in ("priority_stop", "allway_stop"):
            continue
        for e in sorted(node.getIncoming(), key=lambda x: x.getID()):
            if e.getFunction() not in ("", "normal"):
                continue
            for lane in e.getLanes():
                fid = lane_fid.get(lane.getID())
                if fid is None or not any(c.getState() in ("s", "w") for c in lane.getOutgoing()):
                    continue
                end = offset_polyline(np.array(lane.getShape())[-2:], -lane.getWidth() / 2 - 0.5)[-1]
                add(MapKind.STOP_SIGN, end[None, :2], controls=[fid])
    # traffic-light links: controlled lane = the internal path (or the approach lane)
    tls_ids = sorted(t.getID() for t in net.getTrafficLights())
    links = []
    for ti, tid in enumerate(tls_ids):
        for link_index, c in _tls_links(net, tid):
            controlled = lane_fid.get(c.getViaLaneID()) if c.getViaLaneID() else None
            controlled = controlled if controlled is not None else lane_fid.get(c.getFromLane().getID())
            if controlled is None:
                continue
            stop = np.array(c.getFromLane().getShape()[-1], np.float64)
            links.append((ti, link_index, controlled, stop[0], stop[1]))
    links.sort()
    edge_rows = []
    normal = [e for e in edges if e.getFunction() in ("", "normal")]
    succ = {e.getID(): sorted({c.getTo().getID() for l in e.getLanes() if l.allows("passenger")
                               for c in l.getOutgoing() if c.getTo().getFunction() in ("", "normal")})
            for e in normal}
    core = largest_strong_component(succ)
    pred: dict[str, set] = {}
    for a, bs in succ.items():
        for b in bs:
            pred.setdefault(b, set()).add(a)
    for e in normal:
        road = [l for l in e.getLanes() if _is_road(l) and l.allows("passenger")]
        walk = any(l.allows("pedestrian") for l in e.getLanes())
        if not road and not walk:
            continue
        shape = np.array(e.getShape())
        degree = min(len(e.getFromNode().getNeighboringNodes()), len(e.getToNode().getNeighboringNodes()))
        eid = e.getID()
        # trips must be routable: start where the core can be reached, end where it can be left to
        origin = bool(road) and (eid in core or any(b in core for b in succ.get(eid, ())))
        dest = bool(road) and (eid in core or any(a in core for a in pred.get(eid, ())))
        edge_rows.append((eid, shape[len(shape) // 2], sum(l.getLength() for l in road) / 1000.0,
                          degree <= 1, origin, dest, walk))
    return _pack(feats, exits, entries, tls_ids, links, edge_rows)


def largest_strong_component(succ: dict[str, list]) -> set:
    """The largest strongly connected set of a directed graph (iterative Kosaraju)."""
    order, seen = [], set()
    for root in succ:
        if root in seen:
            continue
        seen.add(root)
        stack = [(root, iter(succ.get(root, ())))]
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                order.append(node)
            elif nxt not in seen:
                seen.add(nxt)
                stack.append((nxt, iter(succ.get(nxt, ()))))
    pred: dict[str, list] = {}
    for a, bs in succ.items():
        for b in bs:
            pred.setdefault(b, []).append(a)
    comp, best = set(), set()
    assigned: set = set()
    for root in reversed(order):
        if root in assigned:
            continue
        comp = {root}
        assigned.add(root)
        stack = [root]
        while stack:
            for p in pred.get(stack.pop(), ()):
                if p not in assigned:
                    assigned.add(p)
                    comp.add(p)
                    stack.append(p)
        if len(comp) > len(best):
            best = comp
    return best


def _outermost(lane) -> bool:
    road = [l for l in lane.getEdge().getLanes() if _is_road(l)]
    return bool(road) and road[0].getID() == lane.getID()


def _tls_links(net, tid):
    """[(link index, connection)] of one traffic light."""
    out = []
    for in_lane, out_lane, link_index in net.getTLS(tid).getConnections():
        for c in in_lane.getOutgoing():
            if c.getToLane() == out_lane and c.getTLLinkIndex() == link_index:
                out.append((link_index, c))
    return out


def _pack(feats, exits, entries, tls_ids, links, edge_rows) -> NetworkMap:
    f = len(feats)
    lengths = np.array([len(x["points"]) for x in feats], np.int64)
    offsets = np.zeros(f + 1, np.int64)
    np.cumsum(lengths, out=offsets[1:])
    link = np.array(links, np.float64).reshape(-1, 5)
    return NetworkMap(
        kind=np.array([int(x["kind"]) for x in feats], np.int8),
        type=np.array([x["type"] for x in feats], np.int16),
        speed_mph=np.array([x.get("speed", 0.0) for x in feats], np.float32),
        interpolating=np.array([x.get("interp", False) for x in feats], bool),
        offsets=offsets,
        points=np.concatenate([x["points"] for x in feats]) if feats else np.zeros((0, 3)),
        entry=Ragged.from_lists([sorted(entries.get(i, ())) for i in range(f)]),
        exit=Ragged.from_lists([sorted(exits.get(i, ())) for i in range(f)]),
        stop_lanes=Ragged.from_lists([x.get("controls", []) for x in feats]),
        lane_names=np.array([x.get("name", "") for x in feats]),
        tls_ids=np.array(tls_ids, dtype=str),
        link_tls=link[:, 0].astype(np.int32),
        link_index=link[:, 1].astype(np.int32),
        link_feature=link[:, 2].astype(np.int64),
        link_stop=np.concatenate([link[:, 3:5], np.zeros((len(link), 1))], axis=1),
        edge_names=np.array([r[0] for r in edge_rows], dtype=str),
        edge_mid=np.array([r[1] for r in edge_rows], np.float64).reshape(-1, 2),
        edge_lane_km=np.array([r[2] for r in edge_rows], np.float64),
        edge_fringe=np.array([r[3] for r in edge_rows], bool),
        edge_origin=np.array([r[4] for r in edge_rows], bool),
        edge_dest=np.array([r[5] for r in edge_rows], bool),
        edge_walk=np.array([r[6] for r in edge_rows], bool),
    )
