"""Log replay: the expert replays exactly, the planner sees no future, IDM agents react,
undrivable scenes are refused with a reason; the shared real WOMD scenes drive."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flowplan.data.womd.reader import read_scenarios
from flowplan.planner.registry import build_planner
from flowplan.sim.metrics import rollout_metrics
from flowplan.sim.replay import NotDrivable, ReplaySim
from flowplan.sim.rollout import rollout

from conftest import checkpoint_key, shared_file
from roads import road_scene, straight_road


def test_expert_replays_the_log_exactly():
    sc = road_scene(agents=[(20.0, 0.0, 8.0, 1)])
    r = rollout(ReplaySim(sc), build_planner("log"))
    assert r.meta["status"] == "ok" and r.num_steps == 81
    assert np.allclose(r.ego_xy, sc.tracks.xyz[0, 10:, :2]) and rollout_metrics(r)["log_divergence_m"] == 0.0


def test_planner_sees_nothing_after_now():
    sim = ReplaySim(road_scene(agents=[(20.0, 0.0, 8.0, 1)]))
    assert not sim.world.valid[sim.ego, 11:].any()  # the ego's logged future is the expert's, not the world's
    for _ in range(5):
        sim.advance(None)
    obs = sim.world.observe(15)
    assert obs.current_time_index == 15 and not obs.tracks.valid[:, 16:].any() and obs.tracks.valid[:, 15].all()


def test_cv_planner_drives_on_and_idm_agents_react():
    # a car 25 m ahead drives 4 m/s in the log; the ego stands: log agents keep going, IDM agents too
    # (nothing ahead of them); a standing ego in front of an IDM agent makes it stop
    sc = road_scene(agents=[(-25.0, 0.0, 8.0, 1)], ego_speed=0.0)
    log = rollout(ReplaySim(sc, agents="log"), build_planner("constant-velocity"))
    idm = rollout(ReplaySim(sc, agents="idm"), build_planner("constant-velocity"))
    assert rollout_metrics(log)["collisions"] == 1  # the logged car drives through the standing ego
    m = rollout_metrics(idm)
    assert m["collisions"] == 0
    gap = idm.ego_xy[-1, 0] - idm.agent_xy[0, -1, 0]
    assert 4.6 < gap < 4.6 + 6.0  # stopped behind the ego (IDM: 2 m minimum gap)


def test_undrivable_scenes_say_why():
    sc = road_scene()
    off = dataclasses.replace(sc, tracks=dataclasses.replace(sc.tracks, xyz=sc.tracks.xyz + [0.0, 30.0, 0.0]))
    with pytest.raises(NotDrivable) as e:
        ReplaySim(off)
    assert e.value.reason == "no_lane_near_ego"
    gone = dataclasses.replace(sc, tracks=dataclasses.replace(sc.tracks, valid=np.zeros_like(sc.tracks.valid)))
    with pytest.raises(NotDrivable) as e:
        ReplaySim(gone)
    assert e.value.reason == "no_valid_sdc"


def test_goal_modes():
    sc = road_scene(ego_speed=8.0)
    g = ReplaySim(sc, goal="log").goal()
    assert (g.x, g.y, g.speed) == pytest.approx((64.0, 0.0, 8.0))  # the logged pose 8 s ahead
    sim = ReplaySim(sc, goal="log")
    for _ in range(20):
        sim.advance(None)
    assert sim.goal().x == pytest.approx(8.0 * 10.0)  # past the log's end: on along the route at 8 m/s
    assert ReplaySim(sc, goal="route").goal().route is not None


@pytest.mark.parametrize("agents", ["log", "idm"])
def test_shared_real_scenes_drive(agents):
    path = shared_file("motion_data_one_scenario.tfrecord")
    sc = next(iter(read_scenarios(path)))
    for name in ("idm", "constant-velocity"):
        sim = ReplaySim(sc, agents=agents, ticks=20)
        r = rollout(sim, build_planner(name))
        assert r.meta["status"] == "ok" and np.isfinite(r.ego_xy).all() and r.num_steps == 21
        assert r.stage_ms.shape == (20, 4) and np.isfinite(r.stage_ms).all()
        assert np.isfinite(rollout_metrics(r)["score"])


def test_every_method_can_drive(tiny_checkpoints):
    """Every registered method plans online (from history, map and a goal) and drives a few ticks."""
    from flowplan.checkpoint import load_checkpoint
    from flowplan.core.methods import METHODS

    sc = road_scene(agents=[(20.0, 0.0, 6.0, 1), (-15.0, 0.0, 9.0, 1)])
    for name, spec in METHODS.items():
        ck = None if spec.family == "reference" else load_checkpoint(tiny_checkpoints[checkpoint_key(spec)])
        planner = build_planner(name, ck)
        r = rollout(ReplaySim(sc, agents="idm", ticks=3), planner)
        assert r.meta["status"] == "ok" and r.num_steps == 4 and np.isfinite(r.ego_xy).all(), name
        assert r.meta["method"] == name and (name == "log" or r.plan_valid.all()), name


def test_log_goal_past_the_log_end_continues_from_it_where_the_lanes_stop_short():
    # the lanes end at x = 39 but the logged ego drives on to x = 64 (a map cropped around the scene):
    # past the log's end the goal must lie ahead of the logged end, not back where the lanes stop
    sc = dataclasses.replace(road_scene(ego_speed=8.0), map=straight_road(length=40.0))
    sim = ReplaySim(sc)
    for _ in range(10):
        sim.advance(None)
    g = sim.goal()
    assert sim.t + 80 > sc.num_steps - 1
    assert g.x == pytest.approx(64.0 + 8.0 * (sim.t + 80 - 90) * 0.1, abs=1e-3) and abs(g.y) < 1e-6
    inside = ReplaySim(road_scene(ego_speed=8.0))  # lanes long enough: the goal follows the route as before
    for _ in range(10):
        inside.advance(None)
    assert inside.goal().x == pytest.approx(g.x, abs=1e-3)
