"""The QP inside online ticks: the working set carried from tick to tick
(``OnlinePlanner(carry_qp_rows=True)``, the default) against each tick's QP starting afresh.

Two online planners on the same weights replay the same logged scenes (the expert drives, so
both see the same observations and goals) and plan every tick, interleaved tick by tick (the
machine's speed drifts between minutes). Per planner: the interior-point solves per tick, the
QP stage's p50 / p90 / mean (ms), and the largest difference between the two planners' ego
plans (m) -- the carried rows change the rounds, not the optimum. The first ``--skip`` ticks of
each scene are left out of the timings. Prints a table and writes JSON.

    python benchmarks/bench_qp_online.py [--checkpoint cpu-small | --preset paper]
        [--data FILE ...] [--scenes 3] [--ticks 30] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import torch

from flowplan.data.sources import read_scenarios
from flowplan.bench.latency import untrained_checkpoint
from flowplan.planner import build_planner
from flowplan.planner.online import OnlinePlanner
from flowplan.sim.replay import NotDrivable, ReplaySim
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]
DATA = [REPO.parent / "shared" / "data" / "womd" / "womd_scenario_input.tfrecord",
        REPO.parent / "shared" / "data" / "womd" / "motion_data_one_scenario.tfrecord",
        REPO / "runs" / "demo" / "data" / "scenarios-0002.tfrecord"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default=None, help="a checkpoint (default: seeded weights of --preset)")
    ap.add_argument("--preset", default="paper", help="the preset of the seeded weights without --checkpoint")
    ap.add_argument("--data", nargs="+", type=Path, default=None, help="scenario files (one scene read from each)")
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--ticks", type=int, default=30)
    ap.add_argument("--skip", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "qp_online.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    files = [f for f in (args.data or DATA) if Path(f).exists()]
    if not files:
        raise SystemExit("bench_qp_online: none of the scenario files exists (--data)")
    with tempfile.TemporaryDirectory(prefix="flowplan-qp-online-") as tmp:
        ck = args.checkpoint or untrained_checkpoint(args.preset, Path(tmp) / f"{args.preset}-untrained.pt")
        precision = "bf16-gemm" if args.checkpoint is None else "fp32"
        planners = {carry: OnlinePlanner(build_planner("flow-adaptive", ck, backend="torch", threads=args.threads,
                                                       precision=precision),
                                         carry_qp_rows=carry) for carry in (False, True)}
        stats = {carry: {"solves": [], "qp_ms": []} for carry in planners}
        diff, used = 0.0, 0
        for f in files:
            if used == args.scenes:
                break
            sc = next(iter(read_scenarios([f])), None)
            if sc is None:
                continue
            try:
                sims = {carry: ReplaySim(sc, ticks=args.ticks) for carry in planners}
            except NotDrivable:
                continue
            used += 1
            for k in range(min(s.ticks for s in sims.values())):
                plans = {}
                for carry, online in planners.items():
                    sim = sims[carry]
                    obs = sim.world.observe(sim.t)
                    plans[carry] = online.plan(obs, goal=sim.goal(obs), num_samples=1, seed=k)
                    if k >= args.skip:
                        stats[carry]["solves"].append(plans[carry].qp_solves)
                        stats[carry]["qp_ms"].append(plans[carry].timings_ms["qp"])
                    sim.advance(None)
                diff = max(diff, float(np.abs(plans[True].ego_plan_world - plans[False].ego_plan_world).max()))
    rows = []
    print(f"checkpoint {args.checkpoint or args.preset + ' (seeded, untrained)'}, {used} scene(s) x {args.ticks} "
          f"ticks ({args.skip} skipped each), {args.threads} threads")
    print("| QP working set | solves per tick (mean) | QP p50 (ms) | QP p90 (ms) | QP mean (ms) |")
    print("| --- | --- | --- | --- | --- |")
    for carry, s in stats.items():
        q = np.array(s["qp_ms"])
        row = {"carry_qp_rows": carry, "ticks": len(q), "solves_mean": float(np.mean(s["solves"])),
               "solves_hist": np.bincount(s["solves"]).tolist(), "qp_p50_ms": float(np.median(q)),
               "qp_p90_ms": float(np.percentile(q, 90)), "qp_mean_ms": float(q.mean())}
        rows.append(row)
        print(f"| {'carried' if carry else 'afresh'} | {row['solves_mean']:.2f} | {row['qp_p50_ms']:.2f} | "
              f"{row['qp_p90_ms']:.2f} | {row['qp_mean_ms']:.2f} |")
    print(f"largest ego plan difference, carried against afresh: {diff:.2g} m")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "checkpoint": str(args.checkpoint or args.preset), "scenes": used,
                                     "ticks": args.ticks, "skip": args.skip,
                                     "max_plan_difference_m": diff, "rows": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
