"""Constraint enforcement after the consistency baseline's sampler: which guidance, at what cost.

Samples each plan once (K = 1, seeded, the recorded goal given), then applies every
refinement below to the *same* raw plans: none, gradient guidance with each optimiser,
iteration cap and cost weighting, and the flow planner's QP for reference. Prints ego ADE / FDE, goal error, the mean
acceleration / yaw-rate excess over 6 m/s^2 / 0.3 rad/s and the median time per
trajectory; writes JSON. Used to choose ``GuidanceConfig``'s defaults.

    python benchmarks/bench_guidance.py --checkpoint consistency-cpu-small \\
        --data runs/val-data/cache [--samples 100] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from flowplan.data.dataset import CacheDataset
from flowplan.planner import build_planner
from flowplan.refine import QPConfig, QPRefiner, violations
from flowplan.refine.guidance import GuidanceConfig, guide
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="consistency-cpu-small", help="path or shipped name")
    ap.add_argument("--data", required=True)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "guidance.json")
    args = ap.parse_args()
    ds = CacheDataset(args.data)
    n = min(args.samples, len(ds))
    planner = build_planner("consistency-guided", args.checkpoint, qp=None)  # raw samples: refinement below
    raw, truth, goals = [], [], []
    for i in range(n):
        s = ds.sample(i)
        raw.append(planner.plan(s, num_samples=1, seed=i).ego_plan_unrefined_ego.astype(np.float64))
        truth.append(s.ego_future[:, :2].astype(np.float64))
        goals.append(np.asarray(s.goal[:2], np.float64))
    qp = QPRefiner(QPConfig())
    methods = {"none": lambda p, g: p.copy(),
               "QP (the flow planner's)": lambda p, g: qp.refine(p, np.zeros(2), goal=g, heading=0.0).positions}
    # (iterations, weights): the first weights were the old defaults. (Adam and L-BFGS steps were
    # measured here too, and dropped: docs/baselines.md)
    old = dict(w_goal=1.0, w_omega=10.0, w_track=0.0)
    grid = [(6, dict(old, w_track=1.0))] + [(it, {}) for it in (1, 2, 3, 4, 6, 12)]
    grid += [(6, dict(w_track=10.0, w_goal=10.0)), (6, dict(w_omega=10.0))]
    for iters, kw in grid:
        cfg = GuidanceConfig(max_iters=iters, **kw)
        name = f"guidance covariant, {iters} it" + ("".join(f", {k} {v:g}" for k, v in kw.items()) or ", defaults")
        methods[name] = lambda p, g, cfg=cfg: guide(p, np.zeros(2), g, cfg)[0]
    rows = []
    for name, fn in methods.items():
        ade, fde, goal_err, acc, om, ms = [], [], [], [], [], []
        for p, y, g in zip(raw, truth, goals):
            t0 = time.perf_counter()
            out = fn(p, g)
            ms.append((time.perf_counter() - t0) * 1e3)
            err = np.linalg.norm(out - y, axis=1)
            ade.append(err.mean())
            fde.append(err[-1])
            goal_err.append(np.linalg.norm(out[-1] - g))
            v = violations(np.vstack([np.zeros(2), out]), 0.1, 6.0, 0.3)
            acc.append(v.acc_mean)
            om.append(v.omega_mean)
        rows.append({"method": name, "ade": float(np.mean(ade)), "fde": float(np.mean(fde)),
                     "goal_error": float(np.mean(goal_err)), "acc_viol": float(np.mean(acc)),
                     "omega_viol": float(np.mean(om)), "median_ms": float(np.median(ms)), "samples": n})
    print(f"{n} samples of {args.data}, checkpoint {args.checkpoint}, K = 1")
    print("| refinement | ADE m | FDE m | goal error m | acc viol m/s^2 | yaw-rate viol rad/s | median ms |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['method']} | {r['ade']:.2f} | {r['fde']:.2f} | {r['goal_error']:.2f} | {r['acc_viol']:.2f} | "
              f"{r['omega_viol']:.3f} | {r['median_ms']:.2f} |")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "checkpoint": str(args.checkpoint), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
