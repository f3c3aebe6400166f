"""Pick the adaptive sampler's eta for a target mean NFE on a validation cache.

NFE falls as eta grows (eps_t = clip(eta / sigma, eps_min, 1 - t)), so eta is
found by bisection in log space. Every sample of the cache is encoded once;
each trial eta re-runs only the sampler, with the same noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch

from flowplan.checkpoint import load_checkpoint, save_checkpoint
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import CacheDataset, collate
from flowplan.model.inputs import EncoderInputs
from flowplan.sampling import adaptive_euler


@dataclass(frozen=True)
class Calibration:
    """eta chosen, the mean NFE it gives on the set, and the trials (eta, mean NFE)."""

    eta: float
    mean_nfe: float
    target_nfe: float
    samples: int
    trials: list[tuple[float, float]]
    eps_min: float
    max_nfe: int


_BATCH = 64  # samples encoded and sampled at a time
_SEED = 0  # the initial noise's: every calibration of one checkpoint on one cache draws the same


def calibrate_eta(planner, cache: str | Path, target_nfe: float, *, samples: int = 256, eps_min: float = 0.01,
                  max_nfe: int = 100, iterations: int = 14, progress=None, goal: bool = True) -> Calibration:
    """eta whose mean NFE over the first ``samples`` samples of ``cache`` is nearest
    ``target_nfe`` (ties: the larger eta, i.e. the cheaper sampler); ``goal`` False: each sample
    conditioned on its route alone (the all-zero goal vector)."""
    if not 1 <= target_nfe <= max_nfe:
        raise FlowplanError(f"target NFE {target_nfe} must lie in [1, {max_nfe}]")
    ds = CacheDataset(cache)
    n = min(samples, len(ds))
    if n == 0:
        raise FlowplanError(f"{cache}: empty cache")
    be = planner.backend
    cs, zs = [], []
    gen = torch.Generator().manual_seed(_SEED)
    for k in range(0, n, _BATCH):
        b = collate([ds[i] for i in range(k, min(n, k + _BATCH))])
        cs.append(be.encode(EncoderInputs.of(b), b.goal if goal else torch.zeros_like(b.goal)))
        zs.append(torch.randn((b.batch_size, 1 + planner.num_agents, planner.space.length, 4), generator=gen))

    def mean_nfe(eta: float) -> float:
        total = 0
        for c, z0 in zip(cs, zs):
            res = adaptive_euler(lambda z, t, i, c=c: be.velocity(z, t, c[i]), z0, eta=eta, eps_min=eps_min,
                                 max_nfe=max_nfe)
            total += int(res.nfe.sum())
        return total / n

    trials = []
    lo, hi = math.log(1e-4), math.log(10.0)
    for _ in range(iterations):
        mid = (lo + hi) / 2
        m = mean_nfe(math.exp(mid))
        trials.append((math.exp(mid), m))
        if progress:
            progress(math.exp(mid), m)
        if m > target_nfe:
            lo = mid
        else:
            hi = mid
    eta, m = min(trials, key=lambda em: (abs(em[1] - target_nfe), -em[0]))
    return Calibration(eta, m, float(target_nfe), n, trials, eps_min, max_nfe)


def write_calibration(checkpoint: str | Path, cal: Calibration) -> Path:
    """Store the calibrated sampler in the checkpoint file (``sampler`` and ``calibration`` in its
    metadata; atomic rewrite): the ``flow-adaptive`` method then uses it unless told otherwise."""
    ck = load_checkpoint(checkpoint)
    if ck.kind == "onnx":
        raise FlowplanError(f"{checkpoint}: calibrate the checkpoint file, then export it again")
    ck = ck.with_meta(sampler={"method": "adaptive", "eta": cal.eta, "eps_min": cal.eps_min, "max_nfe": cal.max_nfe},
                      calibration={"target_nfe": cal.target_nfe, "mean_nfe": cal.mean_nfe, "samples": cal.samples,
                                   "trials": [list(t) for t in cal.trials]})
    return save_checkpoint(ck, ck.source)


__all__ = ["Calibration", "calibrate_eta", "write_calibration"]
