"""U-Net input layout: agents as channels vs agents as a batch axis (forward time, CPU).

The same VelocityUNet either sees the (1 + N_o) x 4 states as channels, or is
applied to each agent's 4 channels with the agents folded into the batch.

    python benchmarks/bench_unet_layout.py [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from flowplan.model.config import MODEL_PRESETS
from flowplan.model.unet import VelocityUNet
from flowplan.core.machine import cpu_info

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", type=Path, default=REPO / "benchmarks" / "results" / "unet_layout.json")
    args = ap.parse_args()
    torch.set_num_threads(2)
    rows = []
    for preset in ("cpu-small", "paper"):
        cfg = MODEL_PRESETS[preset].unet
        nets = {"channels": VelocityUNet(cfg, 6, 4, 128, 80).eval(), "batch axis": VelocityUNet(cfg, 1, 4, 128, 80).eval()}
        for b in (1, 16):
            z, t, c = torch.randn(b, 6, 80, 4), torch.rand(b), torch.randn(b, 128)
            inputs = {"channels": (z, t, c),
                      "batch axis": (z.reshape(b * 6, 1, 80, 4), t.repeat_interleave(6), c.repeat_interleave(6, 0))}
            for layout, net in nets.items():
                with torch.no_grad():
                    for _ in range(2):
                        net(*inputs[layout])
                    t0 = time.perf_counter()
                    for _ in range(5):
                        net(*inputs[layout])
                rows.append({"preset": preset, "batch": b, "layout": layout,
                             "ms": 1e3 * (time.perf_counter() - t0) / 5})
    print(f"{'preset':<11}{'batch':>6}  {'layout':<12}{'ms':>8}")
    for r in rows:
        print(f"{r['preset']:<11}{r['batch']:>6}  {r['layout']:<12}{r['ms']:>8.1f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": cpu_info(), "rows": rows}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
