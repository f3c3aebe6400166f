"""The QP's clearance rows (``QPConfig.clearance``) against the plain QP, per plan: the QP stage
(predicted obstacles, rows, solves) and the whole plan of ``flow-adaptive`` on the same scenes,
the two planners interleaved scene by scene (the first pass over the scenes warms up, the
second is timed). Writes JSON with the CPU it ran on.

    python benchmarks/bench_clearance.py --data runs/val-data/sumo/scenarios-0001.tfrecord --scenes 40 \\
        --threads 2 [--checkpoint cpu-small-route] [--json benchmarks/results/clearance.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.sources import read_scenarios
from flowplan.planner import build_planner
from flowplan.planner.registry import METHOD_CLEARANCE
from flowplan.refine import QPConfig
from flowplan.refine.qp import ROUTE_TRACK_WEIGHT


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True)
    ap.add_argument("--scenes", type=int, default=40)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint", default="cpu-small-route")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    scenes = []
    for sc in read_scenarios(a.data):
        scenes.append(sc)
        if len(scenes) >= a.scenes:
            break
    planners = {name: build_planner("flow-adaptive", a.checkpoint,
                                    qp=QPConfig(w_track=ROUTE_TRACK_WEIGHT, clearance=clearance))
                for name, clearance in (("plain", None), ("clearance", METHOD_CLEARANCE))}
    times = {name: {"qp": [], "total": []} for name in planners}
    for timed in (False, True):
        for sc in scenes:
            for name, planner in planners.items():
                plan = planner.plan(sc, seed=0)
                if timed:
                    for stage in ("qp", "total"):
                        times[name][stage].append(plan.timings_ms[stage])
    out = {"command": "python benchmarks/bench_clearance.py " + " ".join(
               f"--{k} {' '.join(v) if isinstance(v, list) else v}" for k, v in vars(a).items() if v is not None),
           "machine": cpu_info(), "scenes": len(scenes), "threads": a.threads, "checkpoint": a.checkpoint,
           "clearance_m": METHOD_CLEARANCE, "rows": {}}
    for name, t in times.items():
        row = {f"{stage}_{q}_ms": float(np.percentile(t[stage], q)) for stage in t for q in (50, 90, 99)}
        out["rows"][name] = row
        print(f"{name:10s} QP stage p50 {row['qp_50_ms']:.2f} p90 {row['qp_90_ms']:.2f} p99 {row['qp_99_ms']:.2f} ms; "
              f"plan p50 {row['total_50_ms']:.1f} p90 {row['total_90_ms']:.1f} ms")
    if a.json:
        write_atomic(Path(a.json), (json.dumps(out, indent=1) + "\n").encode())


if __name__ == "__main__":
    main()
