"""QP refinement: solver choice (PIQP / OSQP / Clarabel), one or two passes.

Per solve wall time (``QPRefiner.refine``: both linearisations, line search and
bookkeeping included) and the violations left, on a fixed seeded set of noisy
80-step ego plans (speeds 0-20 m/s, curvature, braking, a few standing still),
one thread.

    python benchmarks/bench_qp.py [--plans 200] [--json OUT]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plans", type=int, default=200)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "qp.json")
    args = ap.parse_args()
    data = plans(args.plans)
    rows = []
    for solver in ("piqp", "osqp", "clarabel"):
        for passes in (1, 2):
            cfg = QPConfig(solver=solver, passes=passes)
            q = QPRefiner(cfg, T)
            q.refine(data[0][1:], data[0][0], goal=data[0][-1])  # warm-up
            ms, acc, om, okc = [], [], [], 0
            for p in data:
                t0 = time.perf_counter()
                r = q.refine(p[1:], p[0], goal=p[-1])
                ms.append((time.perf_counter() - t0) * 1e3)
                okc += r.ok
                acc.append(r.after.acc_mean if r.after else np.nan)
                om.append(r.after.omega_mean if r.after else np.nan)
            rows.append({"solver": solver, "passes": passes, "plans": len(data), "solved": okc,
                         "median_ms": float(np.median(ms)), "p90_ms": float(np.percentile(ms, 90)),
                         "mean_ms": float(np.mean(ms)), "acc_viol_mean": float(np.nanmean(acc)),
                         "omega_viol_mean": float(np.nanmean(om))})
    from flowplan.refine import violations

    b = [violations(p, DT, 6.0, 0.3) for p in data]
    print(f"before refinement: acc violation mean {np.mean([v.acc_mean for v in b]):.3f} m/s^2, "
          f"omega violation mean {np.mean([v.omega_mean for v in b]):.3f} rad/s")
    print("| solver | passes | solved | median ms | p90 ms | acc viol (m/s^2) | omega viol (rad/s) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['solver']} | {r['passes']} | {r['solved']}/{r['plans']} | {r['median_ms']:.2f} | "
              f"{r['p90_ms']:.2f} | {r['acc_viol_mean']:.4f} | {r['omega_viol_mean']:.4f} |")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"before": {"acc_viol_mean": float(np.mean([v.acc_mean for v in b])),
                                                "omega_viol_mean": float(np.mean([v.omega_mean for v in b]))},
                                     "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
