"""The route-following reference (paths.reference.route_following): closed-form cases."""

from __future__ import annotations

import torch

from flowplan.paths.reference import hermite, route_following

DT, TF = 0.1, 80


def straight(y: float, length: float = 200.0, spacing: float = 2.5, r: int = 64):
    x = torch.arange(r, dtype=torch.float64) * spacing
    pts = torch.stack([x, torch.full((r,), y, dtype=torch.float64)], -1)
    return pts[None], (x <= length)[None]


def test_constant_speed_on_a_straight_route_settles_onto_it():
    route, valid = straight(-1.0)  # the ego 1 m left of its route
    ego = torch.tensor([[0.0, 0.0, 10.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[80.0, -1.0, 1.0, 0.0, 10.0, 0.0]], dtype=torch.float64)
    ref = route_following(ego, goal, route, valid, TF, DT, settle=3.0)[0]
    t = torch.arange(1, TF + 1, dtype=torch.float64) * DT
    torch.testing.assert_close(ref[:, 0], 10.0 * t)  # the 1-D Hermite of a constant speed is exact
    u = (t / 3.0).clamp(max=1.0)
    torch.testing.assert_close(ref[:, 1], -1.0 + (1.0 - u * u * (3 - 2 * u)))
    torch.testing.assert_close(ref[5:-1, 2], torch.full((TF - 6,), 10.0, dtype=torch.float64))
    assert ref[30:, 1].sub(-1.0).abs().max() < 1e-9


def test_without_a_goal_the_speed_is_held():
    route, valid = straight(0.0)
    ego = torch.tensor([[0.0, 0.0, 6.0, 0.0]], dtype=torch.float64)
    ref = route_following(ego, torch.zeros(1, 6, dtype=torch.float64), route, valid, TF, DT)[0]
    torch.testing.assert_close(ref[:, 0], 6.0 * torch.arange(1, TF + 1, dtype=torch.float64) * DT)


def test_past_the_route_end_it_goes_straight_on_and_never_backwards():
    route, valid = straight(0.0, length=20.0)  # 9 valid points
    ego = torch.tensor([[0.0, 0.0, 12.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[96.0, 0.0, 1.0, 0.0, 12.0, 0.0]], dtype=torch.float64)
    ref = route_following(ego, goal, route, valid, TF, DT)[0]
    torch.testing.assert_close(ref[-1, :2], torch.tensor([96.0, 0.0], dtype=torch.float64))
    stop = torch.tensor([[5.0, 0.0, 1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)  # stop 5 m ahead from 12 m/s
    x = route_following(ego, stop, route, valid, TF, DT)[0, :, 0]
    assert (x.diff() >= -1e-12).all()


def test_a_goal_beyond_the_route_end_is_turned_to_only_past_that_end():
    route, valid = straight(0.0, length=40.0)  # the map ends 40 m ahead; the goal lies 20 m left beyond it
    ego = torch.tensor([[0.0, 0.0, 10.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[80.0, 20.0, 1.0, 0.0, 10.0, 0.0]], dtype=torch.float64)
    ref = route_following(ego, goal, route, valid, TF, DT)[0]
    on_map = ref[:, 0] <= 40.0
    assert on_map.sum() >= 30 and ref[on_map, 1].abs().max() < 1e-9  # the lane, not a cut towards the goal
    torch.testing.assert_close(ref[-1, :2], torch.tensor([80.0, 20.0], dtype=torch.float64))
    lane_change = torch.tensor([[80.0, 3.5, 1.0, 0.0, 10.0, 0.0]], dtype=torch.float64)  # a goal on the mapped route
    far, far_valid = straight(0.0)
    y = route_following(ego, lane_change, far, far_valid, TF, DT)[0, :, 1]
    t = torch.arange(1, TF + 1, dtype=torch.float64) * DT / 8.0
    torch.testing.assert_close(y, 3.5 * t * t * (3 - 2 * t))  # taken on over the horizon, as before


def test_a_turn_follows_the_curve():
    # a quarter circle of radius 20 m to the left, then straight on along +y
    a = torch.linspace(0, torch.pi / 2, 40, dtype=torch.float64)
    arc = torch.stack([20 * torch.sin(a), 20 - 20 * torch.cos(a)], -1)
    line = torch.stack([torch.full((24,), 20.0, dtype=torch.float64), 20 + torch.arange(1, 25, dtype=torch.float64) * 2.5], -1)
    route = torch.cat([arc, line])[None]
    valid = torch.ones(1, 64, dtype=torch.bool)
    ego = torch.tensor([[0.0, 0.0, 8.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[20.0, 20 + 64 - 31.4159, 0.0, 1.0, 0.0, 8.0]], dtype=torch.float64)
    ref = route_following(ego, goal, route, valid, TF, DT)[0]
    on_arc = ref[:, :2][ref[:, 0] < 19.5]
    r = (on_arc - torch.tensor([0.0, 20.0], dtype=torch.float64)).norm(dim=-1)
    assert (r - 20.0).abs().max() < 0.1  # on the circle (chords of a 0.8 m polyline)


def test_no_route_falls_back_to_the_hermite():
    ego = torch.tensor([[0.0, 0.0, 5.0, 0.0]], dtype=torch.float64)
    goal = torch.tensor([[30.0, 4.0, 1.0, 0.0, 5.0, 0.0]], dtype=torch.float64)
    ref = route_following(ego, goal, torch.zeros(1, 64, 2, dtype=torch.float64), torch.zeros(1, 64, dtype=torch.bool),
                          TF, DT)
    torch.testing.assert_close(ref[0], hermite(ego[:, :2], ego[:, 2:], goal[:, :2], goal[:, 4:], TF, DT)[0])
