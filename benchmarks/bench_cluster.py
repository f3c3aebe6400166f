"""Throughput of ``--ray`` on a two-node cluster against the sum of its nodes' local throughputs.

Starts a cluster on 127.0.0.1 (:func:`flowplan.core.cluster.local_cluster`: a head and one more
node, one CPU each) and measures, on this machine,

1. preprocess: the shared real WOMD records repeated to ``--real-copies`` scenes;
2. drive: log replay with IDM agents of ``--drive-scenes`` generated scenes (``--drive-data``,
   else generated here; the first half of them from its first file, the rest from its second),
   methods idm and constant-velocity;

each as two local runs side by side, one per half of the work, each process warmed by a small
run of its own (the nodes' local throughputs, both busy at once on this machine's cores, as in
the cluster; no Ray service running), and as one ``--ray`` run over all of it on the warm
cluster, and 3. every unit's worker resident memory over the preprocess
run (the first and last unit of each worker process, and the peak). This machine's speed drifts
between runs minutes apart, so each command runs locally before the cluster starts and again
after it stops, and the
``--ray`` throughput is compared with the mean of the two local ones around it. The target
(issue 34): cluster throughput >= 0.9 x the sum of the nodes' local throughputs, with the same
outputs. ``busy`` is the share of the two workers' time the ``--ray`` run kept them working (the
rest: the last units' tail, and handing units out).

    python benchmarks/bench_cluster.py [--real-copies 4000] [--drive-scenes 80] [--json OUT]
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


def _drive_halves(root: Path, given: Path | None, scenes: int) -> list[Path]:
    """Two files of ``scenes // 2`` scenario records each: the first records of the first two
    files of ``given`` (default: scenes generated here)."""
    from flowplan.data.womd.tfrecord import TFRecordWriter, iter_records

    if given is None:
        from flowplan.data.sumo.generate import GenerateConfig, generate

        given = root / "gen"  # 4 files (one per network kind) of scenes / 2 each
        generate(GenerateConfig(out=given, scenarios=2 * scenes, seed=11, workers=2), progress=False)
    halves = []
    for i, src in enumerate(sorted(given.glob("*.tfrecord"))[:2]):
        out = root / "drive" / f"half-{i}.tfrecord"
        with TFRecordWriter(out) as w:
            n = 0
            for _, data in iter_records(src):
                if n == scenes // 2:
                    break
                w.write(data)
                n += 1
        if n < scenes // 2:
            raise SystemExit(f"{src} holds {n} scenes, fewer than --drive-scenes / 2 = {scenes // 2}")
        halves.append(out)
    return halves


def _memory(tasks: list[dict]) -> dict:
    by_pid: dict[int, list[dict]] = {}
    for t in tasks:
        by_pid.setdefault(t["pid"], []).append(t)
    return {"workers": [{"pid": pid, "units": len(ts), "first_rss_mb": round(ts[0]["rss_mb"], 1),
                         "last_rss_mb": round(ts[-1]["rss_mb"], 1), "peak_rss_mb": round(max(t["peak_rss_mb"] for t in ts), 1)}
                        for pid, ts in by_pid.items()]}


def _timed(fn, warm: dict, kwargs: dict, queue) -> None:
    fn(**warm)  # as the cluster's workers are: imports done, compiled code loaded
    t = time.perf_counter()
    fn(**kwargs)
    queue.put(time.perf_counter() - t)


def _side_by_side(fn, warm: list[dict], jobs: list[dict]) -> list[float]:
    """Run ``fn(**job)`` for every job at once, each in its own process (as the cluster's nodes
    run at once on this machine's cores) after a small ``warm`` run of its own; the wall time of
    each job."""
    ctx = mp.get_context("spawn")
    queues = [ctx.Queue() for _ in jobs]
    procs = [ctx.Process(target=_timed, args=(fn, w, job, q)) for w, job, q in zip(warm, jobs, queues)]
    for p in procs:
        p.start()
    walls = [q.get() for q in queues]
    for p in procs:
        p.join()
    return walls


def _busy(tasks: list[dict], wall: float, cpus: int = 2) -> float:
    return sum(t["wall_s"] for t in tasks) / (cpus * wall)


def _row(work: str, unit: str, local: list[list[float]], ray: float, busy: float, identical: bool) -> dict:
    sums = [sum(x) for x in local]
    mean = sum(sums) / len(sums)
    return {"work": work, "unit": unit, "local_nodes": [[round(x, 2) for x in run] for run in local],
            "local_sum_mean": mean, "ray_2_nodes": ray, "ratio_to_sum": ray / mean, "busy": busy,
            "identical": identical}


class _Preprocess:
    """The preprocess row: its inputs, its local runs and its ``--ray`` run."""

    def __init__(self, root: Path, copies: int):
        self.root, self.copies = root, copies
        self.real = _real_input(root, copies)
        self.warm = _real_input(root, 16, "warm")
        self.records = [min(64, copies - 64 * j) for j in range(-(-copies // 64))]  # per unit
        self.local_runs: list[list[float]] = []

    def local(self) -> None:
        from flowplan.data.preprocess import preprocess

        tag = len(self.local_runs)
        warm = [dict(paths=[self.warm], cache=self.root / f"c-warm-{tag}-{i}", progress=False, records_per_unit=4)
                for i in range(2)]
        walls = _side_by_side(preprocess, warm, [dict(paths=[self.real], cache=self.root / f"c-local-{tag}-{i}",
                                                      workers=1, progress=False, shard=(i, 2)) for i in range(2)])
        self.local_runs.append([sum(self.records[i::2]) / w for i, w in enumerate(walls)])

    def ray(self, address: str) -> None:
        from flowplan.core.cluster import RayConfig
        from flowplan.data.preprocess import preprocess

        ray = RayConfig(address)
        preprocess([self.warm], self.root / "c-warm-ray", progress=False, ray=ray, records_per_unit=4)
        t = time.perf_counter()
        summary = preprocess([self.real], self.root / "c-ray", workers=1, progress=False, ray=ray)
        self.wall, self.tasks = time.perf_counter() - t, summary["cluster"]["tasks"]

    def row(self) -> dict:
        def local_shard(name):  # each shard is in exactly one of the two local halves
            (where,) = [self.root / f"c-local-0-{i}" / "shards" / name for i in range(2)
                        if (self.root / f"c-local-0-{i}" / "shards" / name).exists()]
            return where

        same = all((local_shard(p.name) / f.name).read_bytes() == f.read_bytes()
                   for p in (self.root / "c-ray" / "shards").iterdir() for f in p.iterdir())
        return _row(f"preprocess, real WOMD ({self.copies} scenes)", "scenes/s", self.local_runs,
                    self.copies / self.wall, _busy(self.tasks, self.wall), same)


def _count(report: dict) -> int:
    return sum(len(rows) for rows in report["per_rollout"].values())


class _Drive:
    """The drive row: two files of half the scenes each, local runs of one file each side by
    side, and one ``--ray`` run over both."""

    def __init__(self, root: Path, given: Path | None, scenes: int):
        self.root = root
        self.halves = _drive_halves(root, given, scenes)
        self.warm = self.halves[0].parent / "warm"
        self.warm.mkdir()
        shutil.copy(self.halves[0], self.warm / "half-0.tfrecord")
        self.cfg = dict(sim="replay", methods=("idm", "constant-velocity"), agents="idm", scenes=None)
        self.local_runs: list[list[float]] = []

    def local(self) -> None:
        from flowplan.sim.drive import DriveConfig, drive

        tag = len(self.local_runs)
        warm = [dict(cfg=DriveConfig(out=self.root / f"d-warm-{tag}-{i}", data=(str(self.warm),),
                                     **{**self.cfg, "scenes": 4}), progress=False) for i in range(2)]
        outs = [self.root / f"d-local-{tag}-{i}" for i in range(2)]
        walls = _side_by_side(drive, warm, [dict(cfg=DriveConfig(out=o, data=(str(f),), **self.cfg), progress=False)
                                            for o, f in zip(outs, self.halves)])
        reports = [json.loads((o / "metrics.json").read_text())["groups"]["replay-idm"] for o in outs]
        self.local_runs.append([_count(r) / w for r, w in zip(reports, walls)])
        self.local_reports = reports

    def ray(self, address: str) -> None:
        from flowplan.core.cluster import RayConfig
        from flowplan.sim.drive import DriveConfig, drive

        ray = RayConfig(address)
        drive(DriveConfig(out=self.root / "d-warm-ray", data=(str(self.warm),), ray=ray, **{**self.cfg, "scenes": 4}),
              progress=False)
        t = time.perf_counter()
        self.report = drive(DriveConfig(out=self.root / "d-ray", data=tuple(str(f) for f in self.halves), ray=ray,
                                        **self.cfg), progress=False)
        self.wall = time.perf_counter() - t

    def row(self) -> dict:
        n, rep = _count(self.report), self.report
        same = n == sum(_count(r) for r in self.local_reports) and all(
            a["per_rollout"][m][s]["score"] == rep["per_rollout"][m][s]["score"]
            for a in self.local_reports for m in a["per_rollout"] for s in a["per_rollout"][m])
        return _row(f"drive, replay IDM agents ({n} drives)", "drives/s", self.local_runs, n / self.wall,
                    _busy(rep["cluster"]["tasks"], self.wall), same)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--real-copies", type=int, default=4000)
    ap.add_argument("--drive-data", type=Path, default=None, help="a folder of WOMD Scenario files to replay "
                                                                   "(default: generated); its first two files are used")
    ap.add_argument("--drive-scenes", type=int, default=80)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "cluster.json")
    args = ap.parse_args()

    from flowplan.core.cluster import local_cluster
    from flowplan.core.machine import cpu_info

    root = Path(tempfile.mkdtemp(prefix="bench-cluster-"))
    try:
        work = [_Preprocess(root, args.real_copies), _Drive(root, args.drive_data, args.drive_scenes)]
        for w in work:  # before the cluster starts: its services would share the cores
            w.local()
        with local_cluster(nodes=2, cpus=1) as address:
            for w in work:
                w.ray(address)
        for w in work:
            w.local()
        rows = [w.row() for w in work]
        memory = _memory(work[0].tasks)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'work':<44}{'local, per node (before; after)':>34}{'ray, 2 nodes':>14}{'/ sum':>7}{'busy':>6}{'same':>6}")
    for r in rows:
        per = "; ".join(" + ".join(f"{x:g}" for x in run) for run in r["local_nodes"])
        print(f"{r['work']:<44}{per:>34}{r['ray_2_nodes']:>14.2f}{r['ratio_to_sum']:>7.2f}{r['busy']:>6.2f}"
              f"{str(r['identical']):>6}")
    for w in memory.get("workers", []):
        print(f"worker {w['pid']}: {w['units']} units, RSS {w['first_rss_mb']} -> {w['last_rss_mb']} MB, "
              f"peak {w['peak_rss_mb']} MB")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"command": "python benchmarks/bench_cluster.py", "machine": cpu_info(),
                                     "rows": rows, "memory": memory}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
