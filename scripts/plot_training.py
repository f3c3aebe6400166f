"""Training curves from one or more runs' train_log.csv (for docs/).

    python scripts/plot_training.py OUT.png RUN_DIR[:label] [RUN_DIR[:label] ...]
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read(run: Path) -> dict[str, np.ndarray]:
    rows = list(csv.DictReader(open(run / "train_log.csv")))
    out = {}
    for k in rows[0]:
        out[k] = np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])
    return out


def smooth(x: np.ndarray, k: int = 25) -> np.ndarray:
    if len(x) < k:
        return x
    return np.convolve(x, np.ones(k) / k, mode="valid")


def main(out: str, *runs: str) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    for spec in runs:
        path, _, label = spec.partition(":")
        d = read(Path(path))
        label = label or Path(path).name
        s = d["step"]
        k = 25 if len(s) > 100 else 1
        axes[0].plot(s[k - 1:], smooth(d["flow"], k), label=label)
        axes[1].plot(s[k - 1:], smooth(d["encoder"], k), label=label)
        v = ~np.isnan(d["val_error"]) if "val_error" in d else ~np.isnan(d["val_loss"])
        axes[2].plot(s[v], d["val_error"][v] if "val_error" in d else d["val_loss"][v], "o-", label=label)
        axes[3].plot(s[k - 1:], smooth(d["sigma"], k), label=label)
    titles = ["train flow loss (eq. 1)", "train encoder loss (dense future)", "validation velocity MSE e (EMA)",
              "mean predicted sigma"]
    for ax, t in zip(axes, titles):
        ax.set_title(t, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:])
