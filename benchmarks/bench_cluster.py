"""Throughput of ``--ray`` on a two-node cluster against the sum of its nodes' local throughputs.

Starts a cluster on 127.0.0.1 (:func:`flowplan.core.cluster.local_cluster`: a head and one more
node, one CPU each) and measures, on this machine:

1. preprocess: the shared real WOMD records repeated to ``--real-copies`` scenes; a local run
   with one worker (one node's throughput) against the same run with ``--ray``;
2. drive: log replay with IDM agents of ``--drive-scenes`` generated scenes (``--drive-data``,
   else generated here), methods idm and constant-velocity; locally (one process) and with
   ``--ray``;
3. memory: every unit's worker resident memory over the preprocess run (first and last unit of
   each worker process, and the peak).

The target (issue 34): cluster throughput >= 0.9 x the sum of the nodes' local throughputs.
Both nodes share this machine's cores, so "the sum" is twice the one-worker run.

    python benchmarks/bench_cluster.py [--real-copies 1000] [--drive-scenes 40] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "womd"


def _real_input(root: Path, copies: int, name: str = "real") -> Path:
    from flowplan.data.womd.tfrecord import TFRecordWriter, iter_records

    recs = [d for p in ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord")
            for _, d in iter_records(REAL / p)]
    with TFRecordWriter(root / name / "real.tfrecord") as w:
        for k in range(copies):
            w.write(recs[k % len(recs)])
    return root / name


def _drive_data(root: Path, given: Path | None, scenes: int) -> Path:
    if given is not None:
        return given
    from flowplan.data.sumo.generate import GenerateConfig, generate

    generate(GenerateConfig(out=root / "gen", scenarios=scenes, seed=11, workers=2), progress=False)
    return root / "gen"


def _memory(tasks: list[dict]) -> dict:
    by_pid: dict[int, list[dict]] = {}
    for t in tasks:
        by_pid.setdefault(t["pid"], []).append(t)
    return {"workers": [{"pid": pid, "units": len(ts), "first_rss_mb": round(ts[0]["rss_mb"], 1),
                         "last_rss_mb": round(ts[-1]["rss_mb"], 1), "peak_rss_mb": round(max(t["peak_rss_mb"] for t in ts), 1)}
                        for pid, ts in by_pid.items()]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real-copies", type=int, default=1000)
    ap.add_argument("--drive-data", type=Path, default=None, help="WOMD Scenario files to replay (default: generated)")
    ap.add_argument("--drive-scenes", type=int, default=40)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "cluster.json")
    args = ap.parse_args()

    from flowplan.core.cluster import RayConfig, local_cluster
    from flowplan.core.machine import cpu_info
    from flowplan.data.preprocess import preprocess
    from flowplan.sim.drive import DriveConfig, drive

    root = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    rows, memory = [], {}
    try:
        real = _real_input(root, args.real_copies)
        gen = _drive_data(root, args.drive_data, args.drive_scenes)
        drive_cfg = DriveConfig(sim="replay", methods=("idm", "constant-velocity"), out=root / "d-local",
                                data=(str(gen),), agents="idm", scenes=args.drive_scenes)
        t = time.perf_counter()
        preprocess([real], root / "c-local", workers=1, progress=False)
        local_pre = args.real_copies / (time.perf_counter() - t)
        t = time.perf_counter()
        rep = drive(drive_cfg, progress=False)
        n_drives = sum(s["rollouts"] for s in rep["summary"].values())
        local_drive = n_drives / (time.perf_counter() - t)
        with local_cluster(nodes=2, cpus=1) as address:
            ray = RayConfig(address)
            # the workers start (and import flowplan) on a small run first
            preprocess([_real_input(root, 16, "warm")], root / "c-warm", progress=False, ray=ray, records_per_unit=4)
            t = time.perf_counter()
            summary = preprocess([real], root / "c-ray", workers=1, progress=False, ray=ray)
            ray_pre = args.real_copies / (time.perf_counter() - t)
            memory = _memory(summary["cluster"]["tasks"])
            t = time.perf_counter()
            rep_ray = drive(DriveConfig(**{**drive_cfg.__dict__, "out": root / "d-ray", "ray": ray}), progress=False)
            ray_drive = sum(s["rollouts"] for s in rep_ray["summary"].values()) / (time.perf_counter() - t)
        same_cache = all((root / "c-local" / p.relative_to(root / "c-ray")).read_bytes() == p.read_bytes()
                         for p in (root / "c-ray").rglob("*") if p.is_file())
        same_drive = all(rep["per_rollout"][m][s]["score"] == rep_ray["per_rollout"][m][s]["score"]
                         for m in rep["per_rollout"] for s in rep["per_rollout"][m])
        rows = [{"work": f"preprocess, real WOMD ({args.real_copies} scenes)", "unit": "scenes/s", "local_1_worker": local_pre,
                 "ray_2_nodes": ray_pre, "ratio_to_sum": ray_pre / (2 * local_pre), "identical": same_cache},
                {"work": f"drive, replay IDM agents ({n_drives} drives)", "unit": "drives/s", "local_1_worker": local_drive,
                 "ray_2_nodes": ray_drive, "ratio_to_sum": ray_drive / (2 * local_drive), "identical": same_drive}]
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'work':<44}{'local 1 worker':>15}{'ray 2 nodes':>13}{'/ sum':>7}{'same':>6}")
    for r in rows:
        print(f"{r['work']:<44}{r['local_1_worker']:>11.1f} {r['unit'][:-2]:<3}{r['ray_2_nodes']:>10.1f}   "
              f"{r['ratio_to_sum']:>6.2f}{str(r['identical']):>6}")
    for w in memory.get("workers", []):
        print(f"worker {w['pid']}: {w['units']} units, RSS {w['first_rss_mb']} -> {w['last_rss_mb']} MB, "
              f"peak {w['peak_rss_mb']} MB")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"command": "python benchmarks/bench_cluster.py", "machine": cpu_info(),
                                     "rows": rows, "memory": memory}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
