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
