"""Planner latency per stage (``flowplan bench``).

Times :meth:`FlowPlanner.plan` end to end (features excluded: they come from
the perception stack in deployment) for each backend on the same weights and
the same input, at K = 1 and K samples, after warm-up. Untrained weights of a
preset are fine for timing (they are seeded; the normalisation of the shipped
checkpoint is borrowed so the plans have realistic scale for the QP).
"""

from __future__ import annotations

import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from flowplan.data.features import FEATURE_PRESETS, FeatureConfig, GoalChannel, Sample, sample_spec
from flowplan.errors import FlowplanError

REPO_CHECKPOINT = Path(__file__).resolve().parents[2] / "checkpoints" / "cpu-small.pt"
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
    t = (np.arange(th) - th + 1) * 0.1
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
    """A slim checkpoint of seeded random weights of ``preset``."""
    from flowplan.data.normalize import Normalizer
    from flowplan.model.config import MODEL_PRESETS
    from flowplan.model.flow import FlowPlannerNet
    from flowplan.train.trainer import TrainConfig

    if preset not in MODEL_PRESETS:
        raise FlowplanError(f"preset {preset!r}: one of {', '.join(MODEL_PRESETS)}")
    torch.manual_seed(seed)
    if REPO_CHECKPOINT.exists():
        norm = torch.load(REPO_CHECKPOINT, map_location="cpu", weights_only=False)["normalizer"]
    else:
        norm = Normalizer(np.zeros((2, 80, 4)), np.ones((2, 80, 4))).to_dict()
    cfg = MODEL_PRESETS[preset]
    net = FlowPlannerNet(cfg, Normalizer.from_dict(norm))
    ck = {"format": "flowplan-weights/1", "model": net.state_dict(), "normalizer": norm,
          "config": {"model": asdict(cfg), "train": asdict(TrainConfig()), "preset": preset}, "step": 0,
          "best_val": None}
    torch.save(ck, out)
    return out


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "std": float(a.std())}


def bench(preset: str = "cpu-small", *, checkpoint: str | Path | None = None, backends=("torch", "onnx"),
          samples: int = 6, repeats: int = 20, warmup: int = 3, sampler=None, threads: int | None = None,
          precision: str = "fp32", device: str = "cpu", data: str | Path | None = None, variant: str | None = None,
          progress=None) -> dict:
    """Latency table: for each backend and K in (1, samples), per-stage mean / median /
    p90 (ms) and the NFE. ``data``: a sample cache whose first sample is planned
    (default: :func:`random_sample`; a trained model's adaptive NFE is only meaningful on
    real input). Returns a JSON-ready dict."""
    from flowplan.export.onnx import export_onnx
    from flowplan.planner.planner import FlowPlanner, SamplerConfig

    threads = threads or torch.get_num_threads()
    with tempfile.TemporaryDirectory(prefix="flowplan-bench-") as tmp:
        tmp = Path(tmp)
        if checkpoint is None:
            checkpoint = untrained_checkpoint(preset, tmp / f"{preset}-untrained.pt")
            trained = False
        else:
            trained = True
        ck = torch.load(checkpoint, map_location="cpu", weights_only=False)
        preset = ck["config"]["preset"]
        sampler = sampler or (SamplerConfig(**ck["sampler"]) if ck.get("sampler") and trained
                              else SamplerConfig(method="euler", steps=5))
        if data is not None:
            from flowplan.data.dataset import CacheDataset

            ds = CacheDataset(data)
            if len(ds) == 0:
                raise FlowplanError(f"{data}: empty cache")
            sample = ds.sample(0)
        else:
            sample = random_sample(FeatureConfig(**ck["features"]) if ck.get("features") else FEATURE_PRESETS[preset])
        rows = []
        described = asdict(sampler)
        baseline = ck["config"].get("method", "flow") != "flow"
        for be in backends:
            if baseline and be != "torch":
                continue  # the baselines run on the torch backend only
            kw = {}
            if be == "onnx":
                kw["onnx_dir"] = export_onnx(checkpoint, tmp / "onnx")
            else:
                kw.update(precision=precision, device=device)
            if baseline:
                from flowplan.planner.baselines import load_planner

                planner = load_planner(checkpoint, variant, threads=threads, **kw)
                described = planner.describe()
            else:
                planner = FlowPlanner.from_checkpoint(checkpoint, backend=be, sampler=sampler, threads=threads, **kw)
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
            "method": ck["config"].get("method", "flow") + (f" ({variant})" if variant else ""),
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

