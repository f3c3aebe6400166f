"""Lane geometry (flowplan.data.lanes): polyline projection in closed form, routes along the
lane graph."""

from __future__ import annotations

import numpy as np
import pytest

from flowplan.data.lanes import LaneIndex, Polyline, RoadEdges, route_along, signed_distance_to_boundary
from roads import straight_road


def test_polyline_projection_round_trip():
    line = Polyline.of(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))
    assert line.length == pytest.approx(20.0)
    s, d = line.project(np.array([[5.0, 1.0], [11.0, 5.0]]))
    assert s == pytest.approx([5.0, 15.0]) and d == pytest.approx([1.0, -1.0])  # left of the first leg, right of the second
    xy, h = line.at(np.array([15.0, 25.0]), extrapolate=True)
    assert xy[0] == pytest.approx([10.0, 5.0]) and xy[1] == pytest.approx([10.0, 15.0])
    assert h[1] == pytest.approx(np.pi / 2)


def test_route_follows_exit_lanes():
    index = LaneIndex(straight_road())
    path = np.stack([np.arange(0.0, 50.0, 5.0), np.full(10, 0.4)], 1)
    route = route_along(index, path, np.zeros(10), extend_m=250.0)
    assert route is not None and route.xy[-1, 0] == pytest.approx(399.0)  # through lane 1 into lane 2
    assert np.abs(route.xy[:, 1]).max() == 0.0
    assert route_along(index, path + [0.0, 20.0], np.zeros(10)) is None  # no lane within 4 m


def _edges(map_features):
    from flowplan.data.lanes import RoadEdges
    return RoadEdges.of(map_features, LaneIndex(map_features))


def test_road_edges_are_wound_with_the_road_on_their_left():
    # straight_road's two edges both run along +x: the one at y = +3.5 has the road on its right
    e = _edges(straight_road())
    d = e.signed_distance(np.array([[0.0, 0.0], [0.0, 4.0], [0.0, -4.0], [100.0, 3.0]]))
    assert np.allclose(d, [-3.5, 0.5, 0.5, -0.5])


def test_a_line_along_a_lane_or_between_lanes_bounds_nothing():
    import dataclasses
    from flowplan.data.types import Polylines
    m = straight_road()
    xs = np.arange(0.0, 50.0, 1.0)
    on_lane = np.stack([xs, np.full_like(xs, 0.5), np.zeros_like(xs)], 1)
    edges = Polylines(np.array([20], np.int64), np.ones(1, np.int16), on_lane, np.array([0, len(xs)], np.int64))
    e = _edges(dataclasses.replace(m, road_edges=edges))
    assert e.empty


def test_a_closed_edge_around_an_island_winds_clockwise():
    import dataclasses
    from flowplan.data.types import Polylines
    m = straight_road()
    # a 2 x 2 m island 2 m beside the lane, given counter-clockwise
    ring = np.array([[10, 2, 0], [12, 2, 0], [12, 4, 0], [10, 4, 0], [10, 2, 0]], float)
    edges = Polylines(np.array([20], np.int64), np.ones(1, np.int16), ring, np.array([0, 5], np.int64))
    e = _edges(dataclasses.replace(m, road_edges=edges))
    assert np.allclose(e.signed_distance(np.array([[11.0, 1.0], [11.0, 3.0]])), [-1.0, 1.0])


def test_map_end_marks_where_lanes_leave_the_map():
    end = LaneIndex(straight_road()).map_end()
    assert end[0] == -1 and end[-1] == 1 and (end[1:-1] == 0).all()  # lanes 1 -> 2: one start, one end


def test_road_edges_near_points_keep_the_signed_distance():
    import dataclasses
    from flowplan.data.types import Polylines
    m = straight_road()
    # beside the road's two edges, a far one and one of a single 200 m segment whose ends are far
    far = np.array([[0.0, 90.0, 0.0], [50.0, 90.0, 0.0], [-100.0, -6.0, 0.0], [100.0, -6.0, 0.0]])
    extra = Polylines(np.array([30, 31], np.int64), np.ones(2, np.int16), far, np.array([0, 2, 4], np.int64))
    both = Polylines(np.r_[m.road_edges.feature_id, extra.feature_id], np.r_[m.road_edges.type, extra.type],
                     np.concatenate([m.road_edges.points, far]), np.r_[m.road_edges.offsets, m.road_edges.offsets[-1] + [2, 4]])
    e = RoadEdges.of(dataclasses.replace(m, road_edges=both), LaneIndex(m))
    near = e.near(np.array([[0.0, 0.0]]), 30.0)
    q = np.array([[0.0, 0.0], [10.0, 4.0], [-5.0, -3.0], [0.0, -5.0]])
    assert len(np.unique(near.polyline)) == len(np.unique(e.polyline)) - 1  # only the far edge goes
    assert np.allclose(near.signed_distance(q), e.signed_distance(q))


def _sd(points, *polylines):
    xy = np.concatenate([np.asarray(p, float) for p in polylines])
    ids = np.repeat(np.arange(len(polylines)), [len(p) for p in polylines])
    return signed_distance_to_boundary(np.asarray(points, float), xy, ids)


def test_signed_distance_inside_and_outside_a_counter_clockwise_square():
    square = [[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]  # closed, the inside on the left
    d = _sd([[5, 5], [15, 5], [5, -1], [12, 12], [9, 9.5]], square)
    assert np.allclose(d, [-5.0, 5.0, 1.0, np.sqrt(8.0), -0.5])
    d_cw = _sd([[5, 5], [12, 12]], square[::-1])  # wound the other way: an island, outside is road
    assert np.allclose(d_cw, [5.0, -np.sqrt(8.0)])


def test_signed_distance_at_a_concave_vertex_and_beyond_a_free_end():
    # along +x, then down -y at x = 10: the road is y > 0 or x > 10 (a right turn: concave)
    corner = [[-10, 0], [0, 0], [10, 0], [10, -10]]
    d = _sd([[8, -1], [12, -2], [11, -0.5], [9, 3], [12, 3], [-12, -1]], corner)
    # (12, 3) lies nearest the vertex, inside; (-12, -1) lies beyond the free start
    assert np.allclose(d, [1.0, -2.0, -1.0, -3.0, -np.hypot(2, 3), -np.hypot(2, 1)])


def test_signed_distance_without_segments_is_infinite():
    assert np.isinf(_sd([[0, 0]], [[1, 1]])).all()


def test_signed_distance_candidate_search_matches_the_full_search():
    rng = np.random.default_rng(0)
    # a wiggly open boundary of 400 segments (some long) and points all around it
    x = np.cumsum(rng.uniform(0.2, 3.0, 401))
    xy = np.stack([x, 3 * np.sin(x / 7)], 1)
    pts = np.stack([rng.uniform(-10, x[-1] + 10, 500), rng.uniform(-15, 15, 500)], 1)
    ids = np.zeros(len(xy), np.int64)
    fast = signed_distance_to_boundary(pts, xy, ids)
    a, ab = xy[:-1], np.diff(xy, axis=0)
    t = np.clip(((pts[:, None] - a) * ab).sum(-1) / (ab ** 2).sum(-1), 0, 1)
    brute = np.linalg.norm(pts[:, None] - a - t[..., None] * ab, axis=-1).min(1)
    assert np.allclose(np.abs(fast), brute)
