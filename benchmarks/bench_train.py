"""Training throughput (samples/s) for each model preset on this machine.

Builds a small cache per preset from generated SUMO scenes (feature sizes of
the same preset: cpu-small N_ctx 64 / N_m 256, paper 128 / 768), then times
``Trainer.train_step`` (forward, backward, AdamW, EMA) after two warm-up
steps. Prints a table, writes JSON. Runs on CUDA when available.

    python benchmarks/bench_train.py [--steps 8] [--batch-size 32] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--presets", default="cpu-small,paper")
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "train.json")
    args = ap.parse_args()
    from flowplan.data.features import FEATURE_PRESETS
    from flowplan.data.preprocess import preprocess
    from flowplan.data.sumo.generate import GenerateConfig, generate
    from flowplan.model.baselines import parameter_counts
    from flowplan.model.config import load_run_config
    from flowplan.train.trainer import Trainer

    root = Path(tempfile.mkdtemp(prefix="bench-train-"))
    rows = []
    try:
        generate(GenerateConfig(out=root / "gen", scenarios=max(96, 3 * args.batch_size), seed=3,
                                networks=("grid", "town"), workers=2), progress=False)
        for preset in args.presets.split(","):
            cache = root / f"cache-{preset}"
            preprocess([root / "gen"], cache, FEATURE_PRESETS[preset], progress=False, workers=2)
            cfg = load_run_config(None, preset)
            cfg = replace(cfg, train=replace(cfg.train, batch_size=args.batch_size, val_fraction=0.0))
            tr = Trainer(cfg, cache, root / f"run-{preset}", progress=False)
            times = []
            for k in range(args.steps + 2):
                if tr.device.type == "cuda":
                    torch.cuda.synchronize()
                t = time.perf_counter()
                tr.train_step()
                if tr.device.type == "cuda":
                    torch.cuda.synchronize()
                if k >= 2:
                    times.append(time.perf_counter() - t)
            med = float(np.median(times))
            rows.append({"preset": preset, "device": str(tr.device), "params": parameter_counts(cfg.model)["total"],
                         "batch_size": args.batch_size, "step_s": med, "samples_per_s": args.batch_size / med})
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'preset':<11}{'device':<8}{'params':>12}{'batch':>7}{'step s':>9}{'samples/s':>11}")
    for r in rows:
        print(f"{r['preset']:<11}{r['device']:<8}{r['params']:>12,}{r['batch_size']:>7}{r['step_s']:>9.3f}"
              f"{r['samples_per_s']:>11.1f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "torch": torch.__version__, "cpus": os.cpu_count(),
            "threads": torch.get_num_threads()}
    args.json.write_text(json.dumps({"machine": cpu_info(), "meta": meta, "rows": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
