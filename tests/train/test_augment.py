"""State perturbation (train.augment): a rigid change of frame plus a correction back to the log."""

from __future__ import annotations

import torch

from conftest import FEATURES, make_scenario
from flowplan.data.dataset import collate
from flowplan.data.features import AgentChannel, make_sample
from flowplan.model.config import AugmentConfig
from flowplan.train.augment import drop_goal, perturb

ALWAYS = AugmentConfig(perturb=1.0, along=1.0, across=0.75, heading=0.3, recover_s=3.0)


def batch():
    samples = [make_sample(make_scenario(seed=i), 0, FEATURES) for i in range(6)]
    return collate([s.arrays() for s in samples])


def test_off_is_the_identity():
    b = batch()
    assert perturb(b, AugmentConfig(perturb=0.0), torch.Generator().manual_seed(0)) is b


def test_the_ego_is_at_the_new_origin_heading_x_at_its_speed():
    b = batch()
    p = perturb(b, ALWAYS, torch.Generator().manual_seed(0))
    torch.testing.assert_close(p.ego_history[:, -1, :2], torch.zeros(6, 2), atol=1e-5, rtol=0)
    now = p.ctx_history[:, 0, -1]
    torch.testing.assert_close(now[:, [AgentChannel.COS_H, AgentChannel.SIN_H]], torch.tensor([[1.0, 0.0]] * 6), atol=1e-5, rtol=0)
    torch.testing.assert_close(p.ego_history[:, -1, 2:].norm(dim=-1), b.ego_history[:, -1, 2:].norm(dim=-1))
    assert (p.origin[:, :2] - b.origin[:, :2]).norm(dim=-1).max() > 0.05  # it moved


def test_rigid_for_the_world_and_back_to_the_log_after_recovery():
    b = batch()
    p = perturb(b, ALWAYS, torch.Generator().manual_seed(1))
    # distances between any two world points are kept (map points, agents, the late future)
    def dist(x, y):
        return (x[:, :, None] - y[:, None]).norm(dim=-1)
    mv = b.map_points_valid[:, :3].reshape(6, -1)
    m_old, m_new = b.map_points[:, :3].reshape(6, -1, 2), p.map_points[:, :3].reshape(6, -1, 2)
    late = slice(31, None)  # after recover_s = 3 s the target is the log
    d_old, d_new = dist(b.ego_future[:, late, :2], m_old), dist(p.ego_future[:, late, :2], m_new)
    ok = mv[:, None].expand_as(d_old)
    torch.testing.assert_close(d_new[ok], d_old[ok], atol=2e-4, rtol=0)
    a_old, a_new = dist(b.agents_future[:, 0, :, :2], m_old), dist(p.agents_future[:, 0, :, :2], m_new)
    okv = (b.agents_future_valid[:, 0, :, None] & mv[:, None])
    torch.testing.assert_close(a_new[okv], a_old[okv], atol=2e-4, rtol=0)
    # the corrected start joins the moved state without a jump
    step = p.ego_future[:, 0, :2].norm(dim=-1)
    assert (step <= p.ego_history[:, -1, 2:].norm(dim=-1) * 0.1 + 0.15).all()
    # and velocities equal the log's once recovered (rotated into the new frame: same speed)
    torch.testing.assert_close(p.ego_future[:, late, 2:].norm(dim=-1), b.ego_future[:, late, 2:].norm(dim=-1), atol=1e-4, rtol=0)


def test_seeded():
    b = batch()
    one = perturb(b, ALWAYS, torch.Generator().manual_seed(3))
    two = perturb(b, ALWAYS, torch.Generator().manual_seed(3))
    torch.testing.assert_close(one.ego_future, two.ego_future)
    torch.testing.assert_close(one.map_points, two.map_points)


def test_goal_dropout_zeroes_whole_goals():
    b = batch()
    assert (drop_goal(b, 1.0, torch.Generator().manual_seed(0)).goal == 0).all()
    torch.testing.assert_close(drop_goal(b, 0.0, torch.Generator().manual_seed(0)).goal, b.goal)
    half = drop_goal(b, 0.5, torch.Generator().manual_seed(2)).goal
    zero = (half == 0).all(-1)
    assert ((half == b.goal).all(-1) | zero).all()

