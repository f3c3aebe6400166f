"""The online tick: the map cache gives the same features bit for bit, an online planner the
same plans as a cold one, and the torch-graph backend agrees with eager fp32 on the same weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import FEATURES, make_scenario
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import collate
from flowplan.data.features import MapCache, StaticMap, make_sample, map_polylines
from flowplan.model.inputs import EncoderInputs
from flowplan.planner import build_planner
from flowplan.planner.online import OnlinePlanner
from flowplan.planner.planner import Goal
from flowplan.sim.world import World


def _ticks(sc, n=6):
    """The scenes a planner sees on the first ``n`` ticks of a drive on ``sc`` (one map object)."""
    w = World.of_scenario(sc)
    return [w.observe(t) for t in range(10, 10 + n)]


def test_map_cache_gives_identical_features():
    sc = make_scenario(seed=3, num_agents=5)
    cache = MapCache(size=2)
    for obs in _ticks(sc):
        cold = make_sample(obs, obs.sdc_index, FEATURES, goal=np.array([40.0, 0.0, 0.0, 8.0, 0.0]))
        warm = make_sample(obs, obs.sdc_index, FEATURES, goal=np.array([40.0, 0.0, 0.0, 8.0, 0.0]), map_cache=cache)
        for name in type(cold).array_fields():
            assert np.array_equal(getattr(cold, name), getattr(warm, name)), name
    assert cache.misses == 1 and cache.hits == 5
    other = make_scenario(seed=4)
    make_sample(other, 0, FEATURES, map_cache=cache)
    make_sample(make_scenario(seed=5), 0, FEATURES, map_cache=cache)
    assert cache.misses == 3 and len(cache._entries) == 2  # least recently used out


def test_planning_reads_no_future(tiny):
    """A plan of a scene is the plan of its full sample: the futures the planner skips
    (``future=False``) feed nothing; every other field of the sample is the same."""
    from flowplan.planner.planner import sample_of

    obs = make_scenario(seed=6, num_agents=5)  # a logged scene: its future is recorded
    cur = obs.current_time_index
    goal = Goal(float(obs.tracks.xyz[0, cur, 0]) + 30.0, float(obs.tracks.xyz[0, cur, 1]))
    full, lean = sample_of(obs, FEATURES, goal=goal), sample_of(obs, FEATURES, goal=goal, future=False)
    assert full.ctx_future_valid.any() and not lean.ctx_future_valid.any() and not lean.agents_future_valid.any()
    for name in type(full).array_fields():
        if "future" not in name and name not in ("target", "target_valid"):
            assert np.array_equal(getattr(full, name), getattr(lean, name)), name
    planner = build_planner("flow-adaptive", tiny[0])
    a, b = planner.plan(obs, goal=goal, num_samples=2, seed=1), planner.plan(full, goal=goal, num_samples=2, seed=1)
    assert np.array_equal(a.ego_plan_world, b.ego_plan_world) and np.array_equal(a.agents_pred_world, b.agents_pred_world)
    with pytest.raises(ValueError, match="needs a goal"):
        make_sample(obs, obs.sdc_index, FEATURES, future=False)


def test_static_map_is_frame_invariant():
    sc = make_scenario(seed=1)
    st = StaticMap.of(sc, FEATURES)
    assert st.chunk.max() + 1 == len(st.chunk_feature) == len(st.starts)
    origin = np.array([3.0, -1.0, 0.4])
    assert all(np.array_equal(a, b) for a, b in zip(map_polylines(sc, origin, FEATURES),
                                                     map_polylines(sc, origin, FEATURES, st)))


def test_online_planner_plans_like_a_cold_one(tiny):
    """Bit for bit without the carried QP working set; with it (the default) the same QP optima
    to the solver's tolerance, the agents' predictions (not refined) bit for bit."""
    sc = make_scenario(seed=2, num_agents=4)
    cold = build_planner("flow-adaptive", tiny[0])
    online = OnlinePlanner(build_planner("flow-adaptive", tiny[0]))
    exact = OnlinePlanner(build_planner("flow-adaptive", tiny[0]), carry_qp_rows=False)
    for k, obs in enumerate(_ticks(sc, 4)):
        goal = Goal(float(obs.tracks.xyz[0, 10, 0]) + 40.0, float(obs.tracks.xyz[0, 10, 1]))
        a = cold.plan(obs, goal=goal, num_samples=2, seed=k)
        b = online.plan(obs, goal=goal, num_samples=2, seed=k)
        c = exact.plan(obs, goal=goal, num_samples=2, seed=k)
        assert np.array_equal(a.ego_plan_world, c.ego_plan_world) and np.array_equal(a.nfe, c.nfe)
        assert np.abs(a.ego_samples_world - b.ego_samples_world).max() < 1e-4 and np.array_equal(a.nfe, b.nfe)
        assert np.array_equal(a.agents_pred_world, b.agents_pred_world)
    assert online.caches.map_features.hits == 3
    lat = online.latency()
    assert set(lat) == {"features", "encode", "sample", "qp", "total"} and lat["total"]["n"] == 4
    assert lat["total"]["p50"] <= lat["total"]["p99"] <= lat["total"]["max"]


def test_online_planner_carries_the_qp_working_set_within_a_drive(tiny):
    """The state a tick gets continues the last plan (1 step later) on the same drive, nothing on
    the first tick or a new scene; with the carried working set the QP's solves on the later
    ticks fall (the same plans to the solver's tolerance), without it the plans are a cold
    planner's and so are its solves."""
    sc = make_scenario(seed=2, num_agents=4)
    ticks = _ticks(sc, 4)
    goal = Goal(float(ticks[0].tracks.xyz[0, 10, 0]) + 40.0, float(ticks[0].tracks.xyz[0, 10, 1]))
    other = World.of_scenario(make_scenario(seed=5, num_agents=3)).observe(10)
    solves, steps = {}, {}
    for carry in (True, False):
        online = OnlinePlanner(build_planner("flow-adaptive", tiny[0]), carry_qp_rows=carry)
        solves[carry], steps[carry] = 0, []
        for k, obs in enumerate(ticks + [other]):
            state = online.state_for(obs)
            steps[carry].append(state.steps)
            plan = online.plan(obs, goal=goal, num_samples=1, seed=k)
            assert plan.qp_rows and len(plan.qp_rows) == 1
            solves[carry] += plan.qp_solves if 0 < k < len(ticks) else 0
    assert steps[True] == steps[False] == [None, 1, 1, 1, None]
    assert solves[True] < solves[False]


def test_graph_backend_agrees_with_eager(tiny):
    sc = make_scenario(seed=6, num_agents=5)
    eager = build_planner("flow-adaptive", tiny[0])
    graph = build_planner("flow-adaptive", tiny[0], backend="torch-graph")
    # traced on the first scene; the second has other agents and valid-point counts (the encoder
    # packs the valid points, a data-dependent size the graph must not have frozen)
    for scene, k in ((sc, 1), (sc, 3), (make_scenario(seed=9, num_agents=2), 3)):
        a, b = eager.plan(scene, num_samples=k, seed=0), graph.plan(scene, num_samples=k, seed=0)
        assert np.array_equal(a.nfe, b.nfe)
        assert np.abs(a.ego_samples_unrefined_world - b.ego_samples_unrefined_world).max() < 1e-3
        # refined: the QP's line search and working set are discrete choices, so a 1e-6 m change
        # of its input can move a refined plan by centimetres (4.9 cm after the whole suite)
        assert np.abs(a.ego_samples_world - b.ego_samples_world).max() < 0.1
        assert np.abs(a.agents_pred_world - b.agents_pred_world).max() < 1e-3
    z = torch.randn(3, 1 + eager.num_agents, eager.space.length, 4)
    t = torch.tensor([0.1, 0.5, 0.9])
    inputs, goal = _enc_inputs(eager, sc)
    ca, cb = eager.backend.encode(inputs, goal), graph.backend.encode(inputs, goal)
    assert torch.allclose(ca, cb, atol=1e-5)
    c = ca.expand(3, -1)
    (va, sa), (vb, sb) = eager.backend.velocity(z, t, c), graph.backend.velocity(z, t, c)
    assert torch.allclose(va, vb, atol=1e-5) and torch.allclose(sa, sb, atol=1e-5)
    kinds = sorted(k[0] for k in graph.backend._graphs)
    assert kinds.count("encoder") == 1  # one trace per input shape, reused


def _enc_inputs(planner, sc):
    s = planner.sample_of(sc)
    batch = collate([s.arrays()])
    return EncoderInputs.of(batch), torch.from_numpy(np.asarray(s.goal, np.float32))[None]


def test_graph_backend_refuses_what_it_does_not_run(tiny, tiny_checkpoints):
    with pytest.raises(FlowplanError, match="fp32"):
        build_planner("flow-adaptive", tiny[0], backend="torch-graph", precision="bf16")
    with pytest.raises(FlowplanError, match="flow methods"):
        build_planner("ddpm-10", tiny_checkpoints["diffusion"], backend="torch-graph")


def test_warm_up_traces_before_the_first_tick_and_changes_nothing(tiny):
    sc = make_scenario(seed=2, num_agents=4)
    obs = _ticks(sc, 1)[0]
    goal = Goal(float(obs.tracks.xyz[0, 10, 0]) + 40.0, float(obs.tracks.xyz[0, 10, 1]))
    cold = OnlinePlanner(build_planner("flow-adaptive", tiny[0], backend="torch-graph"))
    warm = OnlinePlanner(build_planner("flow-adaptive", tiny[0], backend="torch-graph"))
    assert warm.planner.backend.needs_warm_up
    assert not build_planner("flow-adaptive", tiny[0]).backend.needs_warm_up
    warm.warm_up(obs, goal, num_samples=2)
    assert not warm.planner.backend.needs_warm_up and warm.ticks == []
    a, b = cold.plan(obs, goal=goal, num_samples=2, seed=5), warm.plan(obs, goal=goal, num_samples=2, seed=5)
    assert np.array_equal(a.ego_plan_world, b.ego_plan_world)


@pytest.mark.parametrize("name", ["idm", "goal-spline"])
def test_online_baselines_keep_the_map_cache_and_plan_alike(name):
    sc = make_scenario(seed=2, num_agents=4)
    cold, online = build_planner(name), OnlinePlanner(build_planner(name))
    for obs in _ticks(sc, 4):
        goal = Goal(float(obs.tracks.xyz[0, 10, 0]) + 40.0, float(obs.tracks.xyz[0, 10, 1]))
        a, b = cold.plan(obs, goal=goal), online.plan(obs, goal=goal)
        assert np.array_equal(a.ego_plan_world, b.ego_plan_world) and np.array_equal(a.agents_pred_world, b.agents_pred_world)
    assert online.caches.map_features.hits == 3 and online.caches.map_features.misses == 1
