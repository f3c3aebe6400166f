"""End-to-end throughput of ``flowplan generate`` on this machine.

Generates N scenarios (default 2000, all four network kinds) with W workers
into a fresh folder, once with a cold network cache and once warm, and
reports scenarios/s and bytes per scenario. Targets (issue 3): >= 100
scenarios/s on 2 cores, <= 300 KB per scenario.

    python benchmarks/bench_generate.py [--scenarios N] [--workers W] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", type=int, default=2000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "generate.json")
    args = ap.parse_args()
    from flowplan.data.sumo.generate import GenerateConfig, generate

    root = Path(tempfile.mkdtemp(prefix="bench-generate-"))
    rows = []
    try:
        for label in ("cold cache", "warm cache"):
            out = root / label.replace(" ", "-")
            cfg = GenerateConfig(out=out, scenarios=args.scenarios, seed=args.seed, workers=args.workers,
                                 cache_dir=root / "cache")
            t = time.perf_counter()
            summary = generate(cfg, progress=False)
            wall = time.perf_counter() - t
            size = sum(p.stat().st_size for p in out.glob("scenarios-*.tfrecord"))
            n = summary["scenarios"]
            rows.append({"run": label, "scenarios": n, "wall_s": wall, "scenarios_per_s": n / wall,
                         "bytes_per_scenario": size / max(n, 1), "stationary_share": summary["stationary_share"],
                         "eligible_stationary_share": summary["eligible_stationary_share"],
                         "interactive_share": summary["interactive_share"], "teleports": summary["teleports"]})
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'run':<12}{'scen':>6}{'wall s':>8}{'scen/s':>8}{'KB/scen':>9}{'stationary':>11}{'interactive':>12}")
    for r in rows:
        print(f"{r['run']:<12}{r['scenarios']:>6}{r['wall_s']:>8.1f}{r['scenarios_per_s']:>8.1f}"
              f"{r['bytes_per_scenario'] / 1e3:>9.1f}{100 * r['stationary_share']:>10.1f}%"
              f"{100 * r['interactive_share']:>11.1f}%")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "cpus": os.cpu_count(), "workers": args.workers,
            "seed": args.seed}
    args.json.write_text(json.dumps({"machine": cpu_info(), "meta": meta, "rows": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
