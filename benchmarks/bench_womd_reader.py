"""Decode throughput of the WOMD reader next to the bare protobuf parse, and of
the ScenarioNet reader.

For each real Scenario file in shared/data/womd (or any files given), the
same record bytes are decoded R times by:
  bare    -- ``Scenario.FromString`` (upb protobuf parse only, no arrays)
  decode  -- flowplan's full decode into the typed model (view parse + bulk numpy)
  read    -- decode plus TFRecord framing and CRC32C checks from disk, validated
and the table reports ms per scenario, scenarios/s, MB/s and decode/bare.
For each ScenarioNet pickle in shared/data/scenarionet (or --scenarionet
FILES): the restricted unpickle, the decode into windows, and both (ms per
file, scenes per second).

    python benchmarks/bench_womd_reader.py [FILES...] [--repeat R] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]
DEFAULT = [REPO.parent / "shared" / "data" / "womd" / n
           for n in ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord")]
SCENARIONET = sorted((REPO.parent / "shared" / "data" / "scenarionet").glob("*.pkl"))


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
    ap.add_argument("--scenarionet", nargs="*", type=Path, default=SCENARIONET)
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
    sn_rows = _scenarionet(args.scenarionet, max(5, args.repeat // 5))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count(),
            "repeat": args.repeat, "protobuf_backend": _backend()}
    args.json.write_text(json.dumps({"machine": cpu_info(), "meta": meta, "rows": rows, "scenarionet": sn_rows}, indent=1))
    print(f"wrote {args.json}")


def _scenarionet(files, repeat: int) -> list[dict]:
    from flowplan.data.scenarionet.decode import decode_scenarionet
    from flowplan.data.scenarionet.reader import read_pickle
    from flowplan.data.scenarionet.safe_pickle import loads

    rows = []
    for path in files:
        data = path.read_bytes()
        obj = loads(data, str(path))
        n = len(decode_scenarionet(obj))
        unpickle = _best(lambda: loads(data, str(path)), repeat)
        decode = _best(lambda: decode_scenarionet(obj), repeat)
        read = _best(lambda: read_pickle(path), repeat)
        rows.append({"file": path.name, "bytes": len(data), "scenes": n, "unpickle_ms": unpickle * 1e3,
                     "decode_ms": decode * 1e3, "read_ms": read * 1e3, "scenes_per_s": n / read,
                     "files_per_s": 1 / read})
    if rows:
        print(f"\n{'ScenarioNet file':<40}{'MB':>6}{'scenes':>7}{'unpickle':>9}{'decode':>8}{'read ms':>8}"
              f"{'scen/s':>8}")
        for r in rows:
            print(f"{r['file']:<40}{r['bytes'] / 1e6:>6.2f}{r['scenes']:>7}{r['unpickle_ms']:>9.2f}"
                  f"{r['decode_ms']:>8.2f}{r['read_ms']:>8.2f}{r['scenes_per_s']:>8.0f}")
    return rows


def _backend() -> str:
    from google.protobuf.internal import api_implementation

    return api_implementation.Type()


if __name__ == "__main__":
    main()
