"""The sample selector (flowplan.planner.select): each term on hand-made plans."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from flowplan.data.features import FEATURE_PRESETS
from flowplan.data.lanes import LaneIndex, RoadEdges
from flowplan.planner.planner import sample_of
from flowplan.planner.select import SampleSelector, score_samples

from roads import road_scene

T = np.arange(1, 81) * 0.1


def _scene(x=8.0, v=8.0):
    sc = road_scene(agents=[(x, 0.0, v, 1)])  # a car ahead in the ego's lane
    return sc, sample_of(sc, FEATURE_PRESETS["cpu-small"]), RoadEdges.of(sc.map, LaneIndex(sc.map))


def _agent(x):
    a = np.zeros((1, 80, 4))
    a[0, :, 0] = x
    a[0, :, 2] = np.gradient(x, 0.1)
    return a


def _ego(y):
    return np.stack([8.0 * T, np.broadcast_to(y, T.shape)], -1)


def test_a_sample_whose_own_agent_it_runs_into_loses():
    sc, sample, edges = _scene()
    slots = sample.agents_valid.shape[0]
    ego = np.stack([_ego(0.0), _ego(0.0)])
    agents = np.zeros((2, slots, 80, 4))
    agents[0, :1] = _agent(8.0 + 8.0 * T)  # sample 0: the leader (predicted: within 10 m) drives on
    agents[1, :1] = _agent(np.full(80, 8.0))  # sample 1: it stands, and the ego drives into it
    s = score_samples(ego, agents, sample, np.array([64.0, 0.0]), edges, None)
    assert s.no_collision.tolist() == [1.0, 0.0] and s.ttc[1] == 0.0 and s.selected == 0


def test_a_predicted_agent_is_also_kept_at_constant_velocity():
    sc, sample, edges = _scene(x=8.0, v=0.0)  # a car standing 8 m ahead (predicted: within 10 m)
    slots = sample.agents_valid.shape[0]
    assert sample.agents_valid[0]
    ego = np.stack([_ego(0.0), 0.0 * _ego(0.0)])  # drive on at 8 m/s, or stand
    agents = np.zeros((2, slots, 80, 4))
    agents[:, :1] = _agent(8.0 + 8.0 * T)  # the network says it drives off; standing, it is hit
    s = score_samples(ego, agents, sample, np.array([64.0, 0.0]), edges, None)
    assert s.no_collision.tolist() == [0.0, 1.0] and s.selected == 1


def test_objects_the_model_does_not_predict_move_at_constant_velocity():
    sc, sample, edges = _scene(x=20.0, v=2.0)  # 20 m ahead (beyond the predicted 10 m) at 2 m/s
    assert not sample.agents_valid.any()
    ego = np.stack([_ego(0.0), 0.25 * _ego(0.0)])  # 8 m/s catches it within 4 s; 2 m/s does not
    s = score_samples(ego, np.zeros((2, sample.agents_valid.shape[0], 80, 4)), sample, np.array([64.0, 0.0]), edges,
                      None)
    assert s.no_collision.tolist() == [0.0, 1.0] and s.selected == 1


def test_leaving_the_road_or_the_route_loses_and_progress_decides_the_rest():
    sc, sample, edges = _scene(x=8.0, v=8.0)
    slots = sample.agents_valid.shape[0]
    drift = np.clip(T - 2.0, 0.0, None) * 2.0  # from 2 s on, 2 m/s across: 12 m off at 8 s
    ego = np.stack([_ego(0.0), _ego(drift), 0.5 * _ego(0.0)])
    agents = np.zeros((3, slots, 80, 4))
    agents[:, :1] = _agent(8.0 + 8.0 * T)
    route = np.stack([np.arange(-10.0, 200.0), np.zeros(210)], -1)
    s = score_samples(ego, agents, sample, np.array([64.0, 0.0]), edges, route)
    assert s.drivable.tolist() == [1.0, 0.0, 1.0] and s.on_route.tolist() == [1.0, 0.0, 1.0]
    assert np.allclose(s.progress[[0, 2]], [1.0, 0.5], atol=0.02)
    assert s.selected == 0 and s.score[0] > s.score[2] > s.score[1] == 0.0


def _speed(path):
    return np.linalg.norm(np.diff(np.concatenate([np.zeros((1, 2)), path]), axis=0), axis=1) / 0.1


def test_slowed_variants_follow_the_same_path_no_faster_than_the_cap():
    from flowplan.planner.select import slowed_variants
    bend = np.stack([8.0 * T, 0.05 * (8.0 * T) ** 1.5], -1)  # a curving path at about 8 m/s
    out, src = slowed_variants(np.stack([_ego(0.0), bend]), ((0.0, 2.0), (0.5, 2.0)))
    assert out.shape == (6, 80, 2) and src.tolist() == [0, 1, 0, 1, 0, 1]
    assert np.allclose(_speed(out[2]), np.clip(8.0 - 2.0 * T, 0.0, None), atol=1e-9)  # 8 m/s braked at 2 m/s^2
    assert np.allclose(_speed(out[4]), np.maximum(8.0 - 2.0 * T, 4.0), atol=1e-9)  # ... down to half its speed
    assert np.allclose(out[2, -1], [15.6, 0.0])  # stopped after sum of (8 - 0.2 k) 0.1 m, k = 1..40
    # the braked curve stays on the curve: y = 0.05 x^1.5 at each of its points
    assert np.allclose(out[3, :, 1], 0.05 * out[3, :, 0] ** 1.5, atol=0.05)


def test_a_crossing_every_sample_drives_into_is_braked_for():
    sc, sample, edges = _scene(x=60.0, v=8.0)  # the car far ahead matters not
    slots = sample.agents_valid.shape[0]
    ego = np.stack([_ego(0.0), _ego(0.0)])
    agents = np.zeros((2, slots, 80, 4))
    # both samples predict a pedestrian (slot 0) crossing at x = 20 m, reaching the lane at 2.5 s
    cross = np.zeros((80, 4))
    cross[:, 0], cross[:, 1], cross[:, 3] = 20.0, -4.0 + 1.6 * T, 1.6
    agents[:, 0] = cross
    s = SampleSelector().select(ego, agents, replace(sample, agents_valid=np.eye(1, slots, dtype=bool)[0],
                                                     agents_ctx_index=np.where(np.arange(slots) == 0, 1, -1)),
                                np.array([64.0, 0.0]), edges, None)
    assert s.no_collision[:2].tolist() == [0.0, 0.0]  # both samples at full speed hit it
    assert s.best >= 2 and s.no_collision[s.best] == 1.0 and s.selected == s.best % 2
    assert np.linalg.norm(s.plan[-1]) < 20.0 - 2.3  # the chosen plan stops short of the crossing


def test_a_slowed_variant_is_judged_on_its_samples_path():
    from flowplan.planner.select import SelectConfig, slowed_variants
    sc, sample, edges = _scene(x=60.0, v=8.0)
    drift = np.clip(T - 2.0, 0.0, None) * 2.0  # leaves the road and the route from 2 s on (x = 16 m)
    ego = np.stack([_ego(drift), _ego(0.0)])
    cfg = SelectConfig()
    props, src = slowed_variants(ego, cfg.slowdowns)
    agents = np.zeros((len(props), sample.agents_valid.shape[0], 80, 4))
    route = np.stack([np.arange(-10.0, 200.0), np.zeros(210)], -1)
    s = score_samples(props, agents, sample, np.array([64.0, 0.0]), edges, route, cfg, src)
    # braked at 4 m/s^2 the first sample stops by 8 m, before its path leaves the road: the path
    # is what is judged, so every variant of it loses with it, and the straight sample's win
    assert s.drivable.tolist() == [0.0, 1.0] * 5 and s.on_route.tolist() == [0.0, 1.0] * 5
    assert s.selected == 1 and s.best == 1


def test_a_car_that_runs_into_the_ego_from_behind_is_not_the_egos_doing():
    # a car 20 m behind at 10 m/s (not predicted: beyond 10 m) catches a 2-m/s ego within 4 s; a
    # few steps into the contact its centre is past the ego's rear, but the contact began behind
    sc = road_scene(agents=[(-20.0, 0.0, 10.0, 1)], ego_speed=2.0)
    sample = sample_of(sc, FEATURE_PRESETS["cpu-small"])
    edges = RoadEdges.of(sc.map, LaneIndex(sc.map))
    assert not sample.agents_valid.any()
    ego = np.stack([0.25 * _ego(0.0), 0.25 * _ego(0.0)])  # 2 m/s
    s = score_samples(ego, np.zeros((2, sample.agents_valid.shape[0], 80, 4)), sample, np.array([16.0, 0.0]), edges,
                      None)
    assert s.no_collision.tolist() == [1.0, 1.0] and s.ttc.tolist() == [1.0, 1.0]
    # the same car ahead of the ego, standing: the ego drives into it
    sc = road_scene(agents=[(12.0, 0.0, 0.0, 1)], ego_speed=2.0)
    sample = sample_of(sc, FEATURE_PRESETS["cpu-small"])
    s = score_samples(ego, np.zeros((2, sample.agents_valid.shape[0], 80, 4)), sample, np.array([16.0, 0.0]), edges,
                      None)
    assert s.no_collision.tolist() == [0.0, 0.0]


def test_where_every_proposal_hits_the_one_that_hits_last_is_chosen():
    sc, sample, edges = _scene(x=12.0, v=0.0)  # a car standing 12 m ahead (not predicted)
    assert not sample.agents_valid.any()
    ego = np.stack([_ego(0.0), 0.5 * _ego(0.0), 0.25 * _ego(0.0)])  # 8, 4 and 2 m/s: all reach it
    s = score_samples(ego, np.zeros((3, sample.agents_valid.shape[0], 80, 4)), sample, np.array([64.0, 0.0]), edges,
                      None)
    assert s.no_collision.tolist() == [0.0, 0.0, 0.0] and s.score.tolist() == [0.0, 0.0, 0.0]
    assert s.selected == 2  # not the sample nearest the goal, which hits first
