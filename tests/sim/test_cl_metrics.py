"""Closed-loop metrics on hand-made rollouts, against values worked out by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flowplan.core.errors import FlowplanError
from flowplan.sim.metrics import aggregate, collisions, driving_direction, progress, rollout_metrics, ttc
from flowplan.sim.rollout import Rollout

from roads import make_rollout

T = np.arange(81) * 0.1  # 8 s at 10 Hz


def test_clean_drive_scores_one():
    m = rollout_metrics(make_rollout(10.0 * T))
    assert m["score"] == pytest.approx(1.0)
    for k in ("no_at_fault_collisions", "drivable_area", "driving_direction", "making_progress", "progress", "ttc",
              "speed_limit", "comfort"):
        assert m[k] == 1.0, k
    assert m["overlap"] == m["offroad"] == m["wrong_way"] == m["kinematic_infeasible"] == 0.0
    assert m["log_divergence_m"] == 0.0 and m["progress_m"] == pytest.approx(80.0)
    assert m["latency_p50_ms"] == 10.0


def test_speed_limit_by_hand():
    # 2 m/s over an 8 m/s limit for 8 s: 1 - 16 / (2.23 * 8) = 0.10314; score (5 + 5 + 4 * 0.10314 + 2) / 16
    m = rollout_metrics(make_rollout(10.0 * T, limit=8.0))
    assert m["speed_limit"] == pytest.approx(1 - 16 / 17.84, abs=1e-4)
    assert m["max_overspeed"] == pytest.approx(2.0)
    assert m["score"] == pytest.approx((12 + 4 * (1 - 16 / 17.84)) / 16, abs=1e-4)


def test_hitting_a_standing_car_is_at_fault():
    # the ego's front (centre + 2.3 m) meets the standing car's back (50 - 2.3 m) once the centre passes 45.4 m
    r = make_rollout(10.0 * T, agents=[{"x": np.full(81, 50.0), "vx": 0.0}])
    col = collisions(r)
    assert col["at_fault"] == 1 and col["events"][0]["kind"] == "stopped_track" and col["events"][0]["step"] == 46
    m = rollout_metrics(r)
    assert m["no_at_fault_collisions"] == 0.0 and m["score"] == 0.0 and m["overlap"] == 1.0


def test_front_hit_of_a_slower_car_is_at_fault():
    r = make_rollout(10.0 * T, agents=[{"x": 30.0 + 5.0 * T, "vx": 5.0}])
    assert collisions(r)["events"][0]["kind"] == "front"
    assert rollout_metrics(r)["score"] == 0.0


def test_being_hit_from_behind_is_not_at_fault():
    # a faster car closes 5 m/s from 20 m behind, then stays 4.5 m behind (boxes of 4.6 m overlap)
    behind = np.minimum(-20.0 + 15.0 * T, 10.0 * T - 4.5)
    r = make_rollout(10.0 * T, agents=[{"x": behind}])
    col = collisions(r)
    assert col["any"] == 1 and col["at_fault"] == 0 and col["events"][0]["kind"] == "rear"
    assert col["events"][0]["step"] == 31  # -20 + 15 t >= 10 t - 4.6 from t = 3.08 s
    m = rollout_metrics(r)
    assert m["score"] == pytest.approx(1.0) and m["overlap"] == 1.0  # Waymax's overlap counts it


def test_a_ride_into_a_standing_car_too_close_fails_ttc_without_collision():
    # 7.4 m bumper gap at 10 m/s: at constant velocity they touch after 0.74 s; the ego brakes at 8 m/s^2
    t = np.minimum(T, 1.25)
    x = 10 * t - 4 * t ** 2
    r = make_rollout(x, speed=np.maximum(10 - 8 * T, 0.0), agents=[{"x": np.full(81, 12.0), "vx": 0.0}])
    score, first = ttc(r)
    assert score == 0.0 and first <= 0.8
    assert collisions(r)["any"] == 0


@pytest.mark.parametrize("speed,want,backward", [(1.0, 1.0, 1.0), (3.0, 0.5, 3.0), (7.0, 0.0, 7.0)])
def test_driving_direction_by_hand(speed, want, backward):
    r = make_rollout(-speed * T)  # backwards along the lane: 1 s windows hold `speed` metres
    score, worst = driving_direction(r)
    assert score == want and worst == pytest.approx(backward)
    m = rollout_metrics(r)
    assert m["making_progress"] == 0.0 and m["progress"] == 0.0 and m["score"] == 0.0


def test_progress_ratio_by_hand():
    r = make_rollout(5.0 * T, expert_x=10.0 * T)
    p = progress(r)
    assert p["ego_m"] == pytest.approx(40.0) and p["expert_m"] == pytest.approx(80.0) and p["ratio"] == pytest.approx(0.5)
    assert rollout_metrics(r)["score"] == pytest.approx(13.5 / 16)
    assert progress(make_rollout(0.1 * T, expert_x=0.0 * T))["ratio"] == 1.0  # both stand: max(., 2 m) / max(., 2 m)


def test_drivable_area_margin():
    # corners at y +- 0.95: 1.5 m off the centre puts a corner 2.45 m out (> 1.8 + 0.3); 1.0 m puts it at 1.95
    far, near = rollout_metrics(make_rollout(10.0 * T, 1.5)), rollout_metrics(make_rollout(10.0 * T, 1.0))
    assert far["drivable_area"] == 0.0 and far["offroad"] == 1.0 and far["score"] == 0.0
    assert near["drivable_area"] == 1.0 and near["offroad"] == 1.0  # Waymax-style offroad has no 0.3 m margin


def test_drivable_area_reads_road_edges_where_the_map_has_them():
    import dataclasses
    # an edge along +x at y = -2.5 (the road on its left): corners at y - 0.95
    xs = np.arange(-100.0, 600.0, 1.0)
    edge = dict(edge_xy=np.stack([xs, np.full_like(xs, -2.5)], 1), edge_polyline=np.zeros(len(xs), np.int64))
    inside = dataclasses.replace(make_rollout(10.0 * T, -1.8), **edge)  # 0.25 m beyond the edge
    beyond = dataclasses.replace(make_rollout(10.0 * T, -2.0), **edge)  # 0.45 m beyond
    assert rollout_metrics(inside)["drivable_area"] == 1.0 and rollout_metrics(inside)["offroad"] == 1.0
    assert rollout_metrics(beyond)["drivable_area"] == 0.0
    # on the road's left, 2.45 m beyond the lane's width but within the edges: the edges decide
    assert rollout_metrics(dataclasses.replace(make_rollout(10.0 * T, 1.5), **edge))["drivable_area"] == 1.0


def test_nothing_is_judged_beyond_the_end_of_the_map():
    import dataclasses
    r = make_rollout(10.0 * T, 1.5)  # 2.45 m beyond the lane's width: off the road
    end = np.zeros(len(r.lane_xy), np.int8)
    assert rollout_metrics(dataclasses.replace(r, lane_end=end))["drivable_area"] == 0.0
    keep = r.lane_xy[:, 0] < -5.0  # the map ends at x = -6: the drive lies beyond it
    end = np.zeros(int(keep.sum()), np.int8)
    end[-1] = 1
    cropped = dataclasses.replace(r, lane_xy=r.lane_xy[keep], lane_tangent=r.lane_tangent[keep],
                                  lane_speed_limit=r.lane_speed_limit[keep], lane_end=end)
    assert rollout_metrics(dataclasses.replace(cropped, ego_xy=r.ego_xy * [0.1, 1.0]))["drivable_area"] == 1.0


def test_kinematic_infeasibility_and_wrong_way():
    speed = np.full(81, 10.0)
    speed[40:] = 12.0  # 2 m/s in 0.1 s: 20 m/s^2 > 10.4
    assert rollout_metrics(make_rollout(10.0 * T, speed=speed))["kinematic_infeasible"] == 1.0
    assert rollout_metrics(make_rollout(10.0 * T, 4.0))["wrong_way"] == 1.0  # 4 m off the route > 3.5 m


def test_aggregate_means_and_rates():
    a = rollout_metrics(make_rollout(10.0 * T))
    b = rollout_metrics(make_rollout(10.0 * T, agents=[{"x": np.full(81, 50.0), "vx": 0.0}]))
    s = aggregate([a, b], [np.array([10.0, 20.0]), np.array([30.0, np.nan])])
    assert s["rollouts"] == 2 and s["score"] == pytest.approx(0.5) and s["at_fault_collision_rate"] == 0.5
    assert s["latency_p50_ms"] == pytest.approx(20.0)


def test_rollout_file_round_trip(tmp_path):
    r = make_rollout(10.0 * T, agents=[{"x": 30.0 + 5.0 * T}])
    r.save(tmp_path / "r.npz")
    back = Rollout.load(tmp_path / "r.npz")
    assert np.array_equal(back.ego_xy, r.ego_xy) and np.array_equal(back.agent_valid, r.agent_valid)
    assert back.meta["method"] == "test" and back.meta["format"] == "flowplan-rollout" and back.stage_ms is None
    (tmp_path / "bad.npz").write_bytes(b"not a rollout")
    with pytest.raises(FlowplanError, match="bad.npz"):
        Rollout.load(tmp_path / "bad.npz")
    # a rollout of another version (before road edges) is driven again; a missing or broken one too
    assert Rollout.is_current(tmp_path / "r.npz")
    assert not Rollout.is_current(tmp_path / "bad.npz") and not Rollout.is_current(tmp_path / "none.npz")
    with np.load(tmp_path / "r.npz", allow_pickle=False) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays.pop("meta")))
    np.savez(tmp_path / "v1.npz", meta=np.array(json.dumps({**meta, "version": 1})), **arrays)
    assert not Rollout.is_current(tmp_path / "v1.npz") and Rollout.load(tmp_path / "v1.npz").edge_xy is None


def test_an_object_appearing_on_the_ego_is_not_its_fault():
    r = make_rollout(10.0 * T, agents=[{"x": 10.0 * T + 2.0, "vx": 10.0}])
    r.agent_valid[0, :40] = False  # the log has it only from step 40, already overlapping
    col = collisions(r)
    assert col["any"] == 1 and col["at_fault"] == 0 and col["events"][0]["kind"] == "appeared"
