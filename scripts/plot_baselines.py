"""Training curves of the baselines side by side, from their runs' train_log.csv (for docs/baselines.md).

    python scripts/plot_baselines.py docs/baselines_training.png \
        transformer=runs/transformer-spline diffusion=runs/diffusion-cpu-small consistency=runs/consistency-ect

Panels: the method's own objective (train, 50-step running mean), the total loss on the
hold-out set, and the hold-out regression error of the prediction against the recorded future.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_log(run: Path) -> dict[str, np.ndarray]:
    path = run / "train_log.csv"
    if not path.exists():
        sys.exit(f"{path}: no training log")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    col = lambda k: np.array([float(r[k]) if r[k] else np.nan for r in rows])  # noqa: E731
    return {k: col(k) for k in ("step", "flow", "val_loss", "val_error")}


def main(argv: list[str]) -> None:
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        sys.exit(__doc__)
    out = Path(argv[0])
    runs = {a.split("=", 1)[0]: read_log(Path(a.split("=", 1)[1])) for a in argv[1:]}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for name, log in runs.items():
        k = 50
        smooth = np.convolve(log["flow"], np.ones(k) / k, mode="valid")
        axes[0].plot(log["step"][k - 1:], smooth, label=name)
        v = ~np.isnan(log["val_loss"])
        axes[1].plot(log["step"][v], log["val_loss"][v], "o-", label=name)
        axes[2].plot(log["step"][v], log["val_error"][v], "o-", label=name)
    for ax, title in zip(axes, ("own objective (train, running mean)", "hold-out loss (total)",
                                "hold-out error vs recorded future")):
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.legend()
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
