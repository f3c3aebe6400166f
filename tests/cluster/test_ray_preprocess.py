"""``flowplan preprocess --ray`` on a real two-node cluster: the same cache, byte for byte, as
a local run -- also when a worker process is killed while it runs a unit."""

from __future__ import annotations

from pathlib import Path

from flowplan.core.cluster import RayConfig
from flowplan.data.preprocess import preprocess
from flowplan.data.womd import write_scenarios

from tests.conftest import FEATURES, make_scenario


def _files(cache: Path) -> dict[str, bytes]:
    return {str(p.relative_to(cache)): p.read_bytes() for p in sorted(cache.rglob("*")) if p.is_file()}


def test_ray_preprocess_equals_local_despite_a_killed_worker(tmp_path, ray_cluster, worker_killer):
    data = tmp_path / "data"
    for f in range(2):
        write_scenarios(data / f"part-{f}.tfrecord", [make_scenario(num_agents=8, seed=100 * f + i) for i in range(30)])
    local = preprocess([data], tmp_path / "local", FEATURES, workers=1, records_per_unit=5, progress=False)
    for attempt in range(3):  # a kill can land as a unit ends, and cost nothing: kill again
        out = tmp_path / f"ray-{attempt}"
        killer = worker_killer()
        killer.start()
        try:
            remote = preprocess([data], out, FEATURES, records_per_unit=5, progress=False, ray=RayConfig(ray_cluster))
        finally:
            killer.stop()
        cluster = remote.pop("cluster")
        assert remote == local
        a, b = _files(tmp_path / "local"), _files(out)
        assert sorted(a) == sorted(b) and len(a) > 12 * 3
        assert [k for k in a if a[k] != b[k]] == []
        assert sum(cluster["per_node"].values()) == 12  # each unit written once (a node may take them all)
        if killer.killed is not None and cluster["failures"] >= 1:
            break
    assert cluster["failures"] >= 1, "no kill landed while a worker ran a unit"


def test_ray_preprocess_equals_local_when_a_node_dies(tmp_path, ray_cluster, node_killer):
    data = tmp_path / "data"
    write_scenarios(data / "part.tfrecord", [make_scenario(num_agents=8, seed=i) for i in range(60)])
    local = preprocess([data], tmp_path / "local", FEATURES, workers=1, records_per_unit=5, progress=False)
    for attempt in range(3):  # on a busy machine the others may take every unit first: add another node
        out = tmp_path / f"ray-{attempt}"
        killer = node_killer(ray_cluster)  # one more node, killed once it runs a unit
        killer.start()
        try:
            remote = preprocess([data], out, FEATURES, records_per_unit=5, progress=False,
                                ray=RayConfig(ray_cluster, inflight=6))
        finally:
            killer.stop()
        cluster = remote.pop("cluster")
        assert remote == local
        a, b = _files(tmp_path / "local"), _files(out)
        assert sorted(a) == sorted(b) and [k for k in a if a[k] != b[k]] == []
        assert sum(cluster["per_node"].values()) == 12  # each unit written once
        if killer.killed is not None:
            break
    assert killer.killed is not None, "no unit ran on an added node in 3 runs"
    assert cluster["failures"] >= 1
