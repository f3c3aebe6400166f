"""Throughput of ``--ray`` on a two-node cluster against the sum of its nodes' local throughputs.

Starts a cluster on 127.0.0.1 (:func:`flowplan.core.cluster.local_cluster`: a head and one more
node, one CPU each) and measures, on this machine,

1. preprocess: the shared real WOMD records repeated to ``--real-copies`` scenes;
2. drive: log replay with IDM agents of ``--drive-scenes`` generated scenes (``--drive-data``,
   else generated here; half from each of its first two files), methods idm and
   constant-velocity;

each as two local runs side by side, one per half of the work (the nodes' local throughputs,
both busy at once on this machine's cores, as in the cluster), and as ``--ray`` runs over all of
it on the warm cluster; and 3. every unit's worker resident memory over the preprocess run (the
first and last unit of each worker process, and the peak). The target (issue 34): cluster
throughput >= 0.9 x the sum of the nodes' local throughputs, with the same outputs.

    python benchmarks/bench_cluster.py [--real-copies 1000] [--drive-scenes 40] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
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


def _timed(fn, kwargs: dict, queue) -> None:
    t = time.perf_counter()
    fn(**kwargs)
    queue.put(time.perf_counter() - t)


def _side_by_side(fn, jobs: list[dict]) -> list[float]:
    """Run ``fn(**job)`` for every job at once, each in its own process (as the cluster's nodes
    run at once on this machine's cores); the wall time of each."""
    ctx = mp.get_context("spawn")
    queues = [ctx.Queue() for _ in jobs]
    procs = [ctx.Process(target=_timed, args=(fn, job, q)) for job, q in zip(jobs, queues)]
    for p in procs:
        p.start()
    walls = [q.get() for q in queues]
    for p in procs:
        p.join()
    return walls


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real-copies", type=int, default=1000)
    ap.add_argument("--drive-data", type=Path, default=None, help="a folder of WOMD Scenario files to replay "
                                                                   "(default: generated); its first two files are used")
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
        files = sorted(str(p) for p in _drive_data(root, args.drive_data, args.drive_scenes).glob("*.tfrecord"))[:2]
        half = args.drive_scenes // 2
        cfg = dict(sim="replay", methods=("idm", "constant-velocity"), agents="idm", scenes=half)
        # each node's local throughput, both nodes busy at once: half the work each
        pre = _side_by_side(preprocess, [dict(paths=[real], cache=root / f"c-local-{i}", workers=1, progress=False,
                                              shard=(i, 2)) for i in range(2)])
        drv = _side_by_side(drive, [dict(cfg=DriveConfig(out=root / f"d-local-{i}", data=(f,), **cfg), progress=False)
                                    for i, f in enumerate(files)])
        n_drives = 2 * len(cfg["methods"]) * half
        records = [min(64, args.real_copies - 64 * j) for j in range(-(-args.real_copies // 64))]  # per unit
        local_pre = [sum(records[i::2]) / w for i, w in enumerate(pre)]
        local_drive = [len(cfg["methods"]) * half / w for w in drv]
        with local_cluster(nodes=2, cpus=1) as address:
            ray = RayConfig(address)
            # the workers start (and import what each command needs) on a small run first
            preprocess([_real_input(root, 16, "warm")], root / "c-warm", progress=False, ray=ray, records_per_unit=4)
            t = time.perf_counter()
            summary = preprocess([real], root / "c-ray", workers=1, progress=False, ray=ray)
            ray_pre = args.real_copies / (time.perf_counter() - t)
            memory = _memory(summary["cluster"]["tasks"])
            drive(DriveConfig(out=root / "d-warm", data=(files[0],), ray=ray, **{**cfg, "scenes": 4}), progress=False)
            reports = []
            t = time.perf_counter()
            for i, f in enumerate(files):  # one run per file (as the local halves), the files' scenes on both nodes
                reports.append(drive(DriveConfig(out=root / f"d-ray-{i}", data=(f,), ray=ray, **cfg), progress=False))
            ray_drive = n_drives / (time.perf_counter() - t)
        local_rep = [json.loads((root / f"d-local-{i}" / "metrics.json").read_text())["groups"]["replay-idm"]
                     for i in range(len(files))]
        def local_shard(name):  # each shard is in exactly one of the two local halves
            (where,) = [root / f"c-local-{i}" / "shards" / name for i in range(2)
                        if (root / f"c-local-{i}" / "shards" / name).exists()]
            return where

        same_cache = all((local_shard(p.name) / f.name).read_bytes() == f.read_bytes()
                         for p in (root / "c-ray" / "shards").iterdir() for f in p.iterdir())
        same_drive = all(a["per_rollout"][m][s]["score"] == b["per_rollout"][m][s]["score"]
                         for a, b in zip(local_rep, reports) for m in a["per_rollout"] for s in a["per_rollout"][m])
        rows = [{"work": f"preprocess, real WOMD ({args.real_copies} scenes)", "unit": "scenes/s",
                 "local_nodes": [round(x, 1) for x in local_pre], "ray_2_nodes": ray_pre,
                 "ratio_to_sum": ray_pre / sum(local_pre), "identical": same_cache},
                {"work": f"drive, replay IDM agents ({n_drives} drives)", "unit": "drives/s",
                 "local_nodes": [round(x, 2) for x in local_drive], "ray_2_nodes": ray_drive,
                 "ratio_to_sum": ray_drive / sum(local_drive), "identical": same_drive}]
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'work':<44}{'local, per node':>18}{'ray, 2 nodes':>14}{'/ sum':>7}{'same':>6}")
    for r in rows:
        per = " + ".join(f"{x:g}" for x in r["local_nodes"])
        print(f"{r['work']:<44}{per:>18}{r['ray_2_nodes']:>14.2f}{r['ratio_to_sum']:>7.2f}{str(r['identical']):>6}")
    for w in memory.get("workers", []):
        print(f"worker {w['pid']}: {w['units']} units, RSS {w['first_rss_mb']} -> {w['last_rss_mb']} MB, "
              f"peak {w['peak_rss_mb']} MB")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"command": "python benchmarks/bench_cluster.py", "machine": cpu_info(),
                                     "rows": rows, "memory": memory}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
