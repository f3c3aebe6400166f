"""Worker memory over a long ``preprocess --ray`` run: each Ray worker's resident memory after
every unit it ran (issue 34: a task's peak RSS reported, no growth over a 1,000-scene run).

Starts a two-node cluster on 127.0.0.1 (one CPU each), preprocesses the shared real WOMD
records repeated to ``--records`` scenes (64 per unit) and writes, per worker process, the
RSS after each of its units in order, and the peak.

    python benchmarks/bench_cluster_memory.py [--records 4000] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from bench_cluster import REPO, _real_input


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--records", type=int, default=4000)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "cluster_memory.json")
    args = ap.parse_args()

    from flowplan.core.cluster import RayConfig, local_cluster
    from flowplan.core.machine import cpu_info
    from flowplan.data.features import FEATURE_PRESETS
    from flowplan.data.preprocess import preprocess

    root = Path(tempfile.mkdtemp(prefix="bench-cluster-memory-"))
    data = _real_input(root, args.records)
    with local_cluster(nodes=2, cpus=1) as address:
        t = time.perf_counter()
        out = preprocess([data], root / "cache", FEATURE_PRESETS["cpu-small"], progress=False, ray=RayConfig(address))
        wall = time.perf_counter() - t
    series: dict[int, list[float]] = {}
    for task in out["cluster"]["tasks"]:  # in the order the units finished
        series.setdefault(task["pid"], []).append(round(task["rss_mb"], 1))
    workers = [{"pid": pid, "units": len(rss), "rss_mb_after_each_unit": rss, "first": rss[0],
                "max_after_unit_5": max(rss[5:], default=None), "min_after_unit_5": min(rss[5:], default=None)}
               for pid, rss in series.items()]
    result = {"command": f"python benchmarks/bench_cluster_memory.py --records {args.records}",
              "machine": cpu_info(), "records": args.records, "units": len(out["cluster"]["tasks"]),
              "wall_s": round(wall, 1), "peak_rss_mb": round(out["cluster"]["peak_rss_mb"], 1), "workers": workers}
    args.json.write_text(json.dumps(result, indent=1) + "\n")
    for w in workers:
        print(f"worker {w['pid']}: {w['units']} units, RSS {w['first']} MB after the first, "
              f"{w['min_after_unit_5']}-{w['max_after_unit_5']} MB from the sixth on")
    print(f"peak {result['peak_rss_mb']} MB; {args.json}")


if __name__ == "__main__":
    main()
