"""``flowplan generate``: print the plan, run it, print the behaviour distribution."""

from __future__ import annotations

import time
from pathlib import Path

from flowplan.cli.preprocess import ray_config
from flowplan.core.errors import FlowplanError
from flowplan.data.sumo.generate import GenerateConfig, default_cache, generate


def run_generate(args) -> int:
    networks = tuple(k.strip() for k in args.networks.split(",") if k.strip())
    if not networks:
        raise FlowplanError("--networks is empty")
    if args.workers < 1:
        raise FlowplanError("--workers must be >= 1")
    cfg = GenerateConfig(out=Path(args.out), scenarios=args.scenarios, networks=networks, seed=args.seed,
                         workers=args.workers, cache_dir=Path(args.cache) if args.cache else default_cache(),
                         ray=ray_config(args))
    t = time.perf_counter()
    summary = generate(cfg, progress=not args.quiet)
    wall = time.perf_counter() - t
    n = summary["scenarios"]
    where = f"{cfg.workers} workers" if cfg.ray is None else f"on the Ray cluster {cfg.ray.address}"
    print(f"wrote {n} scenarios to {cfg.out} in {wall:.1f} s ({n / max(wall, 1e-9):.1f} scenarios/s, {where})")
    print(f"  by network: {summary['by_kind']}")
    print(f"  stationary egos: {100 * summary['stationary_share']:.1f}% (of all eligible egos before the "
          f"{100 * cfg.scene.max_stationary_share:.0f}% cap: {100 * summary['eligible_stationary_share']:.1f}%)   "
          f"interactive: "
          f"{100 * summary['interactive_share']:.1f}%   teleports: {summary['teleports']}")
    print("  behaviour tags:")
    for tag, count in summary["tags"].items():
        print(f"    {tag:<32}{count:>6}  {100 * count / max(n, 1):5.1f}%")
    for err in summary["failed_jobs"]:
        print(f"  FAILED {err}")
    if n < cfg.scenarios:
        print(f"  note: {cfg.scenarios - n} fewer scenarios than asked (failed jobs or too few eligible egos)")
    return 0 if n > 0 else 2
