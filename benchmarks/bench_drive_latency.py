"""Per-tick planner latency in the closed loop, on a machine left alone (the tables of
``flowplan drive`` report latency too, but a long benchmark run usually shares its cores).

Drives ``--scenes`` SUMO catalogue scenes with each method (fresh output folder), then
prints p50 / p90 / p99 / max of the planner's wall time per tick, and the share of ticks
within the 50 ms of a 20 Hz loop and the 100 ms of a 10 Hz one; writes JSON.

    python benchmarks/bench_drive_latency.py --methods idm,flow-adaptive,flow-adaptive-guarded \\
        --scenes 5 --threads 2 [--backend torch-graph] [--json benchmarks/results/drive_latency.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import torch

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.sim.drive import DriveConfig, drive
from flowplan.sim.rollout import Rollout

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="idm,flow-adaptive,flow-adaptive-guarded")
    ap.add_argument("--scenes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the planner (set before the drive)")
    ap.add_argument("--backend", default="torch", choices=("torch", "torch-graph", "onnx"), help="of the flow methods")
    ap.add_argument("--checkpoint", default=None, help="the flow methods' checkpoint (default: the shipped model)")
    ap.add_argument("--json", default=str(REPO / "benchmarks" / "results" / "drive_latency.json"))
    args = ap.parse_args()
    os.environ["OMP_NUM_THREADS"] = str(args.threads)  # the scene worker is a spawned child: it reads this
    torch.set_num_threads(args.threads)
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    with tempfile.TemporaryDirectory() as tmp:
        cfg = DriveConfig(sim="sumo", methods=("log",) + tuple(m for m in methods if m != "log"), out=Path(tmp),
                          scenes=args.scenes, seed=args.seed, backend=args.backend,
                          checkpoints={"flow": args.checkpoint} if args.checkpoint else {})
        drive(cfg, progress=False)
        rows = {}
        for m in methods:
            lat = [Rollout.load(f).latency_ms for f in sorted((Path(tmp) / "rollouts" / "sumo").glob(f"*/{m}.npz"))]
            x = np.concatenate([v[np.isfinite(v)] for v in lat]) if lat else np.zeros(0)
            if not len(x):
                continue
            rows[m] = {"ticks": int(len(x)), "p50_ms": float(np.percentile(x, 50)), "p90_ms": float(np.percentile(x, 90)),
                       "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max()),
                       "within_50ms": float((x <= 50).mean()), "within_100ms": float((x <= 100).mean())}
    print(f"{'method':<24} {'ticks':>6} {'p50':>7} {'p90':>7} {'p99':>7} {'max':>7} {'<=50ms':>7} {'<=100ms':>8}")
    for m, r in rows.items():
        print(f"{m:<24} {r['ticks']:>6} {r['p50_ms']:>7.1f} {r['p90_ms']:>7.1f} {r['p99_ms']:>7.1f} {r['max_ms']:>7.1f} "
              f"{100 * r['within_50ms']:>6.1f}% {100 * r['within_100ms']:>7.1f}%")
    out = {"machine": {**cpu_info(), "threads": args.threads},
           "scenes": args.scenes, "seed": args.seed, "backend": args.backend,
           "checkpoint": args.checkpoint,
           "methods": rows}
    write_atomic(Path(args.json), json.dumps(out, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
