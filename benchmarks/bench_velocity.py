"""One velocity call of the flow U-Net: fp32 against the bf16 inference U-Net of ``--precision
bf16-gemm`` (flowplan.model.unet_bf16.Bf16UNet), per preset and batch (the K samples).

Seeded weights with the zero-initialised output layer randomised (so v has a scale and the
relative error means something); the two are timed interleaved, call by call in random order,
after warm-up calls, on 2 threads. Prints a table and writes JSON.

    python benchmarks/bench_velocity.py [--presets paper cpu-small] [--batches 1 6] [--calls 30] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from flowplan.model.config import MODEL_PRESETS
from flowplan.model.unet import VelocityUNet
from flowplan.model.unet_bf16 import Bf16UNet
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]
SLOTS, STATE, LENGTH = 6, 4, 80


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", nargs="+", default=["paper", "cpu-small"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 6])
    ap.add_argument("--calls", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "velocity.json")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    print("| preset | K | fp32 median (ms) | bf16-gemm median (ms) | speed-up | relative error in v |")
    print("| --- | --- | --- | --- | --- | --- |")
    for preset in args.presets:
        cfg = MODEL_PRESETS[preset]
        torch.manual_seed(0)
        net = VelocityUNet(cfg.unet, SLOTS, STATE, cfg.encoder.context_dim, LENGTH).eval()
        torch.nn.init.normal_(net.out[-1].weight, std=0.05)
        fast = Bf16UNet(net)
        for k in args.batches:
            z, t = torch.randn(k, SLOTS, LENGTH, STATE), torch.rand(k)
            c = torch.randn(k, cfg.encoder.context_dim)
            calls = {"fp32": lambda: net(z, t, c), "bf16-gemm": lambda: fast(z, t, c)}
            times: dict[str, list[float]] = {name: [] for name in calls}
            with torch.no_grad():
                ref = net(z, t, c)[0]
                err = ((fast(z, t, c)[0] - ref).norm() / ref.norm()).item()
                for f in calls.values():
                    for _ in range(3):
                        f()
                order = np.random.default_rng(0)
                for _ in range(args.calls):
                    for name in order.permutation(list(calls)):
                        t0 = time.perf_counter()
                        calls[name]()
                        times[name].append((time.perf_counter() - t0) * 1e3)
            med = {name: float(np.median(v)) for name, v in times.items()}
            rows.append({"preset": preset, "K": k, "fp32_ms": med["fp32"], "bf16_gemm_ms": med["bf16-gemm"],
                         "rel_error_v": err, "threads": args.threads, "calls": args.calls})
            print(f"| {preset} | {k} | {med['fp32']:.2f} | {med['bf16-gemm']:.2f} | "
                  f"{med['fp32'] / med['bf16-gemm']:.2f}x | {err:.1e} |")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "rows": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
