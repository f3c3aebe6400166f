"""``flowplan preprocess``: parse arguments, run, print the summary."""

from __future__ import annotations

import time
from pathlib import Path

from flowplan.core.cluster import RayConfig
from flowplan.core.errors import FlowplanError
from flowplan.data.features import FEATURE_PRESETS
from flowplan.data.preprocess import preprocess
from flowplan.data.scenarionet import WindowConfig


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise FlowplanError(f"--shard {text!r}: expected i/n, e.g. 0/4") from None
    if not (n >= 1 and 0 <= i < n):
        raise FlowplanError(f"--shard {text}: need 0 <= i < n")
    return i, n


def ray_config(args) -> RayConfig | None:
    """``--ray`` / ``--ray-memory-mb`` as a :class:`RayConfig` (None without ``--ray``)."""
    return None if args.ray is None else RayConfig(args.ray, memory_mb=args.ray_memory_mb)


def run_preprocess(args) -> int:
    if args.preset not in FEATURE_PRESETS:
        raise FlowplanError(f"--preset {args.preset}: choose from {', '.join(FEATURE_PRESETS)}")
    t = time.perf_counter()
    summary = preprocess(args.inputs, Path(args.out), FEATURE_PRESETS[args.preset], ego_mode=args.ego,
                         workers=args.workers, shard=parse_shard(args.shard), skip_bad=args.skip_bad,
                         records_per_unit=args.records_per_unit, progress=not args.quiet,
                         window=WindowConfig(stride=args.window_stride), ray=ray_config(args))
    wall = time.perf_counter() - t
    print(f"cache {args.out}: {summary['samples']} samples in {summary['shards']} shards "
          f"({summary['interactive_samples']} interactive), {wall:.1f} s")
    skipped = summary["skipped_samples"]
    print("  samples skipped: " + (", ".join(f"{k} {v}" for k, v in skipped.items()) if skipped else "none"))
    if summary["bad_records"]:
        print("  bad records skipped: " + ", ".join(f"{k} {v}" for k, v in summary["bad_records"].items()))
    return 0
