"""Planner latency per stage (``flowplan bench``).

Times :meth:`ScenePlanner.plan` end to end (features excluded: they come from
the perception stack in deployment) for each backend on the same weights and
the same input, at K = 1 and K samples, after warm-up. Untrained weights of a
preset are fine for timing (they are seeded; the normalisation of the shipped
checkpoint is borrowed so the plans have realistic scale for the QP).
"""

from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from flowplan.checkpoint import load_checkpoint, save_checkpoint, shipped
from flowplan.checkpoint.io import make_checkpoint
from flowplan.core.constants import DT, FUTURE
from flowplan.core.errors import FlowplanError
from flowplan.data.dataset import CacheDataset
from flowplan.data.features import FEATURE_PRESETS, FeatureConfig, GoalChannel, Sample, sample_spec
from flowplan.data.normalize import Normalizer
from flowplan.export import OnnxOptions
from flowplan.core.comfort import comfort
from flowplan.model.config import MODEL_PRESETS, ModelConfig, RunConfig
from flowplan.model.flow import FlowPlannerNet
from flowplan.core.machine import auto_precision, cpu_info
from flowplan.core.methods import method as method_spec
from flowplan.planner import DEFAULT_METHOD, SamplerConfig, build_planner
from flowplan.planner.online import TICK_STAGES, OnlinePlanner
from flowplan.planner.planner import sample_of
from flowplan.sim.replay import NotDrivable, ReplaySim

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


def untrained_checkpoint(preset: str, out: Path, seed: int = 0, model: ModelConfig | None = None) -> Path:
    """A slim checkpoint of seeded random weights of ``preset`` (the normalisation of the shipped
    cpu-small model, so plans have realistic scale for the QP); ``model``: this model config
    instead of the preset's (a run config's, e.g. the preset with an override)."""
    if preset not in MODEL_PRESETS:
        raise FlowplanError(f"preset {preset!r}: one of {', '.join(MODEL_PRESETS)}")
    torch.manual_seed(seed)
    ships = shipped()
    norm = (load_checkpoint(ships["cpu-small"]).normalizer if "cpu-small" in ships
            else Normalizer(np.zeros((2, 80, 4)), np.ones((2, 80, 4))))
    cfg = MODEL_PRESETS[preset] if model is None else model
    net = FlowPlannerNet(cfg, norm)
    ck = make_checkpoint(RunConfig(model=cfg, preset=preset), FEATURE_PRESETS[preset], norm, net.state_dict(),
                         step=0)
    return save_checkpoint(ck, out)


def _stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs)
    return {"mean": float(a.mean()), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "std": float(a.std())}


def bench_runs(backends, precision: str = "fp32") -> list[tuple[str, str]]:
    """(backend, precision) of each row: eager fp32 first (the speed-up baseline), then every
    backend at ``precision`` where it supports it (onnx: fp32; torch-graph: fp32, bf16-encoder or
    bf16-gemm)."""
    runs = [("torch", "fp32")]
    for be in backends:
        prec = "fp32" if be == "onnx" else precision
        if be == "torch-graph" and prec == "bf16":
            prec = "bf16-encoder"
        if (be, prec) not in runs:
            runs.append((be, prec))
    return runs


def bench(preset: str = "cpu-small", *, checkpoint: str | Path | None = None, backends=("torch", "onnx"),
          samples: int = 6, repeats: int = 20, warmup: int = 3, sampler=None, threads: int | None = None,
          precision: str = "fp32", device: str = "cpu", data: str | Path | None = None, variant: str | None = None,
          progress=None, onnx_providers: list[str] | None = None, model: ModelConfig | None = None) -> dict:
    """Latency table: for each backend and K in (1, samples), per-stage mean / median /
    p90 (ms) and the NFE. ``variant``: the method (default: the checkpoint family's default,
    flow-adaptive for a trained flow checkpoint; an untrained one runs Euler-5). ``data``: a
    sample cache whose first sample is planned (default: :func:`random_sample`; a trained
    model's adaptive NFE is only meaningful on real input). ``onnx_providers``: onnxruntime's
    execution providers of the onnx rows (default the CPU). ``model``: without a checkpoint, the
    untrained weights' model config (default the preset's). Returns a JSON-ready dict."""
    threads = threads or torch.get_num_threads()
    with tempfile.TemporaryDirectory(prefix="flowplan-bench-") as tmp:
        tmp = Path(tmp)
        if checkpoint is None:
            checkpoint = untrained_checkpoint(preset, tmp / f"{preset}-untrained.pt", model=model)
            trained = False
        else:
            trained = True
        ck = load_checkpoint(checkpoint)
        preset = ck.preset
        if precision == "auto":
            precision = auto_precision(ck.run.model.encoder.d_model, device)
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
        for be, prec in bench_runs(backends, precision):
            if ck.method != "flow" and be != "torch":
                continue  # the baselines run on the torch backend only
            kw = {"onnx": OnnxOptions(tmp / "onnx", onnx_providers and tuple(onnx_providers))} if be == "onnx" else \
                {"precision": prec, "device": device}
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
                rows.append({"backend": be, "precision": prec, "samples": k, "nfe_mean": float(np.mean(nfe)),
                             **{s: _stats(v) for s, v in times.items()}})
            del planner
    return {"preset": preset, "trained": trained, "sampler": described, "threads": threads,
            "precision": precision, "device": device, "input": str(data) if data else "synthetic",
            "onnx_providers": onnx_providers or ["CPUExecutionProvider"],
            "method": name, "repeats": repeats, "rows": rows, "machine": cpu_info()}


def format_table(result: dict) -> str:
    """Markdown table of :func:`bench`'s result, with the speed-up of each backend over torch."""
    lines = [f"{result.get('method', 'flow')}, preset {result['preset']} "
             f"({'trained' if result['trained'] else 'untrained'} weights), sampler "
             f"{result['sampler']['method']}"
             + (f" eta {result['sampler']['eta']:.3g}" if result['sampler']['method'] == "adaptive" else
                f"-{result['sampler']['steps']}")
             + (f", then {result['sampler']['refine']}" if result['sampler'].get('refine', 'none') != "none" else "")
             + f", input {result.get('input', 'synthetic')}, {result['threads']} threads, precision {result.get('precision', 'fp32')} on "
               f"{result.get('device', 'cpu')}, {result['repeats']} repeats; times in ms (features excluded)",
             "",
             "| backend | K | NFE | encode med | sample med | QP med | total mean | total median | total p90 | "
             "total p99 | speed-up (median) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    base = {r["samples"]: r["total"]["median"] for r in result["rows"]
            if r["backend"] == "torch" and r.get("precision", "fp32") == "fp32"}
    for r in result["rows"]:
        sp = base.get(r["samples"])
        ratio = f"{sp / r['total']['median']:.2f}x" if sp else "-"
        label = r["backend"] + ("" if r.get("precision", "fp32") == "fp32" else f" ({r['precision']})")
        lines.append(f"| {label} | {r['samples']} | {r['nfe_mean']:.1f} | {r['encode']['median']:.1f} | "
                     f"{r['sample']['median']:.1f} | {r['qp']['median']:.2f} | {r['total']['mean']:.1f} | "
                     f"{r['total']['median']:.1f} | {r['total']['p90']:.1f} | {r['total'].get('p99', float('nan')):.1f} | "
                     f"{ratio} |")
    return "\n".join(lines)


#: the rows of the online benchmark: (label, backend, online); the first is the speed-up baseline
ONLINE_MODES = (("cold, eager torch", "torch", False), ("online, eager torch", "torch", True),
                ("online, torch-graph", "torch-graph", True), ("online, torch-compile", "torch-compile", True),
                ("online, onnx", "onnx", True))


def bench_online(scenes, *, checkpoint: str | Path | None = None, method: str | None = None, ticks: int = 40,
                 samples: int = 1, warmup: int = 3, threads: int | None = None, modes=ONLINE_MODES,
                 device: str = "cpu", precision: str = "fp32", sampler: SamplerConfig | None = None,
                 progress=None) -> dict:
    """Per-tick latency of planning along a drive, cold against online. Each scene of ``scenes``
    (:class:`~flowplan.data.types.Scenario` list) is replayed from the log (the expert drives, so
    every mode sees the same observations and goals); at every tick each mode plans the observed
    scene: "cold" = a fresh call with nothing kept (features from scratch, eager PyTorch), "online"
    = :class:`~flowplan.planner.online.OnlinePlanner` on a backend. Per mode and stage the
    p50 / p90 / p99 (ms, warm-up ticks excluded), the total's speed-up over the first mode, and
    the plan's quality next to it: the ego plan's ADE to the log (m), the selected sample's agent
    predictions' ADE to their logged futures (m; the same slots, selected on the full log), the
    largest distance from the first mode's plan (m), median jerk (m/s^3), mean NFE. A mode is
    (label, backend, online);
    ``precision`` applies to the online modes (the cold eager baseline stays fp32); ``sampler``
    overrides the method's (untrained weights: Euler-5, as :func:`bench`)."""
    threads = threads or torch.get_num_threads()
    ck = load_checkpoint(checkpoint) if checkpoint is not None else None
    name = method or (DEFAULT_METHOD[ck.method] if ck is not None else "flow-adaptive")
    if precision == "auto":
        width = (ck or load_checkpoint(method_spec(name).checkpoint)).run.model.encoder.d_model
        precision = auto_precision(width, device)
    with tempfile.TemporaryDirectory(prefix="flowplan-bench-") as tmp:
        planners = []
        for label, be, online in modes:
            kw = {"onnx": OnnxOptions(Path(tmp) / "onnx")} if be == "onnx" else {"device": device}
            kw["precision"] = precision if online and be != "onnx" else "fp32"
            if sampler is not None:
                kw["sampler"] = sampler
            p = build_planner(name, ck, backend=be, threads=threads, **kw)
            planners.append((label, be, OnlinePlanner(p) if online else p))
        labels = [m[0] for m in modes]
        times = {label: {s: [] for s in TICK_STAGES} for label in labels}
        quality = {label: {"ade": [], "agents_ade": [], "dev": [], "jerk": [], "nfe": []} for label in labels}
        features = planners[0][2].features
        used = 0
        for sc in scenes:
            try:
                sim = ReplaySim(sc, ticks=ticks)
            except NotDrivable:
                continue
            used += 1
            for k in range(sim.ticks):
                obs = sim.world.observe(sim.t)
                goal = sim.goal(obs)
                truth = sim.expert_xy[sim.t + 1: sim.t + 1 + FUTURE]
                tv = sim.expert_valid[sim.t + 1: sim.t + 1 + FUTURE]
                # the logged futures of the planner's agent slots (the same selection, on the full log)
                logged = sample_of(replace(sim.scenario, current_time_index=sim.t), features, goal=goal)
                av = logged.agents_future_valid & logged.agents_valid[:, None]
                first = None
                for label, _, planner in planners:
                    plan = planner.plan(obs, goal=goal, num_samples=samples, seed=k)
                    if k >= warmup:
                        for st in TICK_STAGES:
                            times[label][st].append(plan.timings_ms[st])
                        xy = np.asarray(plan.ego_plan_world, np.float64)
                        n = min(len(truth), len(xy))
                        if tv[:n].any():
                            quality[label]["ade"].append(float(np.linalg.norm(xy[:n] - truth[:n], axis=1)[tv[:n]].mean()))
                        if av.any():
                            err = plan.agents_pred_ego[plan.selected, :, :, :2] - logged.agents_future[..., :2]
                            quality[label]["agents_ade"].append(float(np.linalg.norm(err, axis=-1)[av].mean()))
                        first = xy if first is None else first
                        quality[label]["dev"].append(float(np.abs(xy - first).max()))
                        quality[label]["nfe"].append(float(np.asarray(plan.nfe)[plan.selected]))
                        path = np.vstack([obs.tracks.xyz[obs.sdc_index, obs.current_time_index, :2], xy])
                        quality[label]["jerk"].append(comfort(path).median_jerk)
                    if progress:
                        progress()
                sim.advance(None)
            sim.close()
        if not used:
            raise FlowplanError("none of the scenes can be replayed (no valid vehicle SDC with lanes)")
        rows = []
        for label, be, *_ in modes:
            rows.append({"mode": label, "backend": be, "samples": samples,
                         **{st: _stats(v) for st, v in times[label].items() if v},
                         **{q: float(np.mean(v)) if v else float("nan") for q, v in quality[label].items()}})
    base = rows[0]["total"]["median"]
    for r in rows:
        r["speedup"] = base / r["total"]["median"]
    return {"method": name, "checkpoint": str(ck.source) if ck is not None else "shipped", "scenes": used,
            "ticks": ticks, "warmup": warmup, "samples": samples, "threads": threads, "device": device,
            "precision": precision, "rows": rows, "machine": cpu_info()}


def format_online(result: dict) -> str:
    """Markdown table of :func:`bench_online`."""
    lines = [f"{result['method']} ({result['checkpoint']}), online ticks on {result['scenes']} replayed scene(s) x "
             f"{result['ticks']} ticks ({result['warmup']} warm-up ticks each excluded), K = {result['samples']}, "
             f"{result['threads']} threads, {result['device']}"
             f"{'' if result.get('precision', 'fp32') == 'fp32' else ', online modes ' + result['precision']}; ms",
             "",
             "| mode | features p50 | encode p50 | sample p50 | QP p50 | total p50 | p90 | p99 | speed-up (p50) | "
             "mean NFE | ego ADE to log (m) | agents ADE to log (m) | max dev. from the first row (m) | "
             "median jerk (m/s^3) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in result["rows"]:
        med = {s: r[s]["median"] for s in ("features", "encode", "sample", "qp", "total")}
        lines.append(f"| {r['mode']} | {med['features']:.2f} | {med['encode']:.2f} | {med['sample']:.2f} | "
                     f"{med['qp']:.2f} | {med['total']:.1f} | {r['total']['p90']:.1f} | {r['total']['p99']:.1f} | "
                     f"{r['speedup']:.2f}x | {r.get('nfe', float('nan')):.2f} | {r['ade']:.3f} | "
                     f"{r.get('agents_ade', float('nan')):.3f} | {r['dev']:.2e} | {r['jerk']:.2f} |")
    return "\n".join(lines)
