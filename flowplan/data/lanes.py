"""Lane-graph queries on a scenario's map: the nearest lane to a pose, routes along lane
centre lines, arc-length geometry of a route, and the road edges as boundaries of the
drivable area (world frame, float64).

Used by the features (the route a network sees: :func:`route_along` on the logged future in
training), the closed loop (the goal along the route, the IDM planner's centre line, the
driving-direction and drivable-area metrics) and the sample selector (``flowplan.planner.select``).

Shapes: P lane points of all lanes concatenated, R route points, E road-edge points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from flowplan.core.geometry import wrap_angle
from flowplan.data.types import MapFeatures

MPH = 0.44704  # m/s per mph
#: half the width of a lane where the map does not say (WOMD lanes have no width; US lanes are ~3.6 m)
LANE_HALF_WIDTH = 1.8
#: metres between a lane's end and its exit lane's start beyond which the two do not connect
MAX_LANE_GAP = 5.0


def _segment_d2(p: np.ndarray, a: np.ndarray, ab: np.ndarray, l2: np.ndarray) -> np.ndarray:
    """(..., S) squared distances from points p (..., 1, 2) to segments a + [0, 1] ab (..., S, 2)."""
    ap = p - a
    t = np.clip((ap * ab).sum(-1) / l2, 0.0, 1.0)
    return ((ap - t[..., None] * ab) ** 2).sum(-1)


def _nearest_segments(p: np.ndarray, a: np.ndarray, ab: np.ndarray, l2: np.ndarray, chunk: int,
                      k: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """(N,) index of each point's nearest segment and the distance to it. Candidates are the k
    segments with the nearest middles; a point whose answer they cannot prove (a segment outside
    them could still be nearer: its middle lies no nearer than the k-th one's, its nearest point
    at most half the longest segment closer) is searched over every segment."""
    s = len(a)
    best, dist = np.empty(len(p), np.int64), np.empty(len(p))
    todo = np.arange(len(p))
    if s > 2 * k:
        r_k, cand = cKDTree(a + 0.5 * ab).query(p, k=k)
        d2 = _segment_d2(p[:, None], a[cand], ab[cand], l2[cand])
        j = np.argmin(d2, axis=1)
        best, dist = cand[np.arange(len(p)), j], np.sqrt(d2[np.arange(len(p)), j])
        todo = np.nonzero(dist > r_k[:, -1] - 0.5 * np.sqrt(l2.max()))[0]
    rows = max(1, chunk // s)
    for i in range(0, len(todo), rows):
        q = todo[i:i + rows]
        d2 = _segment_d2(p[q, None], a[None], ab[None], l2[None])
        best[q] = np.argmin(d2, axis=1)
        dist[q] = np.sqrt(d2[np.arange(len(q)), best[q]])
    return best, dist


def signed_distance_to_boundary(points: np.ndarray, xy: np.ndarray, polyline: np.ndarray,
                                chunk: int = 2_000_000) -> np.ndarray:
    """Signed distance (N,) from points (N, 2) to the nearest segment of boundary polylines:
    negative on a segment's left (port) side -- inside -- positive on its right.

    ``xy`` (E, 2) are the polylines' points concatenated and ``polyline`` (E,) the polyline
    of each point: consecutive points of one polyline form its segments, and one of three or
    more segments whose ends lie within 1 m of each other is closed. Where the nearest point of the nearest segment is
    one of its ends, the side is decided by that vertex's two segments: outside either where
    the boundary turns left there (locally convex), outside both where it turns right (the
    sign rule of Waymax's and WOSAC's offroad distance). Beyond the free end of an open
    polyline nothing is bounded (a gap in the boundary, a junction's mouth): inside there.
    +inf without a segment.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    polyline = np.asarray(polyline)
    start = np.nonzero((polyline[:-1] == polyline[1:]) & (np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-9))[0]
    if not len(start) or not len(p):
        return np.full(len(p), np.inf)
    a, ab = xy[start], xy[start + 1] - xy[start]
    s = len(start)
    prev, nxt = np.arange(s) - 1, np.arange(s) + 1
    prev[0], nxt[-1] = -1, -1
    prev[1:][start[1:] != start[:-1] + 1] = -1  # a segment whose start is not the last one's end
    nxt[:-1][start[1:] != start[:-1] + 1] = -1
    first = np.nonzero(prev < 0)[0]
    last = np.r_[first[1:] - 1, s - 1]
    closed = (np.linalg.norm(a[first] - (a[last] + ab[last]), axis=1) < 1.0) & (last - first >= 2)
    prev[first[closed]], nxt[last[closed]] = last[closed], first[closed]
    l2 = (ab ** 2).sum(1)
    best, dist = _nearest_segments(p, a, ab, l2, chunk)

    def side(seg, q):  # +1 where points q lie right of segments seg, -1 left, 0 on the line
        d = q - a[seg]
        return np.sign(ab[seg, 1] * d[:, 0] - ab[seg, 0] * d[:, 1])

    n = side(best, p)
    t = ((p - a[best]) * ab[best]).sum(-1) / l2[best]
    for before, other in ((True, prev[best]), (False, nxt[best])):
        beyond = (t < 0.0) if before else (t > 1.0)
        n[beyond & (other < 0)] = -1.0
        m = beyond & (other >= 0)
        if m.any():
            o, b = other[m], best[m]
            u, v = (o, b) if before else (b, o)  # the vertex's incoming and outgoing segments
            convex = (ab[u, 0] * ab[v, 1] - ab[u, 1] * ab[v, 0]) > 0.0
            no = side(o, p[m])
            n[m] = np.where(convex, np.maximum(n[m], no), np.minimum(n[m], no))
    return n * dist


@dataclass(frozen=True)
class Polyline:
    """A route centre line: xy (R, 2) world, s (R,) arc length from the first point."""

    xy: np.ndarray
    s: np.ndarray

    @staticmethod
    def of(xy: np.ndarray, spacing: float = 1.0) -> "Polyline":
        """Resampled at ``spacing`` metres, repeated points dropped; a single point stays a point."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        if len(xy) > 1:
            keep = np.r_[True, np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-6]
            xy = xy[keep]
        if len(xy) < 2:
            return Polyline(xy.copy(), np.zeros(len(xy)))
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))]
        n = max(2, int(np.ceil(s[-1] / spacing)) + 1)
        q = np.linspace(0.0, s[-1], n)
        out = np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], 1)
        return Polyline(out, q)

    @property
    def length(self) -> float:
        return float(self.s[-1]) if len(self.s) else 0.0

    def tangent(self) -> np.ndarray:
        """(R, 2) unit tangents (the first segment's for a single point: +x)."""
        if len(self.xy) < 2:
            return np.tile([1.0, 0.0], (len(self.xy), 1))
        d = np.gradient(self.xy, axis=0)
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)

    def _headings(self) -> np.ndarray:
        """(R,) unwrapped tangent headings, computed once (``at`` runs several times a tick)."""
        h = self.__dict__.get("_heading_cache")
        if h is None:
            t = self.tangent()
            h = np.unwrap(np.arctan2(t[:, 1], t[:, 0]))
            object.__setattr__(self, "_heading_cache", h)
        return h

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Arc length s (...,) and signed lateral offset d (...,) (left positive) of points
        (..., 2) on the nearest segment."""
        p = np.asarray(xy, np.float64)
        shape = p.shape[:-1]
        p = p.reshape(-1, 2)
        if len(self.xy) < 2:
            return np.zeros(shape), (np.linalg.norm(p - self.xy[:1], axis=1) if len(self.xy) else np.zeros(len(p))
                                     ).reshape(shape)
        a, b = self.xy[:-1], self.xy[1:]
        ab = b - a
        L2 = np.maximum((ab ** 2).sum(1), 1e-12)
        ap = p[:, None, :] - a[None]
        u = np.clip((ap * ab[None]).sum(-1) / L2[None], 0.0, 1.0)
        near = a[None] + u[..., None] * ab[None]
        dist = np.linalg.norm(p[:, None, :] - near, axis=-1)
        k = np.argmin(dist, axis=1)
        rows = np.arange(len(p))
        s = self.s[k] + u[rows, k] * np.sqrt(L2[k])
        cross = ab[k, 0] * ap[rows, k, 1] - ab[k, 1] * ap[rows, k, 0]
        d = np.sign(cross) * dist[rows, k]
        return s.reshape(shape), d.reshape(shape)

    def at(self, s: np.ndarray, extrapolate: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Points (..., 2) and headings (...,) at arc lengths ``s``: clamped to the ends, or with
        ``extrapolate`` continued straight past the last point (a map cropped around the scene
        ends where the road does not)."""
        s = np.asarray(s, np.float64)
        over = np.maximum(s - self.length, 0.0) if extrapolate else np.zeros(s.shape)
        s = np.clip(s, 0.0, self.length)
        if len(self.xy) < 2:
            return np.broadcast_to(self.xy[0], s.shape + (2,)).copy(), np.zeros(s.shape)
        xy = np.stack([np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])], -1)
        heading = np.interp(s, self.s, self._headings())
        xy = xy + over[..., None] * np.stack([np.cos(heading), np.sin(heading)], -1)
        return xy, heading


class LaneIndex:
    """Nearest-lane queries over a map's lane centre lines (a k-d tree over their points)."""

    def __init__(self, map_features: MapFeatures):
        lanes = map_features.lanes
        self.lanes = lanes
        self.row_of_id = {int(f): i for i, f in enumerate(lanes.feature_id)}
        pts = lanes.points[:, :2].astype(np.float64)
        self.points, self.lane_of_point = pts, np.repeat(np.arange(len(lanes)), lanes.lengths())
        self.tree = cKDTree(pts) if len(pts) else None

    def tangent_at(self, i: np.ndarray) -> np.ndarray:
        """(..., 2) unit direction of the lane at point indices ``i``: np.gradient within the
        point's lane (central differences inside it, one-sided at its ends, zero for a lane of one
        point)."""
        i = np.asarray(i, np.int64)
        pts, lane, last = self.points, self.lane_of_point, len(self.points) - 1
        prv, nxt = np.maximum(i - 1, 0), np.minimum(i + 1, last)
        has_prev = (i > 0) & (lane[prv] == lane[i])
        has_next = (i < last) & (lane[nxt] == lane[i])
        a = np.where(has_prev, prv, i)
        b = np.where(has_next, nxt, i)
        d = pts[b] - pts[a]
        d = np.where((has_prev & has_next)[..., None], d / 2, d)
        return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)

    @cached_property
    def tangent(self) -> np.ndarray:
        """(P, 2) :meth:`tangent_at` of every lane point."""
        return self.tangent_at(np.arange(len(self.points)))

    @cached_property
    def heading(self) -> np.ndarray:
        """(P,) direction of the lane at every point (rad)."""
        return np.arctan2(self.tangent[:, 1], self.tangent[:, 0])

    @property
    def empty(self) -> bool:
        return self.tree is None

    def map_end(self) -> np.ndarray:
        """(P,) int8 where the map ends at a lane point (a cropped map; beyond it nothing can be
        judged): +1 at the last point of a lane none of whose exit lanes is in the map (the map
        ends ahead along the lane), -1 at the first point of a lane none of whose entry lanes is
        (it ends behind), 0 elsewhere."""
        lanes, end = self.lanes, np.zeros(len(self.points), np.int8)

        def inside(ragged, i):
            return len(ragged) and any(int(e) in self.row_of_id for e in ragged[i])

        for i in range(len(lanes)):
            a, b = int(lanes.offsets[i]), int(lanes.offsets[i + 1])
            if b - a >= 2:
                end[b - 1] = 0 if inside(lanes.exit_lanes, i) else 1
                end[a] = 0 if inside(lanes.entry_lanes, i) else -1
        return end

    def nearest(self, xy: np.ndarray, heading: float | None = None, *, max_dist: float = 5.0,
                max_heading: float = np.pi / 3, k: int = 16) -> int:
        """Index of the nearest lane point within ``max_dist`` (and, with ``heading``, whose
        direction is within ``max_heading``), or -1."""
        return int(self.nearest_many(np.asarray(xy, np.float64)[None], None if heading is None else np.array([heading]),
                                     max_dist=max_dist, max_heading=max_heading, k=k)[0])

    def nearest_many(self, xy: np.ndarray, heading: np.ndarray | None = None, *, max_dist: float = 5.0,
                     max_heading: float = np.pi / 3, k: int = 16) -> np.ndarray:
        """:meth:`nearest` of each of N points (N, 2) (headings (N,) or None) in one tree query: (N,) int."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        if self.tree is None or len(xy) == 0:
            return np.full(len(xy), -1, np.int64)
        kk = min(k, len(self.points))
        dist, idx = self.tree.query(xy, k=kk, distance_upper_bound=max_dist)
        dist, idx = dist.reshape(len(xy), kk), idx.reshape(len(xy), kk)
        ok = np.isfinite(dist)  # sorted by distance; misses (inf) come last
        if heading is not None:
            tan = self.tangent_at(np.where(ok, idx, 0))
            h = np.arctan2(tan[..., 1], tan[..., 0])
            ok &= np.abs(wrap_angle(h - np.asarray(heading, np.float64)[:, None])) <= max_heading
        first = ok.argmax(1)
        rows = np.arange(len(xy))
        return np.where(ok[rows, first], idx[rows, first], -1).astype(np.int64)

    def distance(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (...,) from points (..., 2) to the nearest lane point, and that point's index
        (-1 and inf where the map has no lanes)."""
        xy = np.asarray(xy, np.float64)
        if self.tree is None:
            return np.full(xy.shape[:-1], np.inf), np.full(xy.shape[:-1], -1)
        d, i = self.tree.query(xy)
        return d, i

    def lane_points(self, row: int) -> np.ndarray:
        lanes = self.lanes
        return lanes.points[lanes.offsets[row]: lanes.offsets[row + 1], :2].astype(np.float64)

    def speed_limit(self, point: np.ndarray) -> np.ndarray:
        """Speed limit in m/s of the lanes of point indices (0 where unknown)."""
        point = np.asarray(point)
        lim = self.lanes.speed_limit_mph
        if len(lim) == 0:
            return np.zeros(point.shape)
        return np.where(point >= 0, lim[self.lane_of_point[np.clip(point, 0, None)]] * MPH, 0.0)

    def extend(self, point: int, length: float, toward: np.ndarray | None = None) -> np.ndarray:
        """(R, 2) centre line from lane point ``point`` forward along exit lanes for ``length``
        metres; at a fork the exit whose end is nearest ``toward`` (or the straightest). Exits that
        start more than :data:`MAX_LANE_GAP` from the lane's end are not followed."""
        row = int(self.lane_of_point[point])
        start = point - int(self.lanes.offsets[row])
        out = [self.lane_points(row)[start:]]
        total = float(np.linalg.norm(np.diff(out[0], axis=0), axis=1).sum())
        seen = {row}
        while total < length:
            exits = [self.row_of_id[int(e)] for e in self.lanes.exit_lanes[row] if int(e) in self.row_of_id] \
                if len(self.lanes.exit_lanes) else []
            last = out[-1][-1]
            # an exit lane that starts away from this lane's end is a map error, not a continuation
            exits = [e for e in exits if e not in seen and len(self.lane_points(e)) >= 2
                     and float(np.linalg.norm(self.lane_points(e)[0] - last)) <= MAX_LANE_GAP]
            if not exits:
                break
            h_last = np.arctan2(*(out[-1][-1] - out[-1][-2])[::-1]) if len(out[-1]) >= 2 else 0.0

            def cost(e):
                p = self.lane_points(e)
                if toward is not None:
                    return float(np.linalg.norm(p - toward, axis=1).min())
                h_end = np.arctan2(*(p[-1] - p[-2])[::-1])
                return abs(float(wrap_angle(h_end - h_last))) + 0.01 * float(np.linalg.norm(p[0] - last))

            row = min(exits, key=cost)
            seen.add(row)
            pts = self.lane_points(row)
            out.append(pts)
            total += float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
        return np.concatenate(out)


def route_along(index: LaneIndex, path_xy: np.ndarray, path_heading: np.ndarray, extend_m: float = 150.0,
                max_dist: float = 4.0) -> Polyline | None:
    """The lane-graph route of a driven path (nuPlan's expert route, as lane centre lines): each
    path point snapped to its nearest heading-aligned lane, then extended ``extend_m`` metres
    along exit lanes from where the path ends. None when the path's start has no lane within
    ``max_dist`` (the scene cannot be driven on its map)."""
    near = index.nearest_many(path_xy, np.asarray(path_heading, np.float64), max_dist=max_dist)
    if len(near) == 0 or near[0] < 0:
        return None
    snapped = near[near >= 0].tolist()
    pts = index.points[np.array(snapped)]
    # snapping can step back along a lane (points 1 m apart, a slow car); keep forward progress only
    xy, tan = pts.tolist(), index.tangent_at(np.array(snapped)).tolist()
    keep = [0]
    for j in range(1, len(pts)):
        (x0, y0), (tx, ty) = xy[keep[-1]], tan[keep[-1]]
        dx, dy = xy[j][0] - x0, xy[j][1] - y0
        if dx * tx + dy * ty > 0.5 or math.hypot(dx, dy) > 2.5:
            keep.append(j)
    route = [pts[keep]]
    tail = index.extend(snapped[keep[-1]], extend_m)
    route.append(tail[1:])
    return Polyline.of(np.concatenate(route))


@dataclass(frozen=True)
class RoadEdges:
    """A map's road edges as boundaries of the drivable area, each oriented with the road on
    its left (WOMD's documented winding, which Waymax's and WOSAC's offroad distance reads).

    xy (E, 2) world points of all edges concatenated, repeated points dropped; polyline (E,)
    int64 the edge of each point (consecutive points of one edge form its segments).
    """

    xy: np.ndarray
    polyline: np.ndarray

    @staticmethod
    def of(map_features: MapFeatures, lanes: LaneIndex, reach: float = 10.0, join: float = 0.5,
           beside: float = 4.0, min_piece: float = 2.0) -> "RoadEdges":
        """The map's road edges, oriented by the lanes beside them rather than trusted.

        - Winding: an edge whose segments' nearest lane points (within ``reach`` m of their
          middles, weighted by length) lie mostly on its right is reversed -- converted sets
          do not all keep WOMD's; an edge with no lane near keeps its winding. A closed edge
          winds counter-clockwise around road (most lane points within ``reach`` m of it lie
          inside) and clockwise around an island.
        - Chaining: an edge that ends within ``join`` m of where another starts is chained to
          it (maps store a kerb's corner and its straight runs apart; the vertex between them
          decides which side of the corner is off the road), short switchbacks where pieces
          overlap removed.
        - Two-sided lines: a segment with lane points within ``beside`` m on both sides, or a
          lane point within 1 m, bounds nothing (a line drawn between two carriageways, a
          barrier between lanes) and is left out of an open edge, the edge split there; open
          pieces shorter than ``min_piece`` m go too (their side would reach across the road).
          Closed edges (islands) stay whole.
        """
        edges = map_features.road_edges
        parts = []
        for i in range(len(edges)):
            p = edges.polyline(i)[:, :2].astype(np.float64)
            if len(p) > 1:
                p = p[np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-6]]
            if len(p) < 2:
                continue
            if np.linalg.norm(p[0] - p[-1]) < 1.0 and len(p) >= 4:
                parts.append(_wound(p, lanes, reach))
                continue
            left = _share_left(p, ~_two_sided(p, lanes, beside), lanes, reach)
            parts.append(p[::-1] if left is not None and left < 0.5 else p)
        parts = [_untangled(q) for q in _chain(parts, join)]
        if not parts:
            return RoadEdges(np.zeros((0, 2)), np.zeros(0, np.int64))
        pieces = []
        for q in parts:
            if len(q) >= 4 and np.linalg.norm(q[0] - q[-1]) < 1.0:
                pieces.append(q)
                continue
            cut = _two_sided(q, lanes, beside)
            for run in np.split(np.arange(len(q)), np.nonzero(cut)[0] + 1):
                if len(run) >= 2 and _length(q[run]) >= min_piece:
                    pieces.append(q[run])
        if not pieces:
            return RoadEdges(np.zeros((0, 2)), np.zeros(0, np.int64))
        return RoadEdges(np.concatenate(pieces), np.repeat(np.arange(len(pieces)), [len(q) for q in pieces]))

    @property
    def empty(self) -> bool:
        return len(self.xy) == 0

    def near(self, points: np.ndarray, radius: float = 60.0) -> "RoadEdges":
        """The edges that come within ``radius`` m of any of ``points`` (N, 2) (a path, or one
        position), each whole: a point's signed distance stays the same wherever its nearest
        edge lies within ``radius`` of some given point."""
        if self.empty:
            return self
        p = np.asarray(points, np.float64).reshape(-1, 2)
        d = cKDTree(p[:: max(1, len(p) // 30)]).query(self.xy)[0]
        # a vertex stands for its segments: half the longer of its two segments is added
        seg = np.linalg.norm(np.diff(self.xy, axis=0), axis=1) * (np.diff(self.polyline) == 0)
        half = 0.5 * np.maximum(np.r_[0.0, seg], np.r_[seg, 0.0])
        keep = np.isin(self.polyline, np.unique(self.polyline[d < radius + half]))
        return RoadEdges(self.xy[keep], self.polyline[keep])

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """(...,) metres from points (..., 2) to the nearest edge: negative on the road side,
        positive beyond it; +inf without edges (:func:`signed_distance_to_boundary`)."""
        p = np.asarray(points, np.float64)
        return signed_distance_to_boundary(p.reshape(-1, 2), self.xy, self.polyline).reshape(p.shape[:-1])


def _chain(parts: list[np.ndarray], join: float) -> list[np.ndarray]:
    """Oriented polylines chained end to start where they meet within ``join`` m (greedy, in
    order; closed polylines stay alone)."""
    if len(parts) < 2:
        return parts
    starts = cKDTree(np.stack([p[0] for p in parts]))
    closed = [np.linalg.norm(p[0] - p[-1]) < 1.0 for p in parts]
    nxt, has_prev = {}, set()
    for i, p in enumerate(parts):
        if closed[i]:
            continue
        for j in starts.query_ball_point(p[-1], join):
            if j != i and not closed[j] and j not in has_prev:
                nxt[i] = j
                has_prev.add(j)
                break
    used: set[int] = set()

    def follow(i: int) -> list[np.ndarray]:
        chain, k = [parts[i]], i
        used.add(i)
        while k in nxt and nxt[k] not in used:
            k = nxt[k]
            used.add(k)
            chain.append(parts[k])
        return chain

    out = [_joined(follow(i)) for i in range(len(parts)) if i not in has_prev]
    for i in range(len(parts)):  # rings of open parts (every one has a predecessor)
        if i not in used:
            ring = follow(i)
            out.append(_joined(ring + [ring[0][:1]]))
    return out


def _joined(chain: list[np.ndarray]) -> np.ndarray:
    """Consecutive polylines as one, without the short backward step where one starts a little
    before the last one ends (the join's points dropped from the end of the earlier one)."""
    out = [chain[0]]
    for p in chain[1:]:
        last = out[-1]
        while len(last) >= 2 and float((p[0] - last[-1]) @ (last[-1] - last[-2])) < 0.0:
            last = last[:-1]
        out[-1] = last
        out.append(p[1:] if np.linalg.norm(p[0] - last[-1]) < 1e-6 else p)
    return np.concatenate(out)


def _wound(ring: np.ndarray, lanes: LaneIndex, reach: float) -> np.ndarray:
    """A closed polyline wound counter-clockwise if most lane points near it lie inside, else
    clockwise (as given with no lane point near)."""
    if lanes.empty:
        return ring
    near = np.unique(np.concatenate([np.asarray(n, np.int64) for n in lanes.tree.query_ball_point(ring, reach)]))
    if not len(near):
        return ring
    q = lanes.points[near]
    x0, y0, x1, y1 = ring[:-1, 0], ring[:-1, 1], ring[1:, 0], ring[1:, 1]
    crosses = ((y0[None] > q[:, 1:2]) != (y1[None] > q[:, 1:2])) & (
        q[:, :1] < x0[None] + (q[:, 1:2] - y0[None]) * (x1 - x0)[None] / np.where(y1 == y0, 1e-12, y1 - y0)[None])
    inside = crosses.sum(1) % 2 == 1
    area = 0.5 * float((x0 * y1 - x1 * y0).sum())
    ccw = inside.mean() > 0.5
    return ring if (area > 0) == ccw else ring[::-1]


def _untangled(p: np.ndarray, short: float = 1.0) -> np.ndarray:
    """The polyline without its short switchbacks: a point where the line turns back by more
    than 120 degrees next to a segment shorter than ``short`` m goes (joins of overlapping
    pieces; a reversed sliver would flip the side of the road)."""
    while len(p) >= 3:
        d = np.diff(p, axis=0)
        n = np.linalg.norm(d, axis=1)
        cos = (d[:-1] * d[1:]).sum(1) / np.maximum(n[:-1] * n[1:], 1e-12)
        bad = np.nonzero((cos < -0.5) & (np.minimum(n[:-1], n[1:]) < short))[0]
        if not len(bad):
            break
        p = np.delete(p, bad[0] + 1, axis=0)
    return p


def _length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _two_sided(p: np.ndarray, lanes: LaneIndex, beside: float) -> np.ndarray:
    """(S,) the polyline's segments with lane points within ``beside`` m of their middles on
    both sides, or a lane point within 1 m (a lane runs along the line)."""
    out = np.zeros(len(p) - 1, bool)
    if lanes.empty:
        return out
    mid, seg = 0.5 * (p[1:] + p[:-1]), np.diff(p, axis=0)
    for j, near in enumerate(lanes.tree.query_ball_point(mid, beside)):
        if near:
            rel = lanes.points[near] - mid[j]
            cross = seg[j, 0] * rel[:, 1] - seg[j, 1] * rel[:, 0]
            on_line = bool((np.hypot(rel[:, 0], rel[:, 1]) < 1.0).any())
            out[j] = on_line or bool((cross > 0).any() and (cross < 0).any())
    return out


def _share_left(p: np.ndarray, use: np.ndarray, lanes: LaneIndex, reach: float) -> float | None:
    """The length-weighted share of the polyline's segments ``use`` (S,) whose nearest lane
    point lies on their left (None: no such segment has a lane point within ``reach`` m)."""
    if lanes.empty or not use.any():
        return None
    mid, seg = 0.5 * (p[1:] + p[:-1])[use], np.diff(p, axis=0)[use]
    d, i = lanes.tree.query(mid, distance_upper_bound=reach)
    found = np.isfinite(d)
    if not found.any():
        return None
    rel = lanes.points[i[found]] - mid[found]
    left = seg[found, 0] * rel[:, 1] - seg[found, 1] * rel[:, 0] > 0
    w = np.linalg.norm(seg[found], axis=1)
    return float((w * left).sum() / max(w.sum(), 1e-9))


__all__ = ["LANE_HALF_WIDTH", "LaneIndex", "MPH", "Polyline", "RoadEdges", "route_along", "signed_distance_to_boundary"]
