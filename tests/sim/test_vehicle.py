"""The bicycle model, its inverse and the tracker (closed forms and convergence)."""

from __future__ import annotations

import numpy as np
import pytest

from flowplan.sim.vehicle import EgoState, Tracker, VehicleModel, inverse, step, track


def test_straight_constant_speed_is_exact():
    s = EgoState(0.0, 0.0, 0.0, 10.0)
    for _ in range(10):
        s = step(s, 0.0, 0.0)
    assert (s.x, s.y, s.v) == pytest.approx((10.0, 0.0, 10.0))


def test_constant_curvature_drives_a_circle():
    # after the 0.05 s steering lag has settled, the heading turns at v * kappa
    s = EgoState(0.0, 0.0, 0.0, 5.0, kappa=0.1)
    xs = []
    for _ in range(126):  # 2 pi R / v = 2 pi 10 / 5 = 12.57 s: one lap
        s = step(s, 0.0, 0.1)
        xs.append((s.x, s.y))
    xy = np.array(xs)
    r = np.linalg.norm(xy - [0.0, 10.0], axis=1)
    assert r == pytest.approx(10.0, abs=0.05)
    assert np.linalg.norm(xy[-1]) < 0.6  # back at the start


def test_actions_are_clipped_and_speed_stays_non_negative():
    m = VehicleModel()
    s = EgoState(0.0, 0.0, 0.0, 0.3, a=-6.0)  # 6 m/s^2 stops 0.3 m/s within the step
    s = step(s, -100.0, 5.0, m)
    assert s.v == 0.0 and abs(s.kappa) <= m.max_curvature + 1e-12 and s.a >= -m.max_accel - 1e-9


def test_inverse_recovers_the_actions():
    s = EgoState(0.0, 0.0, 0.3, 8.0, a=1.0, kappa=0.05)
    states = [s]
    for _ in range(30):
        s = step(s, 1.0, 0.05)
        states.append(s)
    xy = np.array([[q.x, q.y] for q in states])
    a, kappa = inverse(xy, np.array([q.heading for q in states]), np.array([q.v for q in states]))
    assert a[5:] == pytest.approx(1.0, abs=1e-3) and kappa[5:] == pytest.approx(0.05, abs=1e-3)


def test_tracker_converges_to_a_straight_plan():
    # start 1 m left of the plan at 6 m/s; the plan runs along y = 0 at 10 m/s
    s = EgoState(0.0, 1.0, 0.0, 6.0)
    tr = Tracker()
    for k in range(60):
        plan = np.stack([s.x + 10.0 * 0.1 * np.arange(1, 81), np.zeros(80)], 1)
        s = track(s, plan, 1, tr)[0]
    assert abs(s.y) < 0.1 and s.v == pytest.approx(10.0, abs=0.3)


def test_tracker_stops_on_a_standing_plan():
    s = EgoState(0.0, 0.0, 0.0, 4.0)
    for _ in range(40):
        s = track(s, np.tile([s.x, s.y], (80, 1)), 1)[0]
    assert s.v < 0.05 and s.x < 5.0
