"""Where the closed loop's goal and the training goal part: for each scene, the arc length along
the ego's logged route between the IDM goal (where an IDM driver on that route would be after the
horizon: the closed loop's goal) and the logged pose then (the paper's goal).
Positive: IDM would be further along -- the expert slowed for something IDM does not foresee.

    python benchmarks/bench_goal_gap.py --data runs/val-data/sumo --scenes 250 --stride 2 [--json OUT]
"""

from __future__ import annotations

import json

import numpy as np

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.features import FeatureConfig, logged_route
from flowplan.data.idm import idm_goal
from flowplan.data.lanes import LaneIndex

from scenes import command, scene_parser, strided


def main() -> None:
    args = scene_parser(__doc__, "goal_gap.json", scenes=250, stride=2).parse_args()
    cfg, gaps = FeatureConfig(), []
    for sc in strided(args.data, args.stride):
        if len(gaps) == args.scenes:
            break
        ego, cur, tr = sc.sdc_index, sc.current_time_index, sc.tracks
        end = cur + cfg.future
        if end >= tr.num_steps or not tr.valid[ego, end]:
            continue
        lanes = LaneIndex(sc.map)
        route = logged_route(sc, ego, cfg, lanes)
        if route is None:
            continue
        g = idm_goal(route, sc, ego, lanes, steps=cfg.future)
        s_idm, _ = route.project(g.xy)
        s_log, _ = route.project(tr.xyz[ego, end, :2])
        gaps.append(float(s_idm - s_log))
    g = np.array(gaps)
    row = {"scenes": len(g), "mean_m": float(g.mean()), "median_m": float(np.median(g)),
           "share_idm_5m_short": float((g < -5).mean()), "share_idm_5m_beyond": float((g > 5).mean()),
           "share_idm_10m_beyond": float((g > 10).mean())}
    print(f"{row['scenes']} scenes: IDM goal minus logged pose along the route, mean {row['mean_m']:.1f} m, "
          f"median {row['median_m']:.1f} m; > 5 m short {100 * row['share_idm_5m_short']:.0f} %, "
          f"> 5 m beyond {100 * row['share_idm_5m_beyond']:.0f} %, > 10 m beyond {100 * row['share_idm_10m_beyond']:.0f} %")
    cmd = command("bench_goal_gap.py", args)
    write_atomic(args.json, json.dumps({"command": cmd, "machine": cpu_info(), "result": row}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
