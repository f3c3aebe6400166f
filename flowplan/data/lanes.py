"""Lane-graph queries on a scenario's map: the nearest lane to a pose, routes along lane
centre lines, and arc-length geometry of a route (world frame, float64).

Used by the closed loop (the goal along the route, the IDM planner's centre line, the
driving-direction and drivable-area metrics); the learned planners never see a route.

Shapes: P lane points of all lanes concatenated, R route points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from flowplan.core.geometry import wrap_angle
from flowplan.data.types import MapFeatures

MPH = 0.44704  # m/s per mph
#: half the width of a lane where the map does not say (WOMD lanes have no width; US lanes are ~3.6 m)
LANE_HALF_WIDTH = 1.8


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
        lane_of_point = np.repeat(np.arange(len(lanes)), lanes.lengths())
        tan = np.zeros_like(pts)
        for i in range(len(lanes)):
            a, b = lanes.offsets[i], lanes.offsets[i + 1]
            if b - a >= 2:
                d = np.gradient(pts[a:b], axis=0)
                tan[a:b] = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        self.points, self.tangent, self.lane_of_point = pts, tan, lane_of_point
        self.heading = np.arctan2(tan[:, 1], tan[:, 0])
        self.tree = cKDTree(pts) if len(pts) else None

    @property
    def empty(self) -> bool:
        return self.tree is None

    def nearest(self, xy: np.ndarray, heading: float | None = None, *, max_dist: float = 5.0,
                max_heading: float = np.pi / 3, k: int = 16) -> int:
        """Index of the nearest lane point within ``max_dist`` (and, with ``heading``, whose
        direction is within ``max_heading``), or -1."""
        if self.tree is None:
            return -1
        dist, idx = self.tree.query(np.asarray(xy, np.float64), k=min(k, len(self.points)),
                                    distance_upper_bound=max_dist)
        dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
        for d, i in zip(dist, idx):
            if not np.isfinite(d):
                break
            if heading is None or abs(wrap_angle(self.heading[i] - heading)) <= max_heading:
                return int(i)
        return -1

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
        metres; at a fork the exit whose end is nearest ``toward`` (or the straightest)."""
        row = int(self.lane_of_point[point])
        start = point - int(self.lanes.offsets[row])
        out = [self.lane_points(row)[start:]]
        total = float(np.linalg.norm(np.diff(out[0], axis=0), axis=1).sum())
        seen = {row}
        while total < length:
            exits = [self.row_of_id[int(e)] for e in self.lanes.exit_lanes[row] if int(e) in self.row_of_id] \
                if len(self.lanes.exit_lanes) else []
            exits = [e for e in exits if e not in seen and len(self.lane_points(e)) >= 2]
            if not exits:
                break
            last = out[-1][-1]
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
    snapped = []
    for p, h in zip(path_xy, path_heading):
        i = index.nearest(p, float(h), max_dist=max_dist)
        if i >= 0:
            snapped.append(i)
        elif not snapped:
            return None
    if not snapped:
        return None
    pts = index.points[np.array(snapped)]
    # snapping can step back along a lane (points 1 m apart, a slow car); keep forward progress only
    keep = [0]
    for j in range(1, len(pts)):
        d = pts[j] - pts[keep[-1]]
        if float(d @ index.tangent[snapped[keep[-1]]]) > 0.5 or np.linalg.norm(d) > 2.5:
            keep.append(j)
    route = [pts[keep]]
    tail = index.extend(snapped[keep[-1]], extend_m)
    route.append(tail[1:])
    return Polyline.of(np.concatenate(route))


__all__ = ["LANE_HALF_WIDTH", "LaneIndex", "MPH", "Polyline", "route_along"]
