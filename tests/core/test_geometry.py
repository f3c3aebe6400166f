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



def test_heading_along_the_velocity_or_the_heading_now_when_slow():
    from flowplan.core.geometry import MOVING_SPEED, heading_along

    v = np.array([[0.0, 2.0], [-3.0, 0.0], [0.9 * MOVING_SPEED, 0.0], [0.0, 0.0]])
    assert np.allclose(heading_along(v, 0.25), [np.pi / 2, np.pi, 0.25, 0.25])
    assert heading_along(np.zeros((2, 3, 2)), np.array([[1.0], [2.0]])).tolist() == [[1.0] * 3, [2.0] * 3]
