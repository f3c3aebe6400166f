"""Each metric on hand-made trajectories whose values are worked out by hand here."""

import numpy as np
import pytest

from flowplan.eval.metrics import (angle_change, collision, curvature, min_ade_fde, miss, path_length, plan_quality,
                                   speed_scale)

T = 80
t = np.arange(1, T + 1) * 0.1


def test_min_ade_fde_picks_the_best_sample_and_the_last_valid_point():
    truth = np.stack([10 * t, np.zeros(T)], 1)
    a = truth + [0.0, 1.0]  # 1 m off everywhere: ADE 1, FDE 1
    b = truth + np.stack([np.zeros(T), np.linspace(0, 2, T)], 1)  # ADE = mean(linspace(0, 2)) = 1, FDE 2
    c = truth + [0.0, 3.0]
    ade, fde = min_ade_fde(np.stack([c, b, a]), truth)
    assert ade == pytest.approx(1.0) and fde == pytest.approx(1.0)
    valid = np.ones(T, bool)
    valid[40:] = False  # the truth ends at step 40 (index 39): b is 2 * 39 / 79 off there
    ade, fde = min_ade_fde(b[None], truth, valid)
    assert fde == pytest.approx(2 * 39 / 79)
    assert ade == pytest.approx(np.linspace(0, 2, T)[:40].mean())


def test_angle_change():
    # 10 segments along +x, then 10 along +y: one change of pi/2 among 19 consecutive pairs
    p = np.vstack([np.stack([np.arange(11.0), np.zeros(11)], 1),
                   np.stack([np.full(10, 10.0), np.arange(1.0, 11.0)], 1)])
    assert angle_change(p) == pytest.approx((np.pi / 2) / 19)
    # heading 179 deg then -179 deg: a 2 degree change, not 358
    h1, h2 = np.deg2rad(179), np.deg2rad(-179)
    q = np.array([[0, 0], [np.cos(h1), np.sin(h1)], [np.cos(h1) + np.cos(h2), np.sin(h1) + np.sin(h2)]])
    assert angle_change(q) == pytest.approx(np.deg2rad(2))
    # standing still: no heading, no change
    assert angle_change(np.zeros((T + 1, 2))) == 0.0


def test_path_length_and_curvature():
    assert path_length(np.array([[0, 0], [3, 4], [3, 10]])) == pytest.approx(11.0)
    r = 25.0
    ang = np.arange(T + 1) * 0.1 * (8.0 / r)  # 8 m/s on a 25 m circle
    circle = r * np.stack([np.sin(ang), 1 - np.cos(ang)], 1)
    assert curvature(circle) == pytest.approx(1 / r, rel=1e-3)
    assert curvature(np.zeros((T + 1, 2))) == 0.0  # near-zero speed is skipped


def test_plan_quality_violations_and_goal_error():
    # constant acceleration 7 m/s^2 along x from 5 m/s: alpha = 7 everywhere -> excess 1 m/s^2
    plan = np.stack([5 * t + 0.5 * 7 * t**2, np.zeros(T)], 1)
    q = plan_quality(plan, np.array([plan[-1, 0] + 3.0, 4.0]))
    assert q["acc_violation"] == pytest.approx(1.0)
    assert q["omega_violation"] == pytest.approx(0.0)
    assert q["goal_error"] == pytest.approx(5.0)


def test_collision_by_centre_distance_and_boxes():
    plan = np.stack([10 * t, np.zeros(T)], 1)
    others = np.stack([plan + [0, 2.5], plan + [0, 1.9]])  # second agent 1.9 m to the side
    valid = np.zeros((2, T), bool)
    valid[0] = True
    valid[1, 30:] = True  # appears at step 30
    c = collision(plan, others, valid, others_size=np.array([[4.5, 2.0], [4.5, 2.0]]),
                  others_heading=np.zeros((2, T)))
    assert c.centre and c.first_step == 30 and c.box  # 1.9 m apart, 2 m wide boxes overlap
    c = collision(plan, others[:1], valid[:1], others_size=np.array([[4.5, 2.0]]), others_heading=np.zeros((1, T)))
    assert not c.centre and c.first_step == -1 and not c.box  # 2.5 m: neither
    valid[1] = False
    assert not collision(plan, others, valid).centre  # invalid agents never collide


def test_miss_rate_thresholds_scale_with_speed():
    truth = np.stack([12 * t, np.zeros(T)], 1)
    heading, speed = np.zeros(T), np.full(T, 12.0)  # > 11 m/s: scale 1
    near = truth + [1.9, 0.9]  # within 2 m lon, 1 m lat at 3 s
    far = truth + [0.0, 1.1]
    assert miss(near[None], truth, heading, speed, 3) == 0.0
    assert miss(far[None], truth, heading, speed, 3) == 1.0
    assert miss(np.stack([far, near]), truth, heading, speed, 3) == 0.0  # any sample counts
    slow = np.full(T, 1.0)  # scale 0.5: lateral threshold 0.5 m
    assert speed_scale(1.0) == 0.5 and speed_scale(11.0) == 1.0 and speed_scale(6.2) == pytest.approx(0.75)
    assert miss((truth + [0, 0.6])[None], truth, heading, slow, 3) == 1.0
    # thresholds are taken in the recorded heading's frame: a 90 degree heading swaps the axes
    assert miss((truth + [0.9, 1.9])[None], truth, np.full(T, np.pi / 2), speed, 3) == 0.0
    valid = np.ones(T, bool)
    valid[79] = False
    assert np.isnan(miss(near[None], truth, heading, speed, 8, valid))
