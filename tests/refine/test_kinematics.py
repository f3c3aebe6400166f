"""Finite-difference kinematics of a planned path, on closed-form paths."""

import numpy as np

from flowplan.core.constants import DT
from flowplan.refine import kinematics

T = 80


def test_kinematics_closed_form_circle():
    # constant speed 5 m/s on a circle of radius 20 m: omega = v / R = 0.25, tangential acc ~ 0
    w = 5.0 / 20.0
    ang = np.arange(T + 1) * DT * w
    p = 20.0 * np.stack([np.sin(ang), 1 - np.cos(ang)], 1)
    k = kinematics(p, DT)
    assert np.allclose(k.omega, w, atol=1e-4)
    assert np.allclose(k.alpha, 0.0, atol=1e-6)
    # constant acceleration 2 m/s^2 from 1 m/s along x: alpha = 2 exactly (central differences)
    t = np.arange(T + 1) * DT
    p = np.stack([1.0 * t + 0.5 * 2.0 * t**2, np.zeros_like(t)], 1)
    assert np.allclose(kinematics(p, DT).alpha, 2.0, atol=1e-9)


def test_car_directions_hold_the_heading_never_reverse_and_turn_at_a_bounded_rate():
    from flowplan.refine.kinematics import car_directions

    east = np.array([1.0, 0.0])
    # stands (slow rows hold the heading now), drives north-east, backs up (heading kept), drives on
    v = np.array([[0.1, 0.1], [0.0, 0.0], [3.0, 3.0], [3.0, 3.0], [-3.0, -3.0], [3.0, 3.2]])
    moving = np.linalg.norm(v, axis=1) >= 0.5
    free = car_directions(v, moving, east)
    ne = np.array([1.0, 1.0]) / np.sqrt(2)
    assert np.allclose(free[:2], east) and np.allclose(free[2:5], ne)  # the backwards row keeps NE
    assert np.allclose(free[5], v[5] / np.linalg.norm(v[5]))
    # a turn of 45 degrees in one row is spread at 0.1 rad per row
    slow = car_directions(v, moving, east, max_turn=0.1)
    ang = np.arctan2(slow[:, 1], slow[:, 0])
    assert np.allclose(ang[:4], [0.0, 0.0, 0.1, 0.2]) and np.isclose(ang[4], 0.2)
    # all forward and gentle: the velocity directions themselves
    v2 = np.stack([np.full(5, 5.0), np.linspace(0, 0.2, 5)], 1)
    assert np.allclose(car_directions(v2, np.ones(5, bool), east, 0.1), v2 / np.linalg.norm(v2, axis=1)[:, None])


def _car_directions_loop(v, moving, fallback, max_turn):
    """The definition, one row at a time: turn towards v by at most max_turn where moving ahead."""
    ang = np.arctan2(fallback[1], fallback[0])
    out = np.empty((len(v), 2))
    for k in range(len(v)):
        h = np.array([np.cos(ang), np.sin(ang)])
        own = v[k] / max(np.linalg.norm(v[k]), 1e-12)
        ahead = own @ h
        if moving[k] and ahead > 0:
            ang += np.clip(np.arctan2(h[0] * own[1] - h[1] * own[0], ahead), -max_turn, max_turn)
        out[k] = np.cos(ang), np.sin(ang)
    return out


def test_car_directions_fast_paths_equal_the_row_by_row_definition():
    """Stops, creeping, standing starts, backwards steps and sharp turns: the vectorised paths
    (moving throughout; stop-and-hold) and the loop all give the definition's headings."""
    from flowplan.refine.kinematics import car_directions

    rng = np.random.default_rng(3)
    for trial in range(400):
        n = 40
        kind = trial % 4
        start = rng.uniform(-np.pi, np.pi)
        heading = start + np.cumsum(rng.normal(0, (0.005, 0.02, 0.2, 0.8)[kind], n))
        speed = np.abs(rng.normal(2, 3, n)) * (rng.uniform(size=n) > (0.0, 0.3, 0.5, 0.2)[kind])
        v = np.stack([np.cos(heading), np.sin(heading)], 1) * speed[:, None]
        if kind == 3:
            v[rng.uniform(size=n) < 0.2] *= -1
        moving = speed >= 0.5
        fallback = np.array([np.cos(start + rng.normal(0, 0.2)), np.sin(start + rng.normal(0, 0.2))])
        max_turn = (np.pi, 0.1, 0.03, 0.05)[kind]
        got = car_directions(v, moving, fallback, max_turn)
        np.testing.assert_allclose(got, _car_directions_loop(v, moving, fallback, max_turn), atol=1e-12)
