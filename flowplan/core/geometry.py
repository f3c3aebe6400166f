"""Plane geometry shared by features, metrics and drawing (numpy, float64)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def wrap_angle(a):
    """Radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def box_corners(xy, heading, length, width) -> np.ndarray:
    """(..., 4, 2) corners of oriented boxes centred at ``xy`` (..., 2), counter-clockwise
    from the front left: front left, rear left, rear right, front right."""
    heading = np.asarray(heading, np.float64)
    c, s = np.cos(heading), np.sin(heading)
    dx = np.stack([c, s], -1) * (np.asarray(length, np.float64) / 2)[..., None]
    dy = np.stack([-s, c], -1) * (np.asarray(width, np.float64) / 2)[..., None]
    xy = np.asarray(xy, np.float64)
    return np.stack([xy + dx + dy, xy - dx + dy, xy - dx - dy, xy + dx - dy], -2)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test of convex quads a, b (..., 4, 2) -> (...,) bool."""
    def axes(p):
        e = np.roll(p, -1, axis=-2) - p
        return np.stack([-e[..., 1], e[..., 0]], -1)  # (..., 4, 2) edge normals

    ax = np.concatenate([axes(a), axes(b)], -2)  # (..., 8, 2)
    pa = np.einsum("...kd,...pd->...kp", ax, a)
    pb = np.einsum("...kd,...pd->...kp", ax, b)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)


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
