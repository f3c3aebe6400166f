"""The reference planners in closed form."""

import numpy as np

from conftest import FEATURES, make_scenario
from flowplan.data.features import GoalChannel, make_sample
from flowplan.planner import Goal, build_planner


def test_goal_spline_ends_at_the_goal_state_and_constant_velocity_goes_straight():
    sc = make_scenario(seed=3)
    sample = make_sample(sc, 0, FEATURES)
    spline = build_planner("goal-spline").plan(sample, num_samples=2)
    g = sample.goal
    assert np.allclose(spline.ego_plan_ego[-1], g[[GoalChannel.X, GoalChannel.Y]], atol=1e-4)
    assert np.allclose(spline.ego_states_ego[0, -1, 2:], g[[GoalChannel.VX, GoalChannel.VY]], atol=1e-4)
    assert spline.nfe.tolist() == [0, 0] and np.array_equal(spline.ego_samples_ego[0], spline.ego_samples_ego[1])
    cv = build_planner("constant-velocity").plan(sample)
    v = sample.ego_history[-1, 2:4].astype(np.float64)
    assert np.allclose(cv.ego_plan_ego, np.arange(1, 81)[:, None] * 0.1 * v, atol=1e-4)
    # agents keep their velocity in both
    a = sample.agents_valid.nonzero()[0][0]
    now = sample.agents_history[a, -1].astype(np.float64)
    assert np.allclose(cv.agents_pred_ego[0, a, -1, :2], now[:2] + 8.0 * now[2:4], atol=1e-3)
    assert np.allclose(spline.agents_pred_ego[0, a], cv.agents_pred_ego[0, a])
    # a user goal re-targets the spline
    moved = build_planner("goal-spline").plan(sc, goal=Goal(float(sample.origin[0]) + 40, float(sample.origin[1])))
    assert np.allclose(moved.ego_plan_world[-1], moved.goal_world[:2], atol=1e-4)


def test_obstacles_are_the_agents_each_sample_predicts_then_the_others_at_constant_velocity_for_a_while():
    from flowplan.core.constants import DT
    from flowplan.data.features import AgentChannel
    from flowplan.planner.refiners import CONTEXT_HORIZON, predicted_obstacles
    from flowplan.refine.qp import DISCS

    sample = make_sample(make_scenario(num_agents=9, seed=3), 0, FEATURES)
    ok = sample.agents_valid.astype(bool) & (sample.agents_ctx_index >= 0)
    assert ok.any() and not ok.all()  # filled and empty slots
    now = sample.ctx_history[:, -1]
    rest = (sample.ctx_valid.astype(bool) & sample.ctx_history_valid[:, -1].astype(bool)
            & (now[:, [AgentChannel.LENGTH, AgentChannel.WIDTH]] > 0).all(-1))
    rest[0] = False
    rest[sample.agents_ctx_index[ok]] = False
    rest = np.flatnonzero(rest)
    assert len(rest)  # context agents beyond the slots
    plan = build_planner("goal-spline").plan(sample, num_samples=2)
    pred = plan.agents_pred_ego.copy()
    pred[1, ..., 1] += 1.0  # the second sample predicts every agent a metre to the left
    obs = predicted_obstacles(pred, sample)
    n = sample.agents_valid.shape[0]
    assert len(obs) == 2 and obs[0].centres.shape == (80, (n + len(rest)) * DISCS, 2)
    soon = round(CONTEXT_HORIZON / DT)
    assert np.array_equal(obs[0].valid[:, :n * DISCS], np.repeat(np.broadcast_to(ok, (80, n)), DISCS, 1))
    assert obs[0].valid[:soon, n * DISCS:].all() and not obs[0].valid[soon:, n * DISCS:].any()
    a = int(np.flatnonzero(ok)[0])
    for k in range(2):  # where the sample's own prediction puts them, the discs along the box
        discs = obs[k].centres[:, a * DISCS:(a + 1) * DISCS]
        assert np.allclose(discs.mean(1), pred[k, a, :, :2], atol=1e-6)
        assert np.allclose(discs[..., 1], pred[k, a, :, 1:2], atol=1e-6)
    length = sample.ctx_history[sample.agents_ctx_index[a], -1, AgentChannel.LENGTH]
    assert np.allclose(discs[:, -1, 0] - discs[:, 0, 0], length * (DISCS - 1) / DISCS, atol=1e-4)
    # the others: the same in every sample, at the velocity of their last observed step
    now = sample.ctx_history[rest[0], -1]
    cv = now[[AgentChannel.X, AgentChannel.Y]] + now[[AgentChannel.VX, AgentChannel.VY]] * DT * np.arange(1, 81)[:, None]
    for k in range(2):
        discs = obs[k].centres[:, n * DISCS:(n + 1) * DISCS]
        assert np.allclose(discs.mean(1), cv, atol=1e-4)
    assert np.allclose(obs[0].ego_size, sample.ctx_history[0, -1, [AgentChannel.LENGTH, AgentChannel.WIDTH]])