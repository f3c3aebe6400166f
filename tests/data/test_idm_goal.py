"""The IDM training goal (FeatureConfig.goal "idm"): where an IDM driver on the logged route
would be after the horizon, in place of the logged pose."""

import dataclasses

import numpy as np
import pytest
from roads import road_scene

from flowplan.data.features import FeatureConfig, logged_route, make_sample, to_ego_frame
from flowplan.data.idm import idm_goal
from flowplan.data.lanes import LaneIndex
from flowplan.data.types import ObjectType

IDM = dataclasses.replace(FeatureConfig(), goal="idm")


def test_the_goal_source_is_not_part_of_the_layout():
    assert IDM == FeatureConfig() and IDM.goal == "idm"
    assert dataclasses.asdict(IDM)["goal"] == "idm"  # but it is written with the cache's settings
    with pytest.raises(ValueError, match="feature goal 'sideways'"):
        FeatureConfig(goal="sideways")


def test_behind_a_standing_car_the_idm_goal_stops_short_of_it():
    """The logged ego drives on at 8 m/s (the log says 64 m in 8 s); an IDM driver behind a car
    standing 30 m ahead stops behind it: the sample's goal is that, in the ego frame, and every
    other array is the log sample's."""
    sc = road_scene(agents=[(30.0, 0.0, 0.0, ObjectType.VEHICLE)], ego_speed=8.0)
    log = make_sample(sc, 0, FeatureConfig())
    idm = make_sample(sc, 0, IDM)
    assert log.goal[0] == pytest.approx(64.0, abs=1e-3)
    lanes = LaneIndex(sc.map)
    g = idm_goal(logged_route(sc, 0, IDM, lanes), sc, 0, lanes, steps=IDM.future)
    np.testing.assert_allclose(idm.goal[:2], to_ego_frame(g.xy, idm.origin), rtol=1e-5, atol=1e-3)
    assert 20.0 < idm.goal[0] < 30.0 - 4.5 / 2 and abs(idm.goal[1]) < 1e-3  # behind the car's rear
    assert np.hypot(*idm.goal[4:6]) < 0.5 and idm.goal[2] == pytest.approx(1.0)  # standing, along the lane
    for name in ("ego_future", "agents_future", "ctx_history", "route", "map_points"):
        np.testing.assert_array_equal(getattr(idm, name), getattr(log, name))


def test_on_a_free_road_the_idm_goal_speeds_up_to_the_limit():
    """No one ahead: from 8 m/s towards the lane's 30 mph (13.4 m/s) at IDM's 1.5 m/s^2."""
    idm = make_sample(road_scene(ego_speed=8.0), 0, IDM)
    speed = float(np.hypot(*idm.goal[4:6]))
    assert 8.0 < speed <= 30 * 0.44704 + 1e-4
    assert 64.0 < idm.goal[0] < 8 * 13.42


def test_a_given_goal_wins_over_the_source():
    """Online (a goal given) the source is not read: the sample is planned towards that goal."""
    sc = road_scene(ego_speed=8.0)
    a = make_sample(sc, 0, IDM, goal=np.array([40.0, 0.0, 0.0, 5.0, 0.0]))
    assert a.goal[0] == pytest.approx(40.0) and a.goal[4] == pytest.approx(5.0)
