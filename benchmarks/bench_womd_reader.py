"""Decode throughput of the WOMD reader next to the bare protobuf parse.

For each real Scenario file in shared/data/womd (or any files given), the
same record bytes are decoded R times by:
  bare    -- ``Scenario.FromString`` (upb protobuf parse only, no arrays)
  decode  -- flowplan's full decode into the typed model (view parse + bulk numpy)
  read    -- decode plus TFRecord framing and CRC32C checks from disk, validated
and the table reports ms per scenario, scenarios/s, MB/s and decode/bare.

    python benchmarks/bench_womd_reader.py [FILES...] [--repeat R] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT = [REPO.parent / "shared" / "data" / "womd" / n
           for n in ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord")]


def _best(fn, repeat: int) -> float:
    """Median seconds per call over ``repeat`` calls (after one warm-up)."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("files", nargs="*", type=Path, default=DEFAULT)
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "womd_reader.json")
    args = ap.parse_args()

    from flowplan.data.womd import read_scenarios, schema
    from flowplan.data.womd.decode import decode_scenario
    from flowplan.data.womd.tfrecord import iter_records

    rows = []
    for path in args.files:
        if not path.exists():
            print(f"skip {path}: not present")
            continue
        _, data = next(iter(iter_records(path)))
        mb = len(data) / 1e6
        bare = _best(lambda: schema.Scenario.FromString(data), args.repeat)
        dec = _best(lambda: decode_scenario(data), args.repeat)
        read = _best(lambda: list(read_scenarios(path)), args.repeat)
        rows.append({"file": path.name, "bytes": len(data), "bare_ms": bare * 1e3, "decode_ms": dec * 1e3,
                     "read_ms": read * 1e3, "decode_scen_per_s": 1 / dec, "decode_mb_per_s": mb / dec,
                     "bare_mb_per_s": mb / bare, "ratio_decode_over_bare": dec / bare})
    print(f"{'file':<36}{'MB':>6}{'bare ms':>9}{'decode ms':>11}{'read ms':>9}{'scen/s':>8}{'MB/s':>7}{'ratio':>7}")
    for r in rows:
        print(f"{r['file']:<36}{r['bytes'] / 1e6:>6.2f}{r['bare_ms']:>9.2f}{r['decode_ms']:>11.2f}{r['read_ms']:>9.2f}"
              f"{r['decode_scen_per_s']:>8.0f}{r['decode_mb_per_s']:>7.0f}{r['ratio_decode_over_bare']:>7.2f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "repeat": args.repeat, "protobuf_backend": _backend()}
    args.json.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {args.json}")


def _backend() -> str:
    from google.protobuf.internal import api_implementation

    return api_implementation.Type()


if __name__ == "__main__":
    main()
