"""``flowplan generate --ray`` and ``flowplan evaluate --ray`` on a real two-node cluster: the
same shard bytes and manifest as a local run, and the same per-scene metrics (timings aside)."""

from __future__ import annotations

import json
import math

import pytest
import torch

from flowplan.core.cluster import RayConfig
from flowplan.eval.harness import evaluate


def test_ray_generate_writes_the_local_bytes(tmp_path, ray_cluster):
    pytest.importorskip("libsumo", reason="SUMO is not installed")
    from flowplan.data.sumo.generate import GenerateConfig, generate

    tiny = dict(scenarios=6, networks=("grid", "spider"), quota=2, seed=4, cache_dir=tmp_path / "nets")
    generate(GenerateConfig(out=tmp_path / "local", **tiny), progress=False)
    generate(GenerateConfig(out=tmp_path / "ray", ray=RayConfig(ray_cluster), **tiny), progress=False)
    local = {p.name: p.read_bytes() for p in sorted((tmp_path / "local").iterdir())}
    remote = {p.name: p.read_bytes() for p in sorted((tmp_path / "ray").iterdir())}
    assert len(local) == 4 and local == remote  # 3 shards and the manifest


def _no_timing(rows: list[dict]) -> list[dict]:
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()
             if k not in ("time_ms", "step_times")} for r in rows]


def test_ray_evaluate_gives_the_local_rows(tiny, tmp_path, ray_cluster):
    ck, cache, _ = tiny
    kw = dict(checkpoints={"flow": str(ck)}, samples=2, max_scenes=8)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as a Ray task of one CPU runs
    try:
        evaluate([cache], ["flow-euler-5", "goal-spline"], tmp_path / "local", **kw)
    finally:
        torch.set_num_threads(threads)
    evaluate([cache], ["flow-euler-5", "goal-spline"], tmp_path / "ray", ray=RayConfig(ray_cluster), **kw)
    for m in ("flow-euler-5", "goal-spline"):
        a = json.loads((tmp_path / "local" / "methods" / f"{m}.json").read_text())
        b = json.loads((tmp_path / "ray" / "methods" / f"{m}.json").read_text())
        assert len(a["scenes"]) == 8 and _no_timing(a["scenes"]) == _no_timing(b["scenes"])
