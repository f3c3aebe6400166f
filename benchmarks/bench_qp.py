"""QP refinement (our banded interior-point solver, flowplan.refine.ipm): one or two passes, and
the exact unconstrained short cut (``QPConfig.unconstrained_first``).

Per solve wall time (``QPRefiner.refine``: both linearisations, line search and
bookkeeping included) and the violations left, one thread, on

- ``synthetic``: a fixed seeded set of noisy 80-step ego plans (speeds 0-20 m/s, curvature,
  braking, a few standing still; 5 cm of noise per point, so nearly every plan hits a limit);
- ``model`` (with ``--data``): the raw (pre-QP) plans of a checkpoint on a sample cache, K = 1,
  the recorded goal and the ego's velocity now -- the plans the planner really refines.

The ``short cut`` column is the share of plans whose unconstrained optimum already met every
limit (returned without a solver); ``max excess`` the largest true limit excess left on those.
The configurations are timed interleaved, plan by plan, ``--repeats`` times. (PIQP, OSQP and
Clarabel were measured against ours here before ours became the only solver: PIQP, the fastest of
them, took 0.73 ms median on the model plans against our 0.23; PIQP stays the tests' referee.)

    python benchmarks/bench_qp.py [--plans 200] [--data runs/demo/cache --checkpoint cpu-small]
        [--repeats 3] [--json OUT]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from flowplan.refine import QPConfig, QPRefiner  # noqa: E402
from flowplan.core.machine import cpu_info  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
T, DT = 80, 0.1


def plans(n: int, seed: int = 0) -> list[np.ndarray]:
    """(T + 1, 2) paths: speed v0 + a t (clipped at 0), yaw rate w, plus 5 cm noise."""
    rng = np.random.default_rng(seed)
    out = []
    t = np.arange(T + 1) * DT
    for i in range(n):
        v0 = 0.0 if i % 10 == 0 else rng.uniform(1, 20)
        acc = rng.uniform(-3, 2)
        w = rng.uniform(-0.4, 0.4)
        speed = np.maximum(v0 + acc * t, 0)
        heading = w * t
        p = np.zeros((T + 1, 2))
        p[1:] = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], 1)[:-1] * speed[:-1, None] * DT, 0)
        p[1:] += rng.normal(0, 0.05, (T, 2))
        out.append(p)
    return out


def model_plans(data: str, checkpoint: str, n: int) -> list[tuple]:
    """(ref (T, 2), current (2,), goal (2,), velocity (2,)) of a checkpoint's raw plans, ego frame."""
    from flowplan.checkpoint import load_checkpoint
    from flowplan.data.features import State
    from flowplan.eval.harness import load_scenes
    from flowplan.planner import build_planner

    ck = load_checkpoint(checkpoint)
    planner = build_planner("flow-adaptive", ck, qp=None)
    out = []
    for i, sc in enumerate(load_scenes([data], ck.features, max_scenes=n)):
        s = sc.sample
        plan = planner.plan(s, num_samples=1, seed=i)
        v = s.ego_history[-1, [State.VX, State.VY]].astype(np.float64)
        out.append((plan.ego_states_ego[0, :, :2].astype(np.float64), np.zeros(2), s.goal[:2].astype(np.float64), v))
    return out


def measure(cases: list[tuple], configs: list[QPConfig], repeats: int = 1) -> list[dict]:
    """Every config on every plan, interleaved plan by plan (the machine's speed drifts between
    minutes: a config measured a minute later is not comparable), ``repeats`` times."""
    qs = [QPRefiner(cfg, T) for cfg in configs]
    for q in qs:
        q.refine(*cases[0][:2], goal=cases[0][2], velocity=cases[0][3])  # warm-up
    ms = [[] for _ in qs]
    results = [[None] * len(cases) for _ in qs]
    for _ in range(repeats):
        for i, (ref, cur, goal, vel) in enumerate(cases):
            for j, q in enumerate(qs):
                t0 = time.perf_counter()
                results[j][i] = q.refine(ref, cur, goal=goal, velocity=vel)
                ms[j].append((time.perf_counter() - t0) * 1e3)
    rows = []
    for j, (cfg, q) in enumerate(zip(configs, qs)):
        acc, om, okc, short, excess = [], [], 0, 0, 0.0
        for (ref, cur, goal, vel), r in zip(cases, results[j]):
            okc += r.ok
            acc.append(r.after.acc_mean if r.after else np.nan)
            om.append(r.after.omega_mean if r.after else np.nan)
            if r.ok and r.passes == 0:
                short += 1
                path = np.vstack([cur, r.positions]) - cur
                excess = max(excess, *q.excess(path, goal - cur, np.array([1.0, 0.0])))
        t = np.array(ms[j])
        rows.append({"passes": cfg.passes, "short_cut": cfg.unconstrained_first,
                     "plans": len(cases), "repeats": repeats, "solved": okc, "short_cut_share": short / len(cases),
                     "short_cut_max_excess": excess, "median_ms": float(np.median(t)),
                     "p90_ms": float(np.percentile(t, 90)), "p99_ms": float(np.percentile(t, 99)),
                     "mean_ms": float(t.mean()),
                     "acc_viol_mean": float(np.nanmean(acc)), "omega_viol_mean": float(np.nanmean(om))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plans", type=int, default=200)
    ap.add_argument("--data", default=None, help="a sample cache: also measure a checkpoint's raw plans on it")
    ap.add_argument("--checkpoint", default="cpu-small")
    ap.add_argument("--repeats", type=int, default=3, help="timed passes over the plans")
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "qp.json")
    args = ap.parse_args()
    sets = {"synthetic": [(p[1:], p[0], p[-1], None) for p in plans(args.plans)]}
    if args.data:
        sets["model"] = model_plans(args.data, args.checkpoint, args.plans)
    rows = []
    for name, cases in sets.items():
        configs = [QPConfig(passes=p, unconstrained_first=f) for p in (1, 2) for f in (False, True)]
        rows += [{"plans_from": name, **r} for r in measure(cases, configs, args.repeats)]
    from flowplan.refine import violations

    b = [violations(np.vstack([c[1], c[0]]), DT, 6.0, 0.3) for c in sets["synthetic"]]
    print(f"synthetic before refinement: acc violation mean {np.mean([v.acc_mean for v in b]):.3f} m/s^2, "
          f"omega violation mean {np.mean([v.omega_mean for v in b]):.3f} rad/s")
    print("| plans | passes | short cut | solved | median ms | p90 ms | p99 ms | acc viol (m/s^2) | omega viol (rad/s) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        cut = f"{100 * r['short_cut_share']:.0f} % (excess {r['short_cut_max_excess']:.0e})" if r["short_cut"] else "off"
        print(f"| {r['plans_from']} | {r['passes']} | {cut} | {r['solved']}/{r['plans']} | "
              f"{r['median_ms']:.2f} | {r['p90_ms']:.2f} | {r['p99_ms']:.2f} | {r['acc_viol_mean']:.4f} | "
              f"{r['omega_viol_mean']:.4f} |")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "before": {"acc_viol_mean": float(np.mean([v.acc_mean for v in b])),
                                                "omega_viol_mean": float(np.mean([v.omega_mean for v in b]))},
                                     "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
