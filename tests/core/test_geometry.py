"""Angle wrapping, box corners and box overlap, by hand."""

import numpy as np
import pytest

from flowplan.core.geometry import box_corners, boxes_overlap, wrap_angle


def test_wrap_angle():
    assert wrap_angle(np.deg2rad(358)) == pytest.approx(np.deg2rad(-2))
    assert wrap_angle(np.pi) == pytest.approx(-np.pi)  # [-pi, pi)
    assert np.allclose(wrap_angle(np.array([0.1, 2 * np.pi + 0.1, -2 * np.pi + 0.1])), 0.1)


def test_box_corners_counter_clockwise_from_the_front_left():
    c = box_corners(np.array([10.0, 5.0]), np.pi / 2, 4.0, 2.0)  # facing +y
    assert np.allclose(c, [[9.0, 7.0], [9.0, 3.0], [11.0, 3.0], [11.0, 7.0]])
    many = box_corners(np.zeros((3, 7, 2)), np.zeros((3, 7)), np.full((3, 7), 4.0), np.full((3, 7), 2.0))
    assert many.shape == (3, 7, 4, 2)


def test_box_overlap_rotated():
    a = box_corners(np.zeros(2), 0.0, 4.0, 2.0)
    b = box_corners(np.array([3.3, 0.0]), np.pi / 4, 2.0, 2.0)  # corner reaches x = 3.3 - 1.414 = 1.89 < 2
    c = box_corners(np.array([3.5, 0.0]), np.pi / 4, 2.0, 2.0)  # reaches 2.09 > 2: apart
    assert boxes_overlap(a, b) and not boxes_overlap(a, c)


def _sd(points, *polylines):
    from flowplan.core.geometry import signed_distance_to_boundary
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
    from flowplan.core.geometry import signed_distance_to_boundary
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
