"""Preprocessing and data-loading throughput on this machine.

1. ``flowplan preprocess`` scenarios/s with W workers on SUMO-generated data
   (generated here unless --generated DIR is given) and on the shared real
   WOMD files (their records repeated to --real-copies scenarios).
2. DataLoader samples/s over the cache (batch 64, shuffled, 0 and 2 workers).
3. Cache format: random single-sample reads from .npy memory maps against
   the same shard as .npz (uncompressed and compressed), and bytes on disk.

Targets (issue 4): >= 100 scenarios/s preprocessing on 2 cores; the loader
>= 20x what training consumes.

    python benchmarks/bench_preprocess.py [--generated DIR] [--workers 2] [--json OUT]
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

import numpy as np

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "womd"


def _preprocess(inputs, cache, workers) -> tuple[int, int, float]:
    from flowplan.data.preprocess import preprocess
    from flowplan.data.womd.reader import expand_paths
    from flowplan.data.womd.tfrecord import count_records

    n = sum(count_records(p) for p in expand_paths(inputs))
    t = time.perf_counter()
    summary = preprocess(inputs, cache, workers=workers, progress=False)
    return n, summary["samples"], time.perf_counter() - t


def _loader(cache, workers: int, batches: int = 40) -> float:
    import torch

    from flowplan.data.dataset import CacheDataset, collate

    ds = CacheDataset(cache)
    dl = torch.utils.data.DataLoader(ds, batch_size=64, shuffle=True, num_workers=workers, collate_fn=collate,
                                     persistent_workers=False, generator=torch.Generator().manual_seed(0))
    it = iter(dl)
    next(it)  # start-up (worker spawn) not counted
    n, t = 0, time.perf_counter()
    for _, b in zip(range(batches), it):
        n += b.batch_size
    return n / (time.perf_counter() - t)


def _formats(cache: Path, reads: int = 300) -> list[dict]:
    shard = sorted(d for d in (cache / "shards").iterdir() if not d.name.startswith("."))[0]
    names = [p.stem for p in shard.glob("*.npy")]
    arrays = {n: np.load(shard / f"{n}.npy") for n in names}
    tmp = Path(tempfile.mkdtemp())
    np.savez(tmp / "u.npz", **arrays)
    np.savez_compressed(tmp / "c.npz", **arrays)
    count = len(arrays["goal"])
    idx = np.random.default_rng(0).integers(0, count, reads)
    rows = []
    mm = {n: np.load(shard / f"{n}.npy", mmap_mode="r") for n in names}
    t = time.perf_counter()
    for i in idx:
        {n: np.array(a[i]) for n, a in mm.items()}
    rows.append({"format": "npy memory map", "ms_per_sample": (time.perf_counter() - t) / reads * 1e3,
                 "bytes": sum((shard / f"{n}.npy").stat().st_size for n in names)})
    for label, f in (("npz", tmp / "u.npz"), ("npz compressed", tmp / "c.npz")):
        t = time.perf_counter()
        for i in idx[: reads // 10]:  # an npz member must be read whole for one sample
            with np.load(f) as z:
                {n: z[n][i] for n in names}
        rows.append({"format": label, "ms_per_sample": (time.perf_counter() - t) / (reads // 10) * 1e3,
                     "bytes": f.stat().st_size})
    shutil.rmtree(tmp)
    return rows


def _best_ms(f, reps: int = 10, rounds: int = 7) -> float:
    """The fastest of ``rounds`` means over ``reps`` calls, in ms (the machine's noise removed)."""
    f()
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(reps):
            f()
        best = min(best, (time.perf_counter() - t) / reps * 1e3)
    return best


def _stages() -> list[dict]:
    """Where one real WOMD record's time goes, per shared record: decode, the lane index, the
    logged route, the map polylines, and the whole feature function (one process)."""
    from flowplan.data import features as F
    from flowplan.data.lanes import LaneIndex
    from flowplan.data.womd.decode import decode_scenario
    from flowplan.data.womd.tfrecord import iter_records

    cfg, rows = F.FeatureConfig(), []
    for name in ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord"):
        if not (REAL / name).exists():
            continue
        data = next(iter(iter_records(REAL / name)))[1]
        sc = decode_scenario(data)[0]
        tr, ego, cur = sc.tracks, sc.sdc_index, sc.current_time_index
        lanes = LaneIndex(sc.map)
        origin = np.array([tr.xyz[ego, cur, 0], tr.xyz[ego, cur, 1], float(tr.heading[ego, cur])], np.float64)
        rows.append({"record": name, "lane_points": len(sc.map.lanes.points),
                     "decode_ms": _best_ms(lambda: decode_scenario(data)),
                     "lane_index_ms": _best_ms(lambda: LaneIndex(sc.map)),
                     "route_ms": _best_ms(lambda: F.logged_route(sc, sc.sdc_index, cfg, lanes)),
                     "map_polylines_ms": _best_ms(lambda: F.map_polylines(sc, origin, cfg)),
                     "features_ms": _best_ms(lambda: F.make_samples(sc, cfg))})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--generated", type=Path, default=None, help="existing flowplan generate output")
    ap.add_argument("--scenarios", type=int, default=1000, help="to generate when --generated is not given")
    ap.add_argument("--real-copies", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "preprocess.json")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench-preprocess-"))
    rows, loader, formats, stages = [], [], [], []
    try:
        gen = args.generated
        if gen is None:
            from flowplan.data.sumo.generate import GenerateConfig, generate

            gen = root / "generated"
            generate(GenerateConfig(out=gen, scenarios=args.scenarios, seed=5, workers=args.workers), progress=False)
        n, s, wall = _preprocess([gen], root / "cache-sumo", args.workers)
        rows.append({"data": "SUMO-generated", "scenarios": n, "samples": s, "wall_s": wall, "scen_per_s": n / wall})
        real = [REAL / "motion_data_one_scenario.tfrecord", REAL / "womd_scenario_input.tfrecord"]
        if all(p.exists() for p in real):
            from flowplan.data.womd.tfrecord import TFRecordWriter, iter_records

            recs = [d for p in real for _, d in iter_records(p)]
            with TFRecordWriter(root / "real" / "real.tfrecord") as w:
                for k in range(args.real_copies):
                    w.write(recs[k % len(recs)])
            n, s, wall = _preprocess([root / "real"], root / "cache-real", args.workers)
            rows.append({"data": "real WOMD (2 records repeated)", "scenarios": n, "samples": s, "wall_s": wall,
                         "scen_per_s": n / wall})
        for w in (0, 2):
            loader.append({"workers": w, "samples_per_s": _loader(root / "cache-sumo", w)})
        formats = _formats(root / "cache-sumo")
        stages = _stages()
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'preprocess':<34}{'scen':>6}{'samples':>9}{'wall s':>8}{'scen/s':>9}")
    for r in rows:
        print(f"{r['data']:<34}{r['scenarios']:>6}{r['samples']:>9}{r['wall_s']:>8.2f}{r['scen_per_s']:>9.1f}")
    print(f"\n{'one real record, ms (best of 7)':<38}{'decode':>8}{'lanes':>8}{'route':>8}{'map':>8}{'features':>10}")
    for r in stages:
        print(f"{r['record']:<38}{r['decode_ms']:>8.2f}{r['lane_index_ms']:>8.2f}{r['route_ms']:>8.2f}"
              f"{r['map_polylines_ms']:>8.2f}{r['features_ms']:>10.2f}")
    print(f"\n{'dataloader (batch 64)':<34}{'samples/s':>10}")
    for r in loader:
        print(f"{str(r['workers']) + ' workers':<34}{r['samples_per_s']:>10.0f}")
    print(f"\n{'cache format':<34}{'ms/sample':>10}{'MB/shard':>10}")
    for r in formats:
        print(f"{r['format']:<34}{r['ms_per_sample']:>10.3f}{r['bytes'] / 1e6:>10.2f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    from flowplan.core.machine import cpu_info  # here: the spawned workers re-import this script, and it imports torch

    args.json.write_text(json.dumps({"machine": cpu_info(), "meta": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                              "workers": args.workers},
                                     "preprocess": rows, "stages": stages, "loader": loader, "formats": formats},
                                    indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
