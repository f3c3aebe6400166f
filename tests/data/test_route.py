"""The route a network sees: cropped ahead of the ego (features) and found on the lane graph
from the logged future (training) or towards a goal (online)."""

from __future__ import annotations

import numpy as np

from roads import road_scene
from flowplan.data.features import FeatureConfig, make_sample, route_ahead
from flowplan.data.lanes import Polyline
from flowplan.planner.planner import Goal, sample_of

CFG = FeatureConfig(num_context=8, num_polylines=16)


def test_route_ahead_starts_at_the_projection_and_ends_with_the_route():
    route = np.stack([np.arange(-10.0, 100.5, 0.5), np.zeros(221)], 1)
    pts, valid = route_ahead(route, np.array([5.0, 1.0, 0.0]), CFG)
    n = int(np.floor((100.0 - 5.0) / CFG.route_spacing)) + 1
    assert valid[:n].all() and not valid[n:].any()
    np.testing.assert_allclose(pts[:n, 0], np.arange(n) * CFG.route_spacing, atol=1e-5)
    np.testing.assert_allclose(pts[:n, 1], -1.0, atol=1e-5)
    assert (pts[n:] == 0).all()


def test_route_ahead_in_a_rotated_frame():
    # the road along +y; the ego on it, heading +y: the route runs along the ego's +x
    route = Polyline.of(np.stack([np.zeros(50), np.arange(50.0)], 1))
    pts, valid = route_ahead(route, np.array([0.0, 10.0, np.pi / 2]), CFG)
    np.testing.assert_allclose(pts[valid][:5], [[0, 0], [2.5, 0], [5, 0], [7.5, 0], [10, 0]], atol=1e-4)


def test_no_route_is_all_invalid():
    pts, valid = route_ahead(None, np.zeros(3), CFG)
    assert not valid.any() and (pts == 0).all()
    pts, valid = route_ahead(np.zeros((1, 2)), np.zeros(3), CFG)
    assert not valid.any()


def test_training_route_is_the_lane_the_log_drives():
    s = make_sample(road_scene(ego_speed=8.0), 0, CFG)  # the ego on the lane at y = 0 along +x
    assert s.route_valid.sum() >= 30
    r = s.route[s.route_valid]
    np.testing.assert_allclose(r[:, 1], 0.0, atol=1e-4)
    np.testing.assert_allclose(np.diff(r[:, 0]), CFG.route_spacing, atol=1e-4)
    assert abs(r[0, 0]) < 1e-4


def test_online_route_given_or_found_towards_the_goal():
    scene = road_scene(ego_speed=8.0)
    given = np.stack([np.arange(0.0, 100.0), np.full(100, 0.5)], 1)  # a user's polyline, 0.5 m left
    s = sample_of(scene, CFG, goal=Goal(60.0, 0.0, 0.0, 8.0, route=given), future=False)
    np.testing.assert_allclose(s.route[s.route_valid][:, 1], 0.5, atol=1e-4)
    found = sample_of(scene, CFG, goal=Goal(60.0, 0.0, 0.0, 8.0), future=False)  # no route: the ego's lane
    assert found.route_valid.sum() >= 30
    np.testing.assert_allclose(found.route[found.route_valid][:, 1], 0.0, atol=1e-4)
