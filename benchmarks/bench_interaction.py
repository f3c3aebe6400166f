"""How much a planner's ego plan depends on the other road users: each scene planned as
recorded, and again with every object but the ego removed (their tracks invalid at every step:
no context token, no predicted agent, no leader), same goal, same seed.

A planner that yields, follows and brakes for others moves its plan when they go; one whose
plan the goal alone decides does not. The goal is the logged ego pose 8 s ahead (the paper's
protocol), which already holds the expert's reaction to the others -- so this measures what the
planner adds to the goal, the part that matters in closed loop wherever the goal does not
foresee an object (a pedestrian, a crossing car). ``idm`` (which sees only its route leader and
ignores the goal's timing) is the yardstick that the measurement can see a reaction at all.

Reports per method the mean and median distance between the two plans at 3 s and 8 s and the
share of scenes where they differ by more than 1 m at 3 s.

    python benchmarks/bench_interaction.py --data runs/val-data/sumo --scenes 100 --stride 5 \\
        --methods idm,flow-adaptive [--checkpoints cpu-small-route,cpu-small] [--json OUT]
"""

from __future__ import annotations

import itertools
import dataclasses
import json

import numpy as np
import torch

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.core.methods import METHODS
from flowplan.planner import build_planner

from scenes import command, scene_parser, strided


def alone(scenario):
    """The scenario with every track but the ego's invalid at every step."""
    valid = np.zeros_like(scenario.tracks.valid)
    valid[scenario.sdc_index] = scenario.tracks.valid[scenario.sdc_index]
    return dataclasses.replace(scenario, tracks=dataclasses.replace(scenario.tracks, valid=valid))


def measure(planner, scenes) -> dict:
    d3, d8 = [], []
    for sc in scenes:
        a = planner.plan(sc, seed=0).ego_plan_world
        b = planner.plan(alone(sc), seed=0).ego_plan_world
        d = np.linalg.norm(a - b, axis=-1)
        d3.append(d[29])
        d8.append(d[-1])
    d3, d8 = np.array(d3), np.array(d8)
    return {"scenes": len(d3), "mean_3s_m": float(d3.mean()), "median_3s_m": float(np.median(d3)),
            "mean_8s_m": float(d8.mean()), "median_8s_m": float(np.median(d8)),
            "share_over_1m_at_3s": float((d3 > 1.0).mean())}


def main() -> None:
    ap = scene_parser(__doc__, "interaction.json", scenes=100, stride=5)
    ap.add_argument("--methods", default="idm,flow-adaptive")
    ap.add_argument("--checkpoints", default=None,
                    help="comma-separated flow checkpoints: each learned method runs once per checkpoint "
                         "(default: its shipped model)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    checkpoints = args.checkpoints.split(",") if args.checkpoints else [None]
    scenes = list(itertools.islice(strided(args.data, args.stride), args.scenes))
    rows = {}
    for m in args.methods.split(","):
        for ck in (checkpoints if METHODS[m].family == "flow" else [None]):
            name = m if ck is None else f"{m} ({ck})"
            rows[name] = r = measure(build_planner(m, ck), scenes)
            print(f"{name:<36} scenes {r['scenes']}  |d| at 3 s mean {r['mean_3s_m']:.2f} m median "
                  f"{r['median_3s_m']:.2f}  at 8 s mean {r['mean_8s_m']:.2f} median {r['median_8s_m']:.2f}  "
                  f"> 1 m at 3 s: {100 * r['share_over_1m_at_3s']:.0f} %")
    cmd = command("bench_interaction.py", args, f" --methods {args.methods}"
                  + (f" --checkpoints {args.checkpoints}" if args.checkpoints else ""))
    write_atomic(args.json, json.dumps({"command": cmd, "machine": cpu_info(), "results": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
