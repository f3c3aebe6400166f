"""Normalisation of trajectory states (the flow model works in normalised units).

Statistics are fitted on the training cache over every valid future state,
separately for the **ego** and for the **predicted agents** (group 0 / 1):
ego futures start at the origin and run forward, agents start anywhere within
R_o and go anywhere, so one set of statistics would blur both (measured on
2000 generated scenes: at the last step the ego's x spread is about half the
pooled one). Within a group, ``mode="step"`` (default) keeps one mean/std per
future step and channel (position spread grows with the horizon, so a single
scale per channel would leave early steps near zero); ``mode="channel"`` keeps
one per channel. The transform is affine and exactly invertible.
Saved as JSON next to the cache and, later, inside every checkpoint.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowplan.core.io import write_atomic

MIN_STD = 0.05  # m or m/s: keeps the first future steps from blowing up
EGO, AGENTS = 0, 1


@dataclass(frozen=True)
class Normalizer:
    """mean, std: (2, Tf, 4) float64 for [ego, agents] (rows equal over Tf for ``mode="channel"``)."""

    mean: np.ndarray
    std: np.ndarray
    mode: str = "step"
    count: tuple[int, int] = (0, 0)

    def _params(self, like, slots: int | None):
        """mean/std broadcastable to ``like``: (Tf, 4) for the ego, or (1 + A, Tf, 4) joint."""
        groups = [EGO] if slots is None else [EGO] + [AGENTS] * (slots - 1)
        mean, std = self.mean[groups], self.std[groups]
        if slots is None:
            mean, std = mean[0], std[0]
        if hasattr(like, "new_tensor"):  # a torch tensor (this module does not import torch: the
            # preprocessing workers would pay a second's import for it)
            return like.new_tensor(mean), like.new_tensor(std)
        dtype = np.asarray(like).dtype
        return mean.astype(dtype, copy=False), std.astype(dtype, copy=False)

    def normalize(self, x):
        """Joint (..., 1 + A, Tf, 4) world-unit states (ego first) -> normalised (numpy or torch)."""
        mean, std = self._params(x, x.shape[-3])
        return (x - mean) / std

    def denormalize(self, z):
        """Exact inverse of :meth:`normalize`."""
        mean, std = self._params(z, z.shape[-3])
        return z * std + mean

    def normalize_ego(self, x):
        """Ego-only (..., Tf, 4) states."""
        mean, std = self._params(x, None)
        return (x - mean) / std

    def to_dict(self) -> dict:
        return {"mode": self.mode, "count": list(self.count), "mean": self.mean.tolist(), "std": self.std.tolist()}

    @staticmethod
    def from_dict(d: dict) -> "Normalizer":
        return Normalizer(np.array(d["mean"], np.float64), np.array(d["std"], np.float64), d["mode"],
                          tuple(d["count"]))

    def save(self, path: Path) -> None:
        write_atomic(path, json.dumps(self.to_dict()))

    @staticmethod
    def load(path: Path) -> "Normalizer":
        return Normalizer.from_dict(json.loads(Path(path).read_text()))

    @staticmethod
    def fit(ego: np.ndarray, ego_valid: np.ndarray, agents: np.ndarray, agents_valid: np.ndarray,
            mode: str = "step") -> "Normalizer":
        """From (N, Tf, 4) ego and (N, A, Tf, 4) agent states with their validity masks."""
        e, a = _Acc(ego.shape[-2]), _Acc(ego.shape[-2])
        e.add(ego, ego_valid)
        a.add(agents, agents_valid)
        return _combine(e, a, mode)


class _Acc:
    """Running count / sum / sum of squares per (step, channel), float64."""

    def __init__(self, tf: int):
        self.n = np.zeros((tf, 1))
        self.s = np.zeros((tf, 4))
        self.ss = np.zeros((tf, 4))

    def add(self, x: np.ndarray, valid: np.ndarray) -> None:
        tf = x.shape[-2]
        x = np.asarray(x, np.float64).reshape(-1, tf, 4)
        v = np.asarray(valid, bool).reshape(-1, tf)[..., None]
        self.n += v.sum(0)
        self.s += np.where(v, x, 0).sum(0)
        self.ss += np.where(v, x * x, 0).sum(0)

    def moments(self, mode: str) -> tuple[np.ndarray, np.ndarray]:
        if mode == "channel":
            n, s, ss = self.n.sum(0, keepdims=True), self.s.sum(0, keepdims=True), self.ss.sum(0, keepdims=True)
        elif mode == "step":
            n, s, ss = self.n, self.s, self.ss
        else:
            raise ValueError(f"normaliser mode {mode!r}: step | channel")
        n_safe = np.maximum(n, 1)
        mean = np.where(n > 0, s / n_safe, 0.0)
        std = np.sqrt(np.maximum(ss / n_safe - mean**2, 0))
        std = np.maximum(np.where(n > 1, std, 1.0), MIN_STD)
        return np.broadcast_to(mean, self.s.shape), np.broadcast_to(std, self.s.shape)


def _combine(e: _Acc, a: _Acc, mode: str) -> Normalizer:
    (me, se), (ma, sa) = e.moments(mode), a.moments(mode)
    return Normalizer(np.stack([me, ma]), np.stack([se, sa]), mode, (int(e.n.sum()), int(a.n.sum())))


def fit_normalizer(cache: Path, mode: str = "step", tf: int = 80) -> Normalizer:
    """Fit on every shard of a cache (the training split)."""
    e, a = _Acc(tf), _Acc(tf)
    for d in sorted(x for x in (Path(cache) / "shards").iterdir() if not x.name.startswith(".")):
        e.add(np.load(d / "ego_future.npy", mmap_mode="r"), np.load(d / "ego_future_valid.npy", mmap_mode="r"))
        valid = np.load(d / "agents_future_valid.npy") & np.load(d / "agents_valid.npy")[..., None]
        a.add(np.load(d / "agents_future.npy", mmap_mode="r"), valid)
    return _combine(e, a, mode)
