"""Planner latency per stage (``flowplan bench``).

Times :meth:`ScenePlanner.plan` end to end (features excluded: they come from
the perception stack in deployment) for each backend on the same weights and
the same input, at K = 1 and K samples, after warm-up. Untrained weights of a
preset are fine for timing (they are seeded; the normalisation of the shipped
checkpoint is borrowed so the plans have realistic scale for the QP).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch

from flowplan.checkpoint import load_checkpoint, save_checkpoint, shipped
from flowplan.checkpoint.io import make_checkpoint
from flowplan.core.constants import DT
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import CacheDataset
from flowplan.data.features import FEATURE_PRESETS, FeatureConfig, GoalChannel, Sample, sample_spec
from flowplan.data.normalize import Normalizer
from flowplan.model.config import MODEL_PRESETS, RunConfig
from flowplan.model.flow import FlowPlannerNet
from flowplan.planner import DEFAULT_METHOD, SamplerConfig, build_planner

STAGES = ("encode", "sample", "qp", "total")


def random_sample(features: FeatureConfig, seed: int = 0) -> Sample:
    """A plausible, fully synthetic sample of the feature preset's shapes: an ego moving
    at 10 m/s along +x, agents and map points scattered within 50 m, 70% of slots valid."""
    rng = np.random.default_rng(seed)
    arrays = {}
    for name, (shape, dtype) in sample_spec(features).items():
        if dtype == np.bool_:
            arrays[name] = rng.random(shape) < 0.7
        elif np.issubdtype(dtype, np.integer):
            arrays[name] = rng.integers(0, 3, shape).astype(dtype)
        else:
            arrays[name] = rng.normal(0, 25, shape).astype(dtype)
    th = features.history
    t = (np.arange(th) - th + 1) * DT
    arrays["ego_history"][:] = np.stack([10 * t, 0 * t, 10 + 0 * t, 0 * t], 1)
    arrays["ego_history_valid"][:] = True
    arrays["ctx_valid"][0] = True
    arrays["ctx_history_valid"][0] = True
    arrays["agents_ctx_index"][:] = np.arange(features.num_agents)
    g = np.zeros(len(GoalChannel), np.float32)
    g[GoalChannel.X], g[GoalChannel.COS_H], g[GoalChannel.VX] = 80.0, 1.0, 10.0
    arrays["goal"] = g
    arrays["origin"] = np.zeros(3)
    return Sample(scenario_id="synthetic", ego_track=0, interactive=False, **arrays)


def untrained_checkpoint(preset: str, out: Path, seed: int = 0) -> Path:
    """A slim checkpoint of seeded random weights of ``preset`` (the normalisation of the shipped
    cpu-small model, so plans have realistic scale for the QP)."""
    if preset not in MODEL_PRESETS:
        raise FlowplanError(f"preset {preset!r}: one of {', '.join(MODEL_PRESETS)}")
    torch.manual_seed(seed)
    ships = shipped()
    norm = (load_checkpoint(ships["cpu-small"]).normalizer if "cpu-small" in ships
            else Normalizer(np.zeros((2, 80, 4)), np.ones((2, 80, 4))))
    cfg = MODEL_PRESETS[preset]
    net = FlowPlannerNet(cfg, norm)
    ck = make_checkpoint(RunConfig(model=cfg, preset=preset), FEATURE_PRESETS[preset], norm, net.state_dict(),
                         step=0)
    return save_checkpoint(ck, out)


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "std": float(a.std())}


def bench(preset: str = "cpu-small", *, checkpoint: str | Path | None = None, backends=("torch", "onnx"),
          samples: int = 6, repeats: int = 20, warmup: int = 3, sampler=None, threads: int | None = None,
          precision: str = "fp32", device: str = "cpu", data: str | Path | None = None, variant: str | None = None,
          progress=None) -> dict:
    """Latency table: for each backend and K in (1, samples), per-stage mean / median /
    p90 (ms) and the NFE. ``variant``: the method (default: the checkpoint family's default,
    flow-adaptive for a trained flow checkpoint; an untrained one runs Euler-5). ``data``: a
    sample cache whose first sample is planned (default: :func:`random_sample`; a trained
    model's adaptive NFE is only meaningful on real input). Returns a JSON-ready dict."""
    threads = threads or torch.get_num_threads()
    with tempfile.TemporaryDirectory(prefix="flowplan-bench-") as tmp:
        tmp = Path(tmp)
        if checkpoint is None:
            checkpoint = untrained_checkpoint(preset, tmp / f"{preset}-untrained.pt")
            trained = False
        else:
            trained = True
        ck = load_checkpoint(checkpoint)
        preset = ck.preset
        name = variant or DEFAULT_METHOD[ck.method]
        if ck.method == "flow" and sampler is None and not (trained and ck.sampler):
            sampler = SamplerConfig(method="euler", steps=5)
        if data is not None:
            ds = CacheDataset(data)
            if len(ds) == 0:
                raise FlowplanError(f"{data}: empty cache")
            sample = ds.sample(0)
        else:
            sample = random_sample(ck.features)
        rows = []
        described = {}
        for be in backends:
            if ck.method != "flow" and be != "torch":
                continue  # the baselines run on the torch backend only
            kw = {"onnx_dir": tmp / "onnx"} if be == "onnx" else {"precision": precision, "device": device}
            planner = build_planner(name, ck, backend=be, sampler=sampler if ck.method == "flow" else None,
                                    threads=threads, **kw)
            described = planner.describe()
            for k in sorted({1, samples}):
                for i in range(warmup):
                    planner.plan(sample, num_samples=k, seed=i)
                times = {s: [] for s in STAGES}
                nfe = []
                for i in range(repeats):
                    p = planner.plan(sample, num_samples=k, seed=i)
                    for s in STAGES:
                        times[s].append(p.timings_ms[s] - (p.timings_ms["features"] if s == "total" else 0.0))
                    nfe.append(float(p.nfe.mean()))
                    if progress:
                        progress()
                rows.append({"backend": be, "samples": k, "nfe_mean": float(np.mean(nfe)),
                             **{s: _stats(v) for s, v in times.items()}})
            del planner
    return {"preset": preset, "trained": trained, "sampler": described, "threads": threads,
            "precision": precision, "device": device, "input": str(data) if data else "synthetic",
            "method": name,
            "repeats": repeats, "rows": rows, "torch": torch.__version__}


def format_table(result: dict) -> str:
    """Markdown table of :func:`bench`'s result, with the speed-up of each backend over torch."""
    lines = [f"{result.get('method', 'flow')}, preset {result['preset']} "
             f"({'trained' if result['trained'] else 'untrained'} weights), sampler "
             f"{result['sampler']['method']}"
             + (f" eta {result['sampler']['eta']:.3g}" if result['sampler']['method'] == "adaptive" else
                f"-{result['sampler']['steps']}")
             + (f", then {result['sampler']['refine']}" if result['sampler'].get('refine', 'none') != "none" else "")
             + f", input {result.get('input', 'synthetic')}, {result['threads']} threads, torch {result.get('precision', 'fp32')} on "
               f"{result.get('device', 'cpu')}, {result['repeats']} repeats; times in ms (features excluded)",
             "",
             "| backend | K | NFE | encode med | sample med | QP med | total mean | total median | total p90 | "
             "speed-up (median) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    base = {r["samples"]: r["total"]["median"] for r in result["rows"] if r["backend"] == "torch"}
    for r in result["rows"]:
        sp = base.get(r["samples"])
        ratio = f"{sp / r['total']['median']:.2f}x" if sp else "-"
        lines.append(f"| {r['backend']} | {r['samples']} | {r['nfe_mean']:.1f} | {r['encode']['median']:.1f} | "
                     f"{r['sample']['median']:.1f} | {r['qp']['median']:.2f} | {r['total']['mean']:.1f} | "
                     f"{r['total']['median']:.1f} | {r['total']['p90']:.1f} | {ratio} |")
    return "\n".join(lines)

