"""Adaptive stepping against fixed Euler at equal NFE (the paper's central claim), as a curve.

On the first ``--samples`` scenes of a cache, K = 1, the recorded goal given, seeded: the
flow checkpoint's raw samples (no QP) with Euler-N for several N and with the adaptive sampler
for several eta (its calibrated eta times a factor), each reported as mean NFE, ego ADE, median
jerk before the QP and goal error; then the same after the QP. Also the raw path length of
every method against the recorded one (DDPM's path inflation, paper section V).

    python benchmarks/bench_fidelity.py --checkpoint cpu-small --data runs/demo/cache [--samples 100]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from flowplan.checkpoint import load_checkpoint
from flowplan.core.constants import DT
from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.dataset import CacheDataset
from flowplan.eval.metrics import path_length
from flowplan.planner import SamplerConfig, build_planner

REPO = Path(__file__).resolve().parents[1]


def run(planner, samples, refined: bool) -> dict:
    ade, jerk, goal, nfe, length = [], [], [], [], []
    for i, s in enumerate(samples):
        plan = planner.plan(s, num_samples=1, seed=i)
        p = plan.ego_samples_ego[0] if refined else plan.ego_states_ego[0, :, :2]
        truth = s.ego_future[:, :2].astype(np.float64)
        ade.append(np.linalg.norm(p - truth, axis=1).mean())
        path = np.vstack([np.zeros(2), p])
        jerk.append(np.median(np.linalg.norm(np.diff(path, n=3, axis=0), axis=1)) / DT**3)
        goal.append(np.linalg.norm(p[-1] - s.goal[:2]))
        nfe.append(float(plan.nfe.mean()))
        length.append(path_length(path))
    return {"nfe": float(np.mean(nfe)), "ade": float(np.mean(ade)), "median_jerk": float(np.median(jerk)),
            "goal_error": float(np.mean(goal)), "path_length": float(np.mean(length))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default="cpu-small")
    ap.add_argument("--baselines", nargs="*", default=["diffusion-cpu-small", "consistency-cpu-small",
                                                       "transformer-cpu-small"])
    ap.add_argument("--data", required=True)
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "fidelity.json")
    args = ap.parse_args()
    ds = CacheDataset(args.data)
    samples = [ds.sample(i) for i in range(min(args.samples, len(ds)))]
    truth_len = float(np.mean([path_length(np.vstack([np.zeros(2), s.ego_future[:, :2]])) for s in samples]))
    ck = load_checkpoint(args.checkpoint)
    eta0 = (ck.sampler or {}).get("eta", 0.1)
    rows = []
    for refined in (False, True):
        qp = "method" if refined else None
        for n in (1, 2, 3, 5, 8, 12, 20, 50):
            p = build_planner("flow-adaptive", ck, sampler=SamplerConfig(method="euler", steps=n), qp=qp)
            rows.append({"sampler": f"euler-{n}", "qp": refined, **run(p, samples, refined)})
            print(rows[-1], flush=True)
        for f in (0.25, 0.5, 1.0, 2.0, 4.0):
            p = build_planner("flow-adaptive", ck, sampler=SamplerConfig(eta=eta0 * f), qp=qp)
            rows.append({"sampler": f"adaptive eta {eta0 * f:.3g}", "qp": refined, **run(p, samples, refined)})
            print(rows[-1], flush=True)
    others = []
    for method, name in (("ddpm-10", 0), ("ddpm-20", 0), ("ddim", 0), ("consistency-guided", 1), ("transformer", 2)):
        if len(args.baselines) <= name:
            continue
        p = build_planner(method, args.baselines[name], qp=None)
        others.append({"method": method, **run(p, samples, False)})
        print(others[-1], flush=True)
    print(f"\n{len(samples)} scenes of {args.data}; checkpoint {args.checkpoint}; K = 1; recorded path length "
          f"{truth_len:.2f} m\n")
    print("| sampler | QP | NFE | ADE m | median jerk m/s^3 | goal error m | path length m |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['sampler']} | {'yes' if r['qp'] else 'no'} | {r['nfe']:.2f} | {r['ade']:.2f} | "
              f"{r['median_jerk']:.1f} | {r['goal_error']:.2f} | {r['path_length']:.2f} |")
    print("\n| method (raw) | NFE | ADE m | median jerk m/s^3 | goal error m | path length m |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in others:
        print(f"| {r['method']} | {r['nfe']:.2f} | {r['ade']:.2f} | {r['median_jerk']:.1f} | {r['goal_error']:.2f} | "
              f"{r['path_length']:.2f} |")
    write_atomic(args.json, json.dumps({"machine": cpu_info(), "checkpoint": args.checkpoint, "data": args.data, "scenes": len(samples),
                                        "recorded_path_length": truth_len, "flow": rows, "baselines": others},
                                       indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
