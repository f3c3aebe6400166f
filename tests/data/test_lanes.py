"""Lane geometry (flowplan.data.lanes): polyline projection in closed form, routes along the
lane graph."""

from __future__ import annotations

import numpy as np
import pytest

from flowplan.data.lanes import LaneIndex, Polyline, route_along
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
