"""Which reference should the predicted agents' residual start from: constant velocity (today's)
or following their lane (issue 32, item 3)?

For each scene, the agents the planner predicts (the 5 nearest the ego within 10 m at the current
step, :func:`flowplan.data.features.select_agents`) and, as a larger sample, every vehicle and
cyclist within 50 m, each extrapolated from its current state only:

- ``constant-velocity``: p0 + v0 t (:func:`flowplan.paths.reference.constant_velocity`);
- ``lane-following``: along its lane's centre line at its current speed, its offset from the lane
  decaying over 3 s (or kept) -- the ego's route-following reference
  (:func:`flowplan.paths.reference.route_following` without a goal) on the lane the agent is on
  (:func:`flowplan.data.lanes.route_along` of its current pose: the nearest heading-aligned lane
  point within 2 m, continued along the straightest exits), constant velocity where no lane is
  near or the agent is a pedestrian.

Reports the mean displacement from the logged position at 1, 3 and 8 s (where the log is valid)
per agent group and type, and the share of agents that had a lane.

    python benchmarks/bench_agent_reference.py --data runs/val-data/sumo --scenes 250 --stride 2 [--json OUT]
"""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import torch

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.features import FeatureConfig, route_ahead, select_agents, rotate_to_ego, from_ego_frame
from flowplan.data.lanes import LaneIndex, route_along
from flowplan.data.types import ObjectType
from flowplan.paths.reference import constant_velocity, route_following

from scenes import command, scene_parser, strided

HORIZONS = {"1s": 10, "3s": 30, "8s": 80}
TF = 80
#: the lane-following variants: the agent's offset from the lane's centre line decays over this many
#: seconds (the ego's route reference: 3 s), or is kept
SETTLE = {"lane-following": 3.0, "lane-following, offset kept": 1e9}


def extrapolate(scenario, index: LaneIndex, agent: int, cur: int, cfg: FeatureConfig):
    """((TF, 2) world positions at constant velocity, [(TF, 2) lane-following per :data:`SETTLE`], had a lane)."""
    tr = scenario.tracks
    xy, v, h = tr.xyz[agent, cur, :2].astype(np.float64), tr.velocity[agent, cur].astype(np.float64), float(tr.heading[agent, cur])
    origin = np.array([xy[0], xy[1], h])
    now = torch.tensor([[0.0, 0.0, *rotate_to_ego(v[None], h)[0]]], dtype=torch.float64)
    cv = constant_velocity(now[:, :2], now[:, 2:4], TF)[0, :, :2].numpy()
    lane = None
    if tr.object_type[agent] != ObjectType.PEDESTRIAN:
        lane = route_along(index, xy[None], np.array([h]), max_dist=2.0)
    if lane is None or len(lane.xy) < 2:
        return from_ego_frame(cv, origin), [from_ego_frame(cv, origin)] * len(SETTLE), False
    pts, valid = route_ahead(lane, origin, cfg)
    lf = [route_following(now, torch.zeros(1, 6, dtype=torch.float64), torch.from_numpy(pts[None]).double(),
                          torch.from_numpy(valid[None]), TF, settle=settle)[0, :, :2].numpy() for settle in SETTLE.values()]
    return from_ego_frame(cv, origin), [from_ego_frame(f, origin) for f in lf], True


def main() -> None:
    args = scene_parser(__doc__, "agent_reference.json", scenes=250, stride=2).parse_args()
    cfg = FeatureConfig()
    # errs[group][type][reference][horizon] -> list of displacements (m)
    errs: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(lambda: defaultdict(list))))
    laned: dict = defaultdict(list)
    n = 0
    for sc in strided(args.data, args.stride):
        if n == args.scenes:
            break
        n += 1
        tr, cur, ego = sc.tracks, sc.current_time_index, sc.sdc_index
        index = LaneIndex(sc.map)
        near = set(select_agents(sc, ego, cur, cfg.num_agents, cfg.agent_radius).tolist())
        d = np.linalg.norm(tr.xyz[:, cur, :2] - tr.xyz[ego, cur, :2], axis=1)
        wide = [a for a in range(len(tr.id)) if a != ego and tr.valid[a, cur] and d[a] <= 50.0
                and tr.object_type[a] in (ObjectType.VEHICLE, ObjectType.CYCLIST)]
        for a in sorted(near | set(wide)):
            cv, lf, had = extrapolate(sc, index, a, cur, cfg)
            kind = ObjectType(int(tr.object_type[a])).name.lower()
            groups = (["predicted (5 within 10 m)"] if a in near else []) + (["vehicles and cyclists within 50 m"] if a in wide else [])
            for g in groups:
                laned[g].append(had)
                for name, k in HORIZONS.items():
                    step = cur + k
                    if step >= sc.num_steps or not tr.valid[a, step]:
                        continue
                    truth = tr.xyz[a, step, :2]
                    for ref, fut in (("constant-velocity", cv), *zip(SETTLE, lf)):
                        e = float(np.linalg.norm(fut[k - 1] - truth))
                        errs[g][kind][ref][name].append(e)
                        errs[g]["all"][ref][name].append(e)
    rows = {}
    for g, by_type in errs.items():
        rows[g] = {"agents": len(laned[g]), "share_with_lane": float(np.mean(laned[g])), "types": {}}
        print(f"{g}: {len(laned[g])} agents, {100 * np.mean(laned[g]):.0f} % on a lane")
        for kind, by_ref in sorted(by_type.items()):
            rows[g]["types"][kind] = {ref: {h: {"mean_m": float(np.mean(v)), "n": len(v)} for h, v in hs.items()}
                                      for ref, hs in by_ref.items()}
            for ref, hs in by_ref.items():
                cells = "  ".join(f"{h} {np.mean(v):6.2f} m (n {len(v)})" for h, v in hs.items())
                print(f"  {kind:<11} {ref:<18} {cells}")
    cmd = command("bench_agent_reference.py", args)
    write_atomic(args.json, json.dumps({"command": cmd, "machine": cpu_info(), "scenes": n, "results": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
