"""Plan quality of a checkpoint per sampler, with and without the QP, on a cache.

Ego ADE / FDE against the recorded future (K = 1, the recorded goal given, as
in the paper), mean NFE, and the mean acceleration / yaw-rate excess over 6 m/s^2
and 0.3 rad/s of the returned plan; median plan time. A quick check for the
planner; the full harness with the paper's tables is ``flowplan evaluate``.

    python benchmarks/bench_plan_quality.py --checkpoint cpu-small \\
        --data runs/val-data/cache [--samples 200] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flowplan.data.dataset import CacheDataset
from flowplan.core.constants import DT, PAPER_LIMITS
from flowplan.planner import SamplerConfig, build_planner
from flowplan.refine import QPConfig, violations
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="cpu-small", help="flow checkpoint: path or shipped name")
    ap.add_argument("--data", required=True)
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "plan_quality.json")
    args = ap.parse_args()
    ds = CacheDataset(args.data)
    samples = [ds.sample(i) for i in range(min(args.samples, len(ds)))]
    euler = lambda n: SamplerConfig(method="euler", steps=n)  # noqa: E731
    configs = {"adaptive (calibrated) + QP": (None, QPConfig()), "adaptive, no QP": (None, None),
               "euler-5 + QP": (euler(5), QPConfig()), "euler-5, no QP": (euler(5), None),
               "euler-50 + QP": (euler(50), QPConfig())}
    rows = []
    for name, (sampler, qp) in configs.items():
        planner = build_planner("flow-adaptive", args.checkpoint, sampler=sampler, qp=qp)
        ade, fde, nfe, acc, om, ms = [], [], [], [], [], []
        for i, s in enumerate(samples):
            plan = planner.plan(s, num_samples=1, seed=i)
            err = np.linalg.norm(plan.ego_plan_ego - s.ego_future[:, :2], axis=1)
            ade.append(err.mean())
            fde.append(err[-1])
            nfe.append(plan.nfe.mean())
            ms.append(plan.timings_ms["total"])
            v = violations(np.vstack([np.zeros(2), plan.ego_plan_ego]), DT, PAPER_LIMITS.a_lim, PAPER_LIMITS.w_lim)
            acc.append(v.acc_mean)
            om.append(v.omega_mean)
        rows.append({"method": name, "ade": float(np.mean(ade)), "fde": float(np.mean(fde)),
                     "nfe": float(np.mean(nfe)), "acc_viol": float(np.mean(acc)), "omega_viol": float(np.mean(om)),
                     "median_ms": float(np.median(ms)), "samples": len(samples)})
    print(f"{len(samples)} samples of {args.data}, checkpoint {args.checkpoint}")
    print("| method | ADE m | FDE m | NFE | acc viol m/s^2 | yaw-rate viol rad/s | median ms |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['method']} | {r['ade']:.2f} | {r['fde']:.2f} | {r['nfe']:.2f} | {r['acc_viol']:.3f} | "
              f"{r['omega_viol']:.3f} | {r['median_ms']:.1f} |")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
