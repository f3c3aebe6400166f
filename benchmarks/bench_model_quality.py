"""The learned core against the trivial references (issue: "a model that sees the agents it
predicts and plans smoothly before the QP").

For each checkpoint (flow family), on each data set (sample caches and/or WOMD Scenario
files), plans every scene once with the calibrated adaptive sampler at K samples (seeded),
and reports next to the references -- constant velocity for the agents, the cubic Hermite
curve to the recorded goal state (``goal-spline``) for the ego -- and the paper's NoQP row:

- agents: error at 0.1 s and ADE over 1 / 3 / 8 s, K = 1 (first sample) and best of K per agent;
- ego: ADE / FDE at K = 1 with the recorded goal, and with a goal that carries no end speed
  (the goal's speed replaced by the ego's speed now, as a user-given goal has);
- ego before the QP (paper Table III's NoQP row): angle change, curvature, goal error,
  acceleration and yaw-rate violation against the paper's 6 m/s^2 / 0.3 rad/s;
- ego after the QP: median jerk (m/s^3) and the share of plans within all six nuPlan comfort
  bounds; the same for the recorded ego.

    python benchmarks/bench_model_quality.py --checkpoints cpu-small runs/new.pt \\
        --data runs/demo/cache ../shared/data/womd/*scenario*.tfrecord [--samples 6] [--json OUT]
        [--precision bf16-gemm]   # a speed path's plans against fp32's
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from flowplan.checkpoint import load_checkpoint
from flowplan.core.constants import DT, PAPER_LIMITS
from flowplan.core.io import write_atomic
from flowplan.core.machine import cpu_info
from flowplan.data.features import GoalChannel, State
from flowplan.eval.harness import load_scenes
from flowplan.core.comfort import comfort
from flowplan.eval.metrics import plan_quality
from flowplan.planner import build_planner

REPO = Path(__file__).resolve().parents[1]
PAPER_NOQP = {"angle_change": 0.69, "curvature": 1.07, "goal_error": 0.67, "acc_violation": 2.11,
              "omega_violation": 1.32}
HORIZONS = {"0.1s": 1, "1s": 10, "3s": 30, "8s": 80}


def agent_errors(pred: np.ndarray, sample) -> dict[str, tuple[float, float, int]]:
    """pred (K, A, Tf, 2) -> {horizon: (sum of K=1 ADE, sum of best-of-K ADE, agents)} over valid agents."""
    truth = sample.agents_future[..., :2].astype(np.float64)
    valid = sample.agents_future_valid & sample.agents_valid[:, None]
    out = {}
    for name, n in HORIZONS.items():
        v = valid[:, :n]
        keep = v.any(1)
        if not keep.any():
            out[name] = (0.0, 0.0, 0)
            continue
        err = np.linalg.norm(pred[:, :, :n] - truth[None, :, :n], axis=-1)  # (K, A, n)
        ade = (err * v[None]).sum(-1) / np.maximum(v.sum(-1), 1)[None]  # (K, A)
        out[name] = (float(ade[0, keep].sum()), float(ade[:, keep].min(0).sum()), int(keep.sum()))
    return out


def no_speed_goal(sample):
    """The sample with its goal's end velocity replaced by the ego's speed now along the goal heading."""
    g = sample.goal.copy()
    speed = float(np.hypot(*sample.ego_history[-1, [State.VX, State.VY]]))
    g[GoalChannel.VX], g[GoalChannel.VY] = speed * g[GoalChannel.COS_H], speed * g[GoalChannel.SIN_H]
    return dataclasses.replace(sample, goal=g)


def evaluate(checkpoint: str, data: list[str], k: int, max_scenes: int | None, precision: str = "fp32") -> dict:
    ck = load_checkpoint(checkpoint)
    scenes = load_scenes(data, ck.features, max_scenes=max_scenes)
    planners = {"flow": build_planner("flow-adaptive", ck, precision=precision),
                "goal-spline": build_planner("goal-spline", ck),
                "constant-velocity": build_planner("constant-velocity", ck)}
    acc = {m: {h: [0.0, 0.0, 0] for h in HORIZONS} for m in planners}
    ego = {m: {"ade_goal": [], "fde_goal": [], "ade_nospeed": []} for m in planners}
    raw_q, jerk_after, comfort_after, comfort_truth, jerk_truth, nfe = [], [], [], [], [], []
    for i, sc in enumerate(scenes):
        s = sc.sample
        truth = s.ego_future[:, :2].astype(np.float64)
        for m, p in planners.items():
            plan = p.plan(s, num_samples=k if m == "flow" else 1, seed=i)
            for h, (a1, ak, n) in agent_errors(plan.agents_pred_ego[..., :2], s).items():
                acc[m][h][0] += a1
                acc[m][h][1] += ak
                acc[m][h][2] += n
            e = np.linalg.norm(plan.ego_samples_ego[0] - truth, axis=1)
            ego[m]["ade_goal"].append(e.mean())
            ego[m]["fde_goal"].append(e[-1])
            ns = p.plan(no_speed_goal(s), num_samples=1, seed=i)
            ego[m]["ade_nospeed"].append(np.linalg.norm(ns.ego_samples_ego[0] - truth, axis=1).mean())
            if m == "flow":
                raw_q.append(plan_quality(plan_raw(plan), s.goal))
                path = np.vstack([np.zeros(2), plan.ego_samples_ego[0]])
                c = comfort(path)
                jerk_after.append(c.median_jerk)
                comfort_after.append(c.ok)
                nfe.append(float(plan.nfe.mean()))
        ct = comfort(np.vstack([np.zeros(2), truth]))
        comfort_truth.append(ct.ok)
        jerk_truth.append(ct.median_jerk)
    agents = {m: {h: {"ade_k1": v[0] / max(v[2], 1), f"ade_best_of_{k}": v[1] / max(v[2], 1), "agents": v[2]}
                  for h, v in hs.items()} for m, hs in acc.items()}
    return {"checkpoint": str(checkpoint), "precision": precision, "data": data, "scenes": len(scenes), "samples": k,
            "mean_nfe": float(np.mean(nfe)),
            "agents": agents,
            "ego": {m: {kk: float(np.mean(v)) for kk, v in d.items()} for m, d in ego.items()},
            "noqp": {kk: float(np.nanmean([q[kk] for q in raw_q])) for kk in PAPER_NOQP},
            "after_qp": {"median_jerk": float(np.median(jerk_after)), "comfort_share": float(np.mean(comfort_after))},
            "recorded": {"median_jerk": float(np.median(jerk_truth)), "comfort_share": float(np.mean(comfort_truth))}}


@torch.no_grad()
def sigma_calibration(checkpoint: str, cache: str, n: int = 128, fine: int = 50, step: float = 0.2,
                      seed: int = 0) -> dict:
    """How well the variance head predicts the local integration error: along Euler-``fine``
    reference paths of ``n`` samples, at each t of the fine grid that is a multiple of ``step``,
    the error (metres, ego slot, decoded) of one Euler step of size ``step`` against the fine
    path, and the Spearman rank correlation of sigma(z_t, t) with it (and with the joint error)."""
    from scipy.stats import spearmanr

    from flowplan.data.dataset import CacheDataset, collate
    from flowplan.model.inputs import EncoderInputs
    from flowplan.planner.registry import space_of

    ck = load_checkpoint(checkpoint)
    planner = build_planner("flow-euler-5", ck)
    be, space = planner.backend, space_of(ck)
    ds = CacheDataset(cache)
    m = min(n, len(ds))
    b = collate([ds[i] for i in range(m)])
    c = be.encode(EncoderInputs.of(b), b.goal)
    ref = space.reference_of(b)
    g = torch.Generator().manual_seed(seed)
    z = torch.randn((m, 1 + planner.num_agents, space.length, 4), generator=g)
    h = 1.0 / fine
    every = int(round(step / h))
    rows = []
    for k in range(fine):
        t = torch.full((m,), k * h)
        v, log_sigma = be.velocity(z, t, c)
        if k % every == 0 and k + every <= fine:
            jump = z + step * v  # one coarse Euler step
            zz = z.clone()
            for j in range(every):  # the fine path over the same interval
                vv, _ = be.velocity(zz, torch.full((m,), (k + j) * h), c)
                zz = zz + h * vv
            a, bb = space.decode(jump, ref), space.decode(zz, ref)
            ego_err = (a[:, 0, :, :2] - bb[:, 0, :, :2]).norm(dim=-1).mean(-1)
            joint_err = (a[..., :2] - bb[..., :2]).norm(dim=-1).mean((-1, -2))
            sig = log_sigma.exp()
            rows.append({"t": round(k * h, 3), "rho_ego": float(spearmanr(sig, ego_err).statistic),
                         "rho_joint": float(spearmanr(sig, joint_err).statistic),
                         "ego_err_m": float(ego_err.mean()), "sigma": float(sig.mean())})
        z = z + h * v
    return {"checkpoint": str(checkpoint), "cache": str(cache), "samples": m, "step": step, "rows": rows}


def plan_raw(plan) -> np.ndarray:
    """The first sample before refinement, in the ego frame."""
    return plan.ego_states_ego[0, :, :2]


def table(r: dict) -> str:
    k = r["samples"]
    lines = [f"### {r['checkpoint']} ({r.get('precision', 'fp32')}) on {', '.join(map(str, r['data']))}: {r['scenes']} scenes, K = {k}, "
             f"mean NFE {r['mean_nfe']:.2f}", "",
             "| agents, m | " + " | ".join(f"{h} K=1 | {h} best of {k}" for h in HORIZONS) + " | agents |",
             "| --- |" + " --- | --- |" * len(HORIZONS) + " --- |"]
    for m, hs in r["agents"].items():
        if m == "goal-spline":
            continue  # its agents are the constant-velocity ones
        lines.append(f"| {m} | " + " | ".join(f"{hs[h]['ade_k1']:.2f} | {hs[h][f'ade_best_of_{k}']:.2f}"
                                              for h in HORIZONS) + f" | {hs['8s']['agents']} |")
    lines += ["", "| ego, K = 1 | ADE (recorded goal) | FDE (recorded goal) | ADE (goal without end speed) |",
              "| --- | --- | --- | --- |"]
    for m, d in r["ego"].items():
        lines.append(f"| {m} | {d['ade_goal']:.2f} | {d['fde_goal']:.2f} | {d['ade_nospeed']:.2f} |")
    q = r["noqp"]
    lines += ["", "| before the QP | angle change | curvature | goal error | acc. viol. | omega viol. |",
              "| --- | --- | --- | --- | --- | --- |",
              "| flow-adaptive-noqp | " + " | ".join(f"{q[kk]:.2f}" for kk in PAPER_NOQP) + " |",
              "| paper's NoQP row | " + " | ".join(f"{v:.2f}" for v in PAPER_NOQP.values()) + " |",
              "", "| after the QP | median jerk m/s^3 | within all six comfort bounds |", "| --- | --- | --- |",
              f"| flow-adaptive | {r['after_qp']['median_jerk']:.2f} | {100 * r['after_qp']['comfort_share']:.0f} % |",
              f"| recorded ego | {r['recorded']['median_jerk']:.2f} | {100 * r['recorded']['comfort_share']:.0f} % |"]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoints", nargs="+", default=["cpu-small"], help="flow checkpoints: paths or names")
    ap.add_argument("--data", nargs="+", action="append", required=True,
                    help="one data set (caches and/or WOMD files); repeat --data for another set")
    ap.add_argument("--samples", type=int, default=6)
    ap.add_argument("--max-scenes", type=int, default=None)
    ap.add_argument("--precision", default="fp32", help="of the flow planner (fp32, bf16-encoder, bf16-gemm, ...): "
                    "the speed paths' plan quality against fp32's")
    ap.add_argument("--sigma-cache", default=None, help="also measure sigma against the local integration error here")
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "model_quality.json")
    args = ap.parse_args()
    results, sigma = [], []
    if args.sigma_cache:
        for ck in args.checkpoints:
            r = sigma_calibration(ck, args.sigma_cache)
            print(f"### sigma vs the error of one Euler step of {r['step']} ({ck}, {r['samples']} samples)\n")
            print("| t | Spearman(sigma, ego error) | Spearman(sigma, joint error) | mean ego error m | mean sigma |")
            print("| --- | --- | --- | --- | --- |")
            for row in r["rows"]:
                print(f"| {row['t']:.1f} | {row['rho_ego']:.2f} | {row['rho_joint']:.2f} | {row['ego_err_m']:.3f} | "
                      f"{row['sigma']:.3f} |")
            print(flush=True)
            sigma.append(r)
    for ck in args.checkpoints:
        for data in args.data:
            r = evaluate(ck, data, args.samples, args.max_scenes, args.precision)
            print(table(r) + "\n", flush=True)
            results.append(r)
    write_atomic(args.json, json.dumps({"machine": cpu_info(), "limits": dataclasses.asdict(PAPER_LIMITS), "dt": DT, "results": results,
                                        "sigma": sigma}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
