"""One conformance suite over every registered method (STYLE.md, after diffusers' scheduler
tests): plan shapes, finite output, the same seed gives the same bits, NFE exactly as the
method configures it, and degenerate scenes (a stationary ego, no other agents, no map near
the ego) plan without error."""

import dataclasses

import numpy as np
import pytest

from conftest import checkpoint_key, make_scenario
from flowplan.checkpoint import load_checkpoint
from flowplan.planner import METHODS, Planner, build_planner

K = 3


def stationary_ego():
    sc = make_scenario(seed=11)
    tr = sc.tracks
    xyz, vel = tr.xyz.copy(), tr.velocity.copy()
    xyz[0] = xyz[0, sc.current_time_index]
    vel[0] = 0.0
    return dataclasses.replace(sc, tracks=dataclasses.replace(tr, xyz=xyz, velocity=vel))


def no_agents():
    return make_scenario(seed=12, num_agents=1)


def no_map_near_the_ego():
    sc = make_scenario(seed=13)
    tr = sc.tracks
    return dataclasses.replace(sc, tracks=dataclasses.replace(tr, xyz=tr.xyz + np.array([3000.0, 3000.0, 0.0])))


#: every method that plans outside a simulator (``log`` is the simulator's expert)
PLANNING = {n: m for n, m in METHODS.items() if m.inputs != "simulator"}

SCENES = {"normal": lambda: make_scenario(seed=10), "stationary ego": stationary_ego, "no agents": no_agents,
          "no map near the ego": no_map_near_the_ego}


def expected_nfe(name: str, ck) -> int | None:
    """The NFE each sample must report; None: adaptive (checked against the step count instead)."""
    spec = METHODS[name]
    if spec.generator == "flow-calibrated":
        return None
    if spec.generator == "consistency":
        return ck.run.model.consistency.steps
    if spec.generator in ("transformer", "goal-spline", "constant-velocity", "idm"):
        return 0
    return spec.steps


@pytest.fixture(scope="module")
def planners(tiny_checkpoints):
    out = {}
    for name, spec in PLANNING.items():
        ck = load_checkpoint(tiny_checkpoints[checkpoint_key(spec)])
        out[name] = (build_planner(name, ck), ck)
    return out


@pytest.mark.parametrize("name", list(PLANNING))
def test_method_conforms(name, planners):
    planner, ck = planners[name]
    assert isinstance(planner, Planner) and planner.name == name
    assert planner.describe()["name"] == name
    want = expected_nfe(name, ck)
    selector = getattr(planner, "selector", None)
    k = max(K, selector.samples) if selector is not None else K  # a selecting method plans its own K at least
    for label, build in SCENES.items():
        sc = build()
        a = planner.plan(sc, num_samples=K, seed=5)
        b = planner.plan(sc, num_samples=K, seed=5)
        assert a.ego_plan_world.shape == (80, 2), label
        assert a.ego_samples_world.shape == a.ego_samples_unrefined_world.shape == (k, 80, 2), label
        assert a.agents_pred_world.shape == (k, 5, 80, 2) and a.agents_pred_ego.shape == (k, 5, 80, 4), label
        assert a.agents_valid.shape == (5,) and len(a.qp_status) == k and len(a.step_times) == k, label
        for f in ("ego_plan_world", "ego_samples_world", "agents_pred_world"):
            assert np.isfinite(getattr(a, f)).all(), (label, f)
            assert np.array_equal(getattr(a, f), getattr(b, f)), (label, f)
        assert np.array_equal(a.nfe, b.nfe), label
        if want is None:
            assert ((a.nfe >= 1) & (a.nfe <= planner.generator.sampler.max_nfe)).all(), label
            assert [len(t) - 1 for t in a.step_times] == a.nfe.tolist(), label
            assert all(t[0] == 0 and abs(t[-1] - 1) < 1e-9 for t in a.step_times), label
        else:
            assert a.nfe.tolist() == [want] * K, label
    if METHODS[name].family not in ("transformer", "reference"):  # those are not drawn from noise
        sc = SCENES["normal"]()
        c, d = planner.plan(sc, num_samples=K, seed=5), planner.plan(sc, num_samples=K, seed=6)
        assert not np.array_equal(c.ego_samples_unrefined_world, d.ego_samples_unrefined_world)


def test_degenerate_scenes_are_what_they_say():
    assert make_scenario(seed=12, num_agents=1).tracks.num_agents == 1
    st = stationary_ego()
    assert np.allclose(st.tracks.xyz[0, 0], st.tracks.xyz[0, -1])


def test_log_method_drives_only_in_the_closed_loop():
    from flowplan.core.errors import FlowplanError
    planner = build_planner("log")
    assert getattr(planner, "expert", False) and planner.name == "log"
    with pytest.raises(FlowplanError, match="closed loop"):
        planner.plan(make_scenario(seed=10))
