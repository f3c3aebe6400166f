"""Samples of hand-made scenes whose contents are known by construction."""

import dataclasses

import numpy as np
import pytest

from conftest import make_scenario
from flowplan.data.features import (
    FeatureConfig,
    GoalChannel,
    MapType,
    SkipCounter,
    State,
    from_ego_frame,
    make_sample,
    make_samples,
    select_agents,
    split_and_chunk,
    to_ego_frame,
)
from flowplan.data.types import Tracks

T = 91


def scene(positions: dict[int, np.ndarray], valid: dict[int, np.ndarray] | None = None, heading=0.0,
          offset=(0.0, 0.0)):
    """Tracks given by world (T, 2) positions; track 0 is the SDC. Velocity = finite difference."""
    base = make_scenario(num_agents=len(positions))
    a = len(positions)
    xy = np.stack([positions[i] for i in range(a)]) + np.asarray(offset)
    vel = np.gradient(xy, 0.1, axis=1)
    xyz = np.concatenate([xy, np.zeros((a, T, 1))], -1)
    v = np.ones((a, T), bool)
    for i, m in (valid or {}).items():
        v[i] = m
    tracks = Tracks(np.arange(a, dtype=np.int64), np.ones(a, np.int8), xyz,
                    np.broadcast_to(np.array([4.5, 2.0, 1.5], np.float32), (a, T, 3)).copy(),
                    np.full((a, T), heading, np.float32), vel.astype(np.float32), v)
    return dataclasses.replace(base, tracks=tracks, objects_of_interest=np.array([0, 1], np.int64))


def line(x0, y0, vx, vy):
    t = np.arange(T) * 0.1 - 1.0  # t = 0 at the current step (index 10)
    return np.stack([x0 + vx * t, y0 + vy * t], axis=1)


def test_agent_selection_by_distance_now_not_later():
    s = scene({
        0: line(0, 0, 5, 0),
        1: line(0, 9.9, 5, 0),  # 9.9 m now: chosen
        2: line(0, -10.1, 5, 0),  # 10.1 m now: not chosen
        3: line(30, 0.5, -5, 0),  # 30 m now, passes the ego later: not chosen
        4: line(3, 3, 5, 0),  # ~4.2 m: chosen first
    })
    assert select_agents(s, 0, 10, 5, 10.0).tolist() == [4, 1]
    sample = make_sample(s, 0, FeatureConfig())
    assert sample.agents_valid.tolist() == [True, True, False, False, False]
    np.testing.assert_allclose(sample.agents_history[0, -1, :2], [3, 3], atol=1e-5)
    assert (sample.agents_future[2:] == 0).all() and not sample.agents_future_valid[2:].any()
    # the predicted agents are context agents too, at the recorded index
    for k in range(2):
        c = sample.agents_ctx_index[k]
        np.testing.assert_array_equal(sample.ctx_history[c, :, :4], sample.agents_history[k])
    assert sample.agents_ctx_index[2:].tolist() == [-1, -1, -1]


def test_agent_invalid_now_is_not_chosen():
    valid = np.ones(T, bool)
    valid[10] = False
    s = scene({0: line(0, 0, 5, 0), 1: line(0, 2, 5, 0)}, valid={1: valid})
    assert select_agents(s, 0, 10, 5, 10.0).tolist() == []


def test_frame_round_trip_at_large_offsets():
    rng = np.random.default_rng(0)
    origin = np.array([1e6 + 0.123, -1e6 + 0.456, 0.7])
    world = origin[:2] + rng.normal(size=(100, 2)) * 50
    back = from_ego_frame(to_ego_frame(world, origin), origin)
    np.testing.assert_allclose(back, world, rtol=0, atol=1e-8)


def test_sample_is_invariant_to_world_offset_and_rotation():
    th = 0.7
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    pos = {0: line(0, 0, 5, 0), 1: line(4, 1, 3, 1), 2: line(-6, -2, 5, 0.5)}
    plain = make_sample(scene(pos), 0, FeatureConfig())
    moved = make_sample(scene({k: v @ rot.T for k, v in pos.items()}, heading=th, offset=(1e6, -1e6)), 0,
                        FeatureConfig())
    np.testing.assert_allclose(moved.agents_future, plain.agents_future, atol=2e-3)
    np.testing.assert_allclose(moved.ego_future, plain.ego_future, atol=2e-3)
    np.testing.assert_allclose(moved.goal, plain.goal, atol=2e-3)


def test_goal_and_ego_future():
    s = scene({0: line(0, 0, 5, 1)})
    sample = make_sample(s, 0, FeatureConfig())
    assert sample.ego_future.shape == (80, 4) and sample.ego_future_valid.all()
    np.testing.assert_allclose(sample.ego_future[-1, State.X], 5 * 8.0, atol=1e-4)
    np.testing.assert_allclose(sample.goal[[GoalChannel.X, GoalChannel.Y]], sample.ego_future[-1, :2])
    np.testing.assert_allclose(sample.goal[[GoalChannel.VX, GoalChannel.VY]], sample.ego_future[-1, 2:], atol=1e-5)
    np.testing.assert_allclose(sample.goal[[GoalChannel.COS_H, GoalChannel.SIN_H]], [1, 0], atol=1e-6)
    np.testing.assert_allclose(sample.ego_history[-1], [0, 0, 5, 1], atol=1e-5)


def test_history_masks_and_skips():
    hist = np.ones(T, bool)
    hist[2:5] = False
    s = scene({0: line(0, 0, 5, 0), 1: line(2, 2, 5, 0)}, valid={1: hist})
    sample = make_sample(s, 0, FeatureConfig())
    assert sample.agents_history_valid[0].tolist() == [True] * 1 + [False] * 3 + [True] * 6
    assert (sample.agents_history[0, 1:4] == 0).all()
    fut = np.ones(T, bool)
    fut[60] = False
    skips = SkipCounter()
    assert make_sample(scene({0: line(0, 0, 5, 0)}, valid={0: fut}), 0, FeatureConfig(), skips) is None
    now = np.ones(T, bool)
    now[10] = False
    assert make_sample(scene({0: line(0, 0, 5, 0)}, valid={0: now}), 0, FeatureConfig(), skips) is None
    assert dict(skips.counts) == {"ego_future_incomplete": 1, "ego_invalid_now": 1}


def test_split_and_chunk():
    a = np.stack([np.arange(45) * 0.5, np.zeros(45)], 1)  # 45 points, 0.5 m apart
    b = a[-1] + np.array([[2.0, 0.0], [2.5, 0.0], [3.0, 0.0]])  # a 2 m gap, same polyline
    c = np.array([[100.0, 0.0], [100.5, 0.0]])  # another polyline
    pts = np.concatenate([a, b, c])
    feat = np.array([0] * 48 + [1] * 2)
    chunk, position, chunk_feat = split_and_chunk(pts, feat, 1.0, 20)
    sizes = np.bincount(chunk).tolist()
    assert sizes == [20, 20, 5, 3, 2]
    assert chunk_feat.tolist() == [0, 0, 0, 0, 1]
    assert position[:21].tolist() == list(range(20)) + [0]


def test_map_polylines_nearest_and_typed(scenario):
    cfg = FeatureConfig(num_polylines=4)
    sample = make_sample(scenario, 0, cfg)
    assert sample.map_valid.all() and sample.map_points.shape == (4, 20, 2)
    # every kept chunk is at least as near as any chunk left out
    cfg_all = FeatureConfig(num_polylines=512)
    full = make_sample(scenario, 0, cfg_all)
    d_full = np.where(full.map_points_valid, np.linalg.norm(full.map_points, axis=-1), np.inf).min(1)
    d_kept = np.where(sample.map_points_valid, np.linalg.norm(sample.map_points, axis=-1), np.inf).min(1)
    assert d_kept.max() <= np.sort(d_full[full.map_valid])[4] + 1e-6
    types = set(full.map_type[full.map_valid].tolist())
    assert {MapType.LANE_SURFACE, MapType.EDGE_BOUNDARY, MapType.CROSSWALK, MapType.STOP_SIGN,
            MapType.LINE_BROKEN_WHITE} <= types
    # lane 1 is green at the current step (conftest signals), lane 2 has no signal
    from flowplan.data.features import LightState

    lanes = full.map_valid & (full.map_type == MapType.LANE_SURFACE)
    assert set(full.map_light[lanes].tolist()) == {LightState.GO, LightState.NONE}


def test_tracks_to_predict_egos(scenario):
    samples = make_samples(scenario, FeatureConfig(), "tracks_to_predict")
    assert [s.ego_track for s in samples] == [0, 1]
    assert samples[0].interactive  # track id 100 is in objects_of_interest
    with pytest.raises(ValueError):
        make_samples(scenario, FeatureConfig(), "everyone")


def test_implausible_states_are_skipped():
    pos = line(0, 0, 5, 0)
    other = line(3, 0, 5, 0)
    other[50] = [-2.0**30, -2.0**30]  # a simulator's invalid sentinel in a valid step
    skips = SkipCounter()
    assert make_sample(scene({0: pos, 1: other}), 0, FeatureConfig(), skips) is None
    assert dict(skips.counts) == {"implausible_state": 1}


def test_pruned_nearest_chunks_equal_the_full_search(scenario, monkeypatch):
    """map_polylines with its bounding-box pruning gives, bit for bit, what a search over every
    chunk gives (the kept chunks, their order and ties), at many origins on and off the map; on a
    map of many chunks the pruning leaves most of them out."""
    from flowplan.data.features import StaticMap, map_polylines

    # a large map: the fixture's map plus a 40 x 40 grid of 60 m road lines of 13 points
    from flowplan.data.types import Polylines

    xs = np.arange(40) * 50.0
    lines = [np.stack([np.full(13, x), y + np.linspace(0, 60, 13), np.zeros(13)], 1) for x in xs for y in xs]
    grid = Polylines(np.arange(len(lines), dtype=np.int64), np.zeros(len(lines), np.int16),
                     np.concatenate(lines), np.arange(len(lines) + 1, dtype=np.int64) * 13)
    big = dataclasses.replace(scenario, map=dataclasses.replace(scenario.map, road_lines=grid))
    cfg = FeatureConfig(num_polylines=64)
    st = StaticMap.of(big, cfg)
    rng = np.random.default_rng(0)
    origins = [np.r_[rng.uniform(-100, 2100, 2), rng.uniform(-3, 3)] for _ in range(40)]
    origins += [np.r_[st.world[i], 0.5] for i in rng.integers(0, len(st.world), 20)]  # on points: ties
    pruned = [map_polylines(big, o, cfg, st) for o in origins]
    assert np.mean([len(st.candidates(o, 64)) / len(st.world) for o in origins[:40]]) < 0.3
    monkeypatch.setattr(StaticMap, "candidates", lambda self, origin, k: None)  # search every chunk
    for o, got in zip(origins, pruned):
        want = map_polylines(big, o, cfg, st)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))
