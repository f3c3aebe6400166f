"""The QP's clearance rows (``QPConfig.clearance``) against the plain QP, per plan: the QP stage
(predicted obstacles, rows, solves) and the whole plan of ``flow-adaptive`` on the same scenes,
the two planners interleaved scene by scene (the first pass over the scenes warms up, the
second is timed). Writes JSON with the CPU it ran on.

``--progress-data``: what the rows cost in progress where the expert drives off from standstill
(scenes where the ego is below 1 m/s now and the log moves >= 2 m in 3 s): the distance the
plan covers in 1 / 3 / 8 s, against the log's, for the plan without a QP, the QP without rows,
the rows on the network's own prediction, and the rows on the slot agents' logged futures (an
oracle: what the rule's geometry costs when the prediction is exact). Planned towards the
logged goal; give scenes the model was not selected on (training scenes are fine: this is about
the QP, not the network).

    python benchmarks/bench_clearance.py --data runs/val-data/sumo/scenarios-0001.tfrecord --scenes 40 \\
        --threads 2 [--checkpoint cpu-small-route] [--progress-data runs/train-data/sumo/scenarios-000[01].tfrecord \\
        --progress-scenes 40] [--json benchmarks/results/clearance.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.sources import read_scenarios
from flowplan.planner import build_planner
from flowplan.planner.refiners import QPRefinement, predicted_obstacles
from flowplan.planner.registry import METHOD_CLEARANCE
from flowplan.refine import QPConfig
from flowplan.refine.qp import ROUTE_TRACK_WEIGHT


#: the plan's travelled distance is read at these steps (1, 3 and 8 s)
PROGRESS_STEPS = (10, 30, 80)


class LoggedObstacles(QPRefinement):
    """The QP with clearance rows on the obstacles in ``logged`` (set per scene: the slot agents'
    logged futures, :func:`logged_obstacles`) instead of the network's prediction."""

    logged: tuple = ()

    def refine(self, ego_xy, ctx):
        return super().refine(ego_xy, dataclasses.replace(ctx, obstacles=self.logged * len(ego_xy)))


def logged_obstacles(sample) -> tuple:
    """:func:`predicted_obstacles` of one sample's slot agents' logged futures (steps without a
    logged state moved out of reach)."""
    fut = np.asarray(sample.agents_future, np.float64).copy()
    fut[~np.asarray(sample.agents_future_valid, bool)] = 1e4
    return predicted_obstacles(fut[None], sample)


def travelled(start: np.ndarray, path: np.ndarray) -> np.ndarray:
    """The distance along ``path`` (T, 2) from ``start`` (2,) at :data:`PROGRESS_STEPS`."""
    d = np.r_[0.0, np.linalg.norm(np.diff(np.vstack([start, path]), axis=0), axis=1).cumsum()]
    return d[list(PROGRESS_STEPS)]


def standstill_progress(paths: list[str], scenes: int, checkpoint: str) -> dict:
    """Mean distance (m) at 1 / 3 / 8 s of the log and of each QP variant over the first
    ``scenes`` scenes of ``paths`` where the expert drives off from standstill."""
    qp = QPConfig(w_track=ROUTE_TRACK_WEIGHT)
    variants = {"no QP": None, "QP without rows": qp,
                "rows, predicted agents": QPConfig(w_track=ROUTE_TRACK_WEIGHT, clearance=METHOD_CLEARANCE),
                "rows, logged agents (oracle)": QPConfig(w_track=ROUTE_TRACK_WEIGHT, clearance=METHOD_CLEARANCE)}
    planners = {name: build_planner("flow-adaptive", checkpoint, qp=cfg) for name, cfg in variants.items()}
    oracle = planners["rows, logged agents (oracle)"]
    oracle.refiner = LoggedObstacles(oracle.refiner.cfg, oracle.refiner.refiner.T)
    dist = {name: [] for name in ["log", *variants]}
    for sc in read_scenarios(paths):
        e, now, tf = sc.sdc_index, sc.current_time_index, PROGRESS_STEPS[-1]
        if now + tf >= sc.num_steps or not sc.tracks.valid[e, now:now + tf + 1].all():
            continue
        fut = sc.tracks.xyz[e, now:now + tf + 1, :2].astype(np.float64)
        log = travelled(fut[0], fut[1:])
        if np.hypot(*sc.tracks.velocity[e, now]) > 1.0 or log[1] < 2.0:
            continue
        dist["log"].append(log)
        oracle.refiner.logged = logged_obstacles(oracle.sample_of(sc))
        for name, planner in planners.items():
            dist[name].append(travelled(fut[0], planner.plan(sc, seed=0).ego_plan_world[:tf]))
        if len(dist["log"]) >= scenes:
            break
    return {"scenes": len(dist["log"]), "seconds": [s / 10 for s in PROGRESS_STEPS],
            "mean_m": {name: np.mean(d, 0).round(3).tolist() for name, d in dist.items()}}


def timing(paths: list[str], scenes: int, checkpoint: str) -> dict:
    """QP stage and whole-plan percentiles (ms) of the plain QP and the clearance rows, interleaved
    scene by scene over the first ``scenes`` scenes of ``paths`` (the first pass warms up)."""
    chosen = []
    for sc in read_scenarios(paths):
        chosen.append(sc)
        if len(chosen) >= scenes:
            break
    planners = {name: build_planner("flow-adaptive", checkpoint,
                                    qp=QPConfig(w_track=ROUTE_TRACK_WEIGHT, clearance=clearance))
                for name, clearance in (("plain", None), ("clearance", METHOD_CLEARANCE))}
    times = {name: {"qp": [], "total": []} for name in planners}
    for timed in (False, True):
        for sc in chosen:
            for name, planner in planners.items():
                plan = planner.plan(sc, seed=0)
                if timed:
                    for stage in ("qp", "total"):
                        times[name][stage].append(plan.timings_ms[stage])
    rows = {name: {f"{stage}_{q}_ms": float(np.percentile(t[stage], q)) for stage in t for q in (50, 90, 99)}
            for name, t in times.items()}
    return {"scenes": len(chosen), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", default=None, help="scenes for the timing (with --scenes > 0)")
    ap.add_argument("--scenes", type=int, default=40, help="0: no timing (a --json file keeps its timing rows)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint", default="cpu-small-route")
    ap.add_argument("--progress-data", nargs="+", default=None)
    ap.add_argument("--progress-scenes", type=int, default=40)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    if a.scenes > 0 and not a.data:
        ap.error("--data is needed for the timing (or --scenes 0)")
    torch.set_num_threads(a.threads)
    command = "python benchmarks/bench_clearance.py " + " ".join(
        f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}" for k, v in vars(a).items() if v is not None)
    out = {}
    if a.scenes == 0 and a.json and Path(a.json).exists():
        out = json.loads(Path(a.json).read_text())
    if a.scenes > 0:
        out.update({"command": command, "machine": cpu_info(), "threads": a.threads, "checkpoint": a.checkpoint,
                    "clearance_m": METHOD_CLEARANCE, **timing(a.data, a.scenes, a.checkpoint)})
        for name, row in out["rows"].items():
            print(f"{name:10s} QP stage p50 {row['qp_50_ms']:.2f} p90 {row['qp_90_ms']:.2f} p99 {row['qp_99_ms']:.2f} ms; "
                  f"plan p50 {row['total_50_ms']:.1f} p90 {row['total_90_ms']:.1f} ms")
    if a.progress_data:
        out["standstill"] = {"command": command, "checkpoint": a.checkpoint,
                             **standstill_progress(a.progress_data, a.progress_scenes, a.checkpoint)}
        for name, m in out["standstill"]["mean_m"].items():
            print(f"from standstill, {name:30s} m in 1 / 3 / 8 s: " + " / ".join(f"{x:.2f}" for x in m))
    if a.json:
        write_atomic(Path(a.json), (json.dumps(out, indent=1) + "\n").encode())


if __name__ == "__main__":
    main()
