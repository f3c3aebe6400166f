"""The comfort metric (flowplan.core.comfort) on hand-made paths whose values are worked out
by hand, its bounds from the vehicle limits."""

import numpy as np
import pytest

from flowplan.core.comfort import COMFORT_BOUNDS, comfort, comfort_signals
from flowplan.core.constants import VEHICLE_LIMITS

T = 80


def test_the_bounds_the_qp_holds_come_from_the_vehicle_limits():
    lim = VEHICLE_LIMITS["default"]
    assert COMFORT_BOUNDS["lon_accel"] == (-lim.a_lim, lim.accel_lim) == (-4.05, 2.40)
    assert (COMFORT_BOUNDS["lat_accel"], COMFORT_BOUNDS["yaw_rate"]) == (lim.lat_lim, lim.w_lim) == (4.89, 0.95)


def test_comfort_bounds_on_hand_made_paths():
    t = np.arange(T + 1) * 0.1
    cruise = np.stack([10.0 * t, np.zeros_like(t)], 1)
    c = comfort(cruise)
    assert c.ok and abs(c.lon_accel_max) < 1e-6 and c.jerk < 1e-6 and c.yaw_rate < 1e-6 and c.median_jerk < 1e-6
    brake = np.stack([15.0 * t - 0.5 * 3.0 * t**2, np.zeros_like(t)], 1)  # -3 m/s^2 until it stands at 5 s
    brake[t >= 5.0, 0] = 37.5
    c = comfort(brake)
    assert -3.3 < c.lon_accel_min < -2.5 and c.ok  # firm but within nuPlan's -4.05 m/s^2
    hard = np.stack([15.0 * t - 0.5 * 6.0 * t**2, np.zeros_like(t)], 1)  # -6 m/s^2 until it stands at 2.5 s
    hard[t >= 2.5, 0] = 18.75
    assert comfort(hard).lon_accel_min < -4.05 and not comfort(hard).ok
    # a circle at 10 m/s of radius 20 m: yaw rate 0.5 rad/s, lateral acceleration 5 m/s^2 > 4.89
    ang = 0.5 * t
    circle = 20.0 * np.stack([np.sin(ang), 1 - np.cos(ang)], 1)
    c = comfort(circle)
    assert abs(c.yaw_rate - 0.5) < 0.02 and abs(c.lat_accel - 5.0) < 0.2 and not c.ok


def test_comfort_names_the_bounds_it_fails():
    t = np.arange(81) * 0.1
    calm = comfort(np.stack([8.0 * t, np.zeros_like(t)], 1))
    assert calm.ok and calm.failed == []
    v = np.maximum(20.0 - 6.0 * t, 5.0)  # braking at 6 m/s^2 from 20 to 5 m/s, straight on
    hard = comfort(np.stack([np.r_[0.0, np.cumsum(v[:-1] * 0.1)], np.zeros_like(t)], 1))
    assert not hard.ok and "lon_accel" in hard.failed and "yaw_rate" not in hard.failed


def test_comfort_signals_closed_form_and_agree_with_comfort():
    t = np.arange(81) * 0.1
    line = np.stack([5.0 * t, np.zeros_like(t)], 1)
    s = comfort_signals(line)
    assert np.allclose(s["speed"], 5.0) and np.allclose(s["lon_accel"], 0.0, atol=1e-9)
    assert np.allclose(s["yaw_rate"], 0.0) and s["moving"].all()
    curve = np.stack([0.5 * 1.5 * t**2, np.sin(t)], 1)  # accelerating at 1.5 m/s^2 on a wavy path
    s, c = comfort_signals(curve), comfort(curve)
    assert c.jerk == pytest.approx(s["jerk"].max()) and c.lon_accel_max == pytest.approx(s["lon_accel"].max())
    assert np.median(s["lon_accel"][10:-10]) == pytest.approx(1.5, abs=0.1)


def test_path_headings_equal_the_segment_by_segment_definition():
    """Vectorised, path_headings is the loop it replaced: each segment's direction where it moves
    at >= min_speed, else the last moving one's (``heading0`` before any)."""
    from flowplan.core.comfort import path_headings

    def by_segment(path, heading0, min_speed=0.5, dt=0.1):
        out, h = [], heading0
        for d in np.diff(path, axis=0):
            if np.hypot(*d) >= min_speed * dt:
                h = np.arctan2(d[1], d[0])
            out.append(h)
        return np.array(out)

    rng = np.random.default_rng(0)
    for _ in range(200):
        path = np.cumsum(rng.normal(0, rng.uniform(0.01, 1), (81, 2)) * (rng.random((81, 1)) < 0.7), 0)
        h0 = rng.uniform(-3, 3)
        np.testing.assert_array_equal(path_headings(path, h0), by_segment(path, h0))
    assert np.array_equal(path_headings(np.zeros((5, 2)), 0.7), np.full(4, 0.7))  # standing: the heading now
