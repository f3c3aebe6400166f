"""``flowplan drive --ray`` on a real two-node cluster: the same metrics as a local run, in log
replay and in SUMO -- also when a worker process is killed mid-drive."""

from __future__ import annotations

import dataclasses
import math

import pytest

from flowplan.core.cluster import RayConfig
from flowplan.data.womd import write_scenarios
from flowplan.sim.drive import DriveConfig, drive

from roads import road_scene


def _no_timing(report: dict) -> dict:
    """summary and per-rollout metrics without the planners' latencies (wall-clock); NaN as None"""
    def drop(d):
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items() if "latency" not in k}

    return {"summary": {m: drop(s) for m, s in report["summary"].items()},
            "per_rollout": {m: {sc: drop(r) for sc, r in rows.items()} for m, rows in report["per_rollout"].items()},
            "skipped": report["skipped"], "errors": report["planner_errors"]}


def _both(cfg: DriveConfig, tmp_path, address: str, killer) -> tuple[dict, dict]:
    local = drive(dataclasses.replace(cfg, out=tmp_path / "local"), progress=False)
    killer.start()
    try:
        remote = drive(dataclasses.replace(cfg, out=tmp_path / "ray", ray=RayConfig(address)), progress=False)
    finally:
        killer.stop()
    assert killer.killed is not None, "no worker was driving a scene to kill"
    assert remote["cluster"]["failures"] >= 1
    return local, remote


def test_ray_replay_drive_equals_local_despite_a_killed_worker(tmp_path, ray_cluster, worker_killer):
    data = tmp_path / "scenes.tfrecord"
    write_scenarios(data, [road_scene(agents=[(25.0 + 3 * i, 0.0, 5.0, 1)], ego_speed=4.0 + i, seed_id=f"s{i}")
                           for i in range(6)])
    cfg = DriveConfig(sim="replay", methods=("idm", "constant-velocity", "log"), out=tmp_path, data=(str(data),),
                      agents="idm", ticks=30)
    local, remote = _both(cfg, tmp_path, ray_cluster, worker_killer(delay=1.0))
    assert local["summary"]["idm"]["rollouts"] == 6
    assert _no_timing(remote) == _no_timing(local)
    assert sorted(p.name for p in (tmp_path / "ray").rglob("*.npz")) == \
        sorted(p.name for p in (tmp_path / "local").rglob("*.npz"))


def test_ray_sumo_drive_equals_local_despite_a_killed_worker(tmp_path, ray_cluster, worker_killer):
    pytest.importorskip("libsumo", reason="SUMO is not installed")
    cfg = DriveConfig(sim="sumo", methods=("log", "idm"), out=tmp_path, scenes=4, ticks=30, seed=3)
    local, remote = _both(cfg, tmp_path, ray_cluster, worker_killer(delay=1.0))
    assert sum(s["rollouts"] for s in local["summary"].values()) + sum(local["skipped"].values()) * 2 >= 6
    assert _no_timing(remote) == _no_timing(local)
