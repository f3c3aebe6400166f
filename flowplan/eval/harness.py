"""``flowplan evaluate``: every method on the same scenes, the paper's tables.

Methods are the registry's (:data:`flowplan.core.methods.METHODS`, named as in the
paper). Methods of one family share its checkpoint (the four flow variants one
flow checkpoint, DDPM-10/20 and DDIM one diffusion checkpoint); each family uses
its shipped model unless told otherwise, and a method whose checkpoint is
missing is reported as missing, never dropped. Results are written per method as soon as it finishes
(``methods/<name>.json``, atomically), so a rerun resumes with the next method;
``metrics.json``, ``metrics.csv`` and ``tables.md`` are rebuilt from them.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowplan.checkpoint import load_checkpoint, resolve, shipped
from flowplan.core.cluster import RayConfig, connect, run_units, worker_cached
from flowplan.core.methods import REFERENCE, SAMPLE_METHODS
from flowplan.core.errors import FlowplanError
from flowplan.core.geometry import heading_along
from flowplan.core.io import content_digest, write_atomic
from flowplan.data.dataset import SPLITS, CacheDataset
from flowplan.data.features import AgentChannel, Sample, SkipCounter, State, make_sample
from flowplan.data.sources import iter_scenario_records
from flowplan.eval.metrics import collision, min_ade_fde, miss, plan_quality
from flowplan.planner import METHODS, build_planner, method as method_spec

ALL_METHODS = SAMPLE_METHODS  # idm needs a scene's map, log a simulator: they drive in flowplan drive
#: per-scene metrics, in table order
SCENE_METRICS = ("minade_1", "minfde_1", "minade_k", "minfde_k", "angle_change", "path_length", "curvature",
                 "collision", "collision_box", "goal_error", "acc_violation", "omega_violation", "miss_3s", "miss_5s",
                 "miss_8s", "time_ms", "nfe")
FORMAT = "flowplan-eval/1"
#: bumped when planning changes what the same checkpoint and seed produce (2: the first sample
#: starts at the noise's mode; the comfort QP; 3: the QP's clearance rows), so earlier saved results are not reused
PLANNING_VERSION = 3


@dataclass(frozen=True)
class Scene:
    """One evaluated sample and its split."""

    sample: Sample
    interactive: bool
    source: str


def family(method: str) -> str:
    """The checkpoint family of a method: flow, diffusion (ddpm-10/20, ddim), consistency, transformer."""
    return method_spec(method).family


def default_checkpoints() -> dict[str, str]:
    """family -> the shipped checkpoint its methods use (the families whose model ships)."""
    have = shipped()
    out = {}
    for m in METHODS.values():
        if m.checkpoint in have:
            out.setdefault(m.family, str(have[m.checkpoint]))
    return out


def load_scenes(paths, features, *, max_scenes: int | None = None, skip_bad: bool = False,
                summary: dict | None = None) -> list[Scene]:
    """Samples from caches (directories with meta.json) or scene files, WOMD or ScenarioNet (the SDC
    of each scenario; unplannable ones are counted in ``summary['skipped']`` by reason)."""
    scenes: list[Scene] = []
    skips = SkipCounter()
    files = []
    for p in paths:
        p = Path(p)
        if p.is_dir() and (p / "meta.json").exists():
            ds = CacheDataset(p)
            for i in range(len(ds)):
                sample = ds.sample(i)
                scenes.append(Scene(sample, sample.interactive, f"{p}:{i}"))
                if max_scenes and len(scenes) >= max_scenes:
                    return scenes
        else:
            files.append(p)
    if files:
        for rec in iter_scenario_records(files, skip_bad=skip_bad):
            sample = make_sample(rec.scenario, rec.scenario.sdc_index, features, skips)
            if sample is None:
                continue
            scenes.append(Scene(sample, sample.interactive, f"{rec.path}:{rec.index}"))
            if max_scenes and len(scenes) >= max_scenes:
                break
    if summary is not None:
        summary["skipped"] = dict(skips.counts)
    return scenes


def _others(sample: Sample):
    """Recorded futures of the context agents other than the ego: centres (A, Tf, 2),
    valid (A, Tf), size (A, 2), heading (A, Tf)."""
    fut = sample.ctx_future[1:].astype(np.float64)
    valid = sample.ctx_future_valid[1:] & sample.ctx_valid[1:, None]
    now = sample.ctx_history[1:, -1]
    size = now[:, [AgentChannel.LENGTH, AgentChannel.WIDTH]].astype(np.float64)
    h_now = np.arctan2(now[:, AgentChannel.SIN_H], now[:, AgentChannel.COS_H])
    heading = heading_along(fut[..., [State.VX, State.VY]], h_now[:, None])
    return fut[..., :2], valid, size, heading


def scene_metrics(plan, sample: Sample) -> dict[str, float]:
    """The per-scene metrics of one :class:`~flowplan.planner.Plan` against its sample."""
    truth = sample.ego_future[:, :2].astype(np.float64)
    valid = sample.ego_future_valid.astype(bool)
    samples = plan.ego_samples_ego
    ade1, fde1 = min_ade_fde(samples[:1], truth, valid)
    adek, fdek = min_ade_fde(samples, truth, valid)
    out = {"minade_1": ade1, "minfde_1": fde1, "minade_k": adek, "minfde_k": fdek}
    out.update(plan_quality(plan.ego_plan_ego, sample.goal))
    centres, ovalid, size, heading = _others(sample)
    col = collision(plan.ego_plan_ego, centres, ovalid, others_size=size, others_heading=heading,
                    ego_size=tuple(sample.ctx_history[0, -1, [AgentChannel.LENGTH, AgentChannel.WIDTH]]))
    out["collision"] = 100.0 * col.centre
    out["collision_box"] = 100.0 * col.box
    out["collision_step"] = col.first_step
    th = np.arctan2(sample.ego_future[:, State.VY], sample.ego_future[:, State.VX])
    sp = np.hypot(sample.ego_future[:, State.VX], sample.ego_future[:, State.VY])
    for s in (3, 5, 8):
        out[f"miss_{s}s"] = 100.0 * miss(samples, truth, th, sp, s, valid)
    out["time_ms"] = float(plan.timings_ms["total"])
    out["nfe"] = float(np.mean(plan.nfe))
    return out


def fingerprint(scenes: list[Scene], k: int, seed: int, checkpoint: str | None) -> str:
    """What a method's saved result depends on: K, seed, the checkpoint's path *and content*, the scenes."""
    h = hashlib.sha256()
    digest = content_digest(checkpoint) if checkpoint and Path(checkpoint).exists() else ""
    h.update(f"{PLANNING_VERSION}:{k}:{seed}:{checkpoint}:{digest}:{len(scenes)}".encode())
    for sc in scenes:
        h.update(sc.source.encode())
        h.update(np.ascontiguousarray(sc.sample.ego_future).tobytes())
    return h.hexdigest()[:16]


def _rows(planner, scenes: list[Scene], first: int, samples: int, seed: int, progress=None) -> list[dict]:
    """Per-scene metrics of ``scenes``, the i-th planned with seed ``seed + first + i``."""
    rows = []
    for i, sc in enumerate(scenes):
        plan = planner.plan(sc.sample, num_samples=samples, seed=seed + first + i)
        r = scene_metrics(plan, sc.sample)
        r.update(scene=sc.source, scenario_id=sc.sample.scenario_id, interactive=sc.interactive,
                 step_times=[np.round(t, 5).tolist() for t in plan.step_times])
        rows.append(r)
        if progress:
            progress()
    return rows


def _build(method: str, checkpoint, backend: str):
    return build_planner(method, checkpoint, backend=backend if family(method) == "flow" else "torch")


def evaluate_method(method: str, checkpoint, scenes: list[Scene], *, samples: int, seed: int,
                    progress=None, backend: str = "torch") -> list[dict]:
    return _rows(_build(method, checkpoint, backend), scenes, 0, samples, seed, progress)


def _ray_chunk(method: str, checkpoint, scenes: list[Scene], first: int, samples: int, seed: int,
               backend: str) -> list[dict]:
    """A Ray task: :func:`_rows` of one chunk of scenes."""
    planner = worker_cached((method, checkpoint, backend), lambda: _build(method, checkpoint, backend))
    return _rows(planner, scenes, first, samples, seed)


class _Ticks:
    """A progress callback (one call per scene) as the bar :func:`run_units` advances."""

    def __init__(self, tick):
        self.tick, self.disable = tick, tick is None

    def update(self, n: int = 1) -> None:
        for _ in range(n if self.tick else 0):
            self.tick()

    def set_postfix(self, **kw) -> None:
        pass


def evaluate_on_ray(method: str, checkpoint, scenes: list[Scene], ray: RayConfig, *, samples: int, seed: int,
                    progress=None, backend: str = "torch", chunk: int | None = None) -> list[dict]:
    """:func:`evaluate_method` with chunks of ``chunk`` scenes as Ray tasks (default: four chunks
    per CPU of the cluster, 16 scenes at most): the same rows (each scene keeps its seed), but for
    the timings."""
    cpus = int(connect(ray).cluster_resources().get("CPU", 1))
    chunk = chunk or max(1, min(16, -(-len(scenes) // (4 * cpus))))
    units = [(method, checkpoint, scenes[i:i + chunk], i, samples, seed, backend) for i in range(0, len(scenes), chunk)]
    parts = {u[3]: rows for u, rows in run_units(_ray_chunk, units, ray, bar=_Ticks(progress),
                                                 weight=lambda u: len(u[2]))}
    return [r for first in sorted(parts) for r in parts[first]]


def summarise(rows: list[dict]) -> dict[str, dict[str, dict[str, float]]]:
    """{split: {metric: {mean, std, n}}} (NaN entries ignored)."""
    out = {}
    for split in SPLITS:
        sel = [r for r in rows if split == "all" or (r["interactive"] == (split == "interactive"))]
        d = {"scenes": {"mean": float(len(sel)), "std": 0.0, "n": len(sel)}}
        for m in SCENE_METRICS:
            v = np.array([r[m] for r in sel], np.float64)
            v = v[np.isfinite(v)]
            d[m] = {"mean": float(v.mean()) if len(v) else float("nan"),
                    "std": float(v.std()) if len(v) else float("nan"), "n": int(len(v))}
        out[split] = d
    return out


def collision_curve(rows: list[dict], horizon: int = 80) -> list[float]:
    """Cumulative % of scenes whose first centre collision happened at or before each step."""
    first = np.array([r["collision_step"] for r in rows])
    n = max(len(first), 1)
    return [float(100.0 * np.sum((first >= 0) & (first <= k)) / n) for k in range(horizon)]


def evaluate(data, methods, out, *, checkpoints: dict[str, str], samples: int = 6, seed: int = 0,
             max_scenes: int | None = None, skip_bad: bool = False, force: bool = False, progress=None,
             backend: str = "torch", ray: RayConfig | None = None) -> dict:
    """Run ``methods`` on ``data``; write DIR/methods/*.json, metrics.json, metrics.csv, tables.md.
    ``checkpoints``: family -> checkpoint (path or shipped name; :func:`default_checkpoints` gives
    the shipped ones); a method whose family has none is reported as missing. The sample layout
    is the flow checkpoint's (else the first method's); a checkpoint trained on another layout
    is reported as missing, with the reason. ``backend``: the flow methods' inference backend
    (torch, torch-graph, onnx; the plans agree to ~1e-6 m, only the timings change). ``ray``: each
    method's scenes in chunks on that Ray cluster (:func:`evaluate_on_ray`)."""
    out = Path(out)
    driving = [m for m in methods if m in METHODS and m not in ALL_METHODS]
    if driving:
        raise FlowplanError(f"{', '.join(driving)}: plan(s) from a scene's map or a simulator, not a prepared "
                            f"sample; they are evaluated in closed loop (flowplan drive)")
    unknown = [m for m in methods if m not in ALL_METHODS]
    if unknown:
        raise FlowplanError(f"unknown method(s) {', '.join(unknown)}: choose from {', '.join(ALL_METHODS)}")
    learned = [m for m in methods if family(m) != REFERENCE]
    layout_family = "flow" if "flow" in checkpoints else (family(learned[0]) if learned else "flow")
    layout_ck = checkpoints.get(layout_family)
    if layout_ck is None:
        raise FlowplanError(f"no {layout_family} checkpoint given (it fixes the sample layout)")
    features = load_checkpoint(layout_ck).features
    info: dict = {}
    scenes = load_scenes(data, features, max_scenes=max_scenes, skip_bad=skip_bad, summary=info)
    if not scenes:
        raise FlowplanError(f"no plannable scenes in {', '.join(map(str, data))} (skipped: {info.get('skipped')})")
    results: dict[str, dict] = {}
    for method in methods:
        # a reference planner needs no checkpoint; the layout checkpoint fixes its sample layout
        ck = layout_ck if family(method) == REFERENCE else checkpoints.get(family(method))
        path = out / "methods" / f"{method}.json"
        try:
            ck = None if ck is None else str(resolve(ck))
            why = f"no {family(method)} checkpoint given (--checkpoints {family(method)}=PATH)"
        except FlowplanError as e:
            ck, why = None, str(e)
        if ck is None:
            results[method] = {"method": method, "status": "missing", "reason": why}
            write_atomic(path, json.dumps(results[method]))
            continue
        if load_checkpoint(ck).features != features:
            results[method] = {"method": method, "status": "missing",
                               "reason": f"{ck} was trained on another sample layout than the scenes' ({features})"}
            write_atomic(path, json.dumps(results[method]))
            continue
        fp = fingerprint(scenes, samples, seed, str(ck))
        if path.exists() and not force:
            prev = json.loads(path.read_text())
            if prev.get("status") == "done" and prev.get("fingerprint") == fp:
                results[method] = prev
                if progress:
                    progress(method, None, skipped=True)
                continue
        tick = progress(method, len(scenes)) if progress else None
        if ray is None:
            rows = evaluate_method(method, ck, scenes, samples=samples, seed=seed, progress=tick, backend=backend)
        else:
            rows = evaluate_on_ray(method, ck, scenes, ray, samples=samples, seed=seed, progress=tick, backend=backend)
        results[method] = {"method": method, "status": "done", "fingerprint": fp, "checkpoint": str(ck),
                           "samples": samples, "summary": summarise(rows), "collision_curve": collision_curve(rows),
                           "scenes": rows}
        write_atomic(path, json.dumps(results[method]))
    report = {"format": FORMAT, "data": [str(d) for d in data], "scenes": len(scenes),
              "interactive": sum(s.interactive for s in scenes), "skipped": info.get("skipped", {}),
              "samples": samples, "seed": seed,
              "methods": {m: {k: v for k, v in r.items() if k != "scenes"} for m, r in results.items()}}
    write_atomic(out / "metrics.json", json.dumps(report, indent=1))
    write_atomic(out / "metrics.csv", metrics_csv(report))
    write_atomic(out / "tables.md", tables_markdown(report))
    return report


def metrics_csv(report: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["method", "status", "split", "scenes"] + [f"{m}_{s}" for m in SCENE_METRICS for s in ("mean", "std")])
    for name, r in report["methods"].items():
        if r["status"] != "done":
            w.writerow([name, r["status"], "", ""])
            continue
        for split in SPLITS:
            d = r["summary"][split]
            w.writerow([name, "done", split, d["scenes"]["n"]] +
                       [f"{d[m][s]:.6g}" for m in SCENE_METRICS for s in ("mean", "std")])
    return buf.getvalue()


def _fmt(d: dict, m: str, std: bool = False, digits: int = 2) -> str:
    v = d[m]
    if not np.isfinite(v["mean"]):
        return "-"
    return f"{v['mean']:.{digits}f} ± {v['std']:.{digits}f}" if std else f"{v['mean']:.{digits}f}"


def tables_markdown(report: dict) -> str:
    """The paper's Tables I-V for the interactive and non-interactive splits."""
    k = report["samples"]
    methods = report["methods"]
    done = {m: r for m, r in methods.items() if r["status"] == "done"}
    lines = [f"# Evaluation: {report['scenes']} scenes ({report['interactive']} interactive), K = {k}",
             "", f"Data: {', '.join(report['data'])}. Units: m, rad, m/s^2, rad/s, ms; collision and miss in %.",
             ""]
    missing = [f"- {m}: {r['reason']}" for m, r in methods.items() if r["status"] != "done"]
    if missing:
        lines += ["Methods not evaluated:", *missing, ""]
    titles = {"interactive": "Interactive", "non_interactive": "Non-Interactive"}
    for n, split in enumerate(("interactive", "non_interactive"), start=1):
        lines += [f"## Table {'I' * n}: trajectory accuracy, {titles[split]} split", "",
                  f"| method | scenes | minADE (K=1) | minFDE (K=1) | minADE (K={k}) | minFDE (K={k}) |",
                  "| --- | --- | --- | --- | --- | --- |"]
        for m, r in done.items():
            d = r["summary"][split]
            lines.append(f"| {m} | {d['scenes']['n']} | {_fmt(d, 'minade_1')} | {_fmt(d, 'minfde_1')} | "
                         f"{_fmt(d, 'minade_k')} | {_fmt(d, 'minfde_k')} |")
        lines.append("")
    for n, split in zip(("III", "IV"), ("interactive", "non_interactive")):
        lines += [f"## Table {n}: trajectory quality and constraint violations, {titles[split]} split", "",
                  "| method | angle change | path length | curvature | collision % | box overlap % | goal error | "
                  "acc. violation | ω violation | miss 3/5/8 s % |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for m, r in done.items():
            d = r["summary"][split]
            miss_s = "/".join(_fmt(d, f"miss_{s}s", digits=1) for s in (3, 5, 8))
            lines.append(f"| {m} | {_fmt(d, 'angle_change', digits=3)} | {_fmt(d, 'path_length')} | "
                         f"{_fmt(d, 'curvature', digits=3)} | {_fmt(d, 'collision', digits=1)} | "
                         f"{_fmt(d, 'collision_box', digits=1)} | {_fmt(d, 'goal_error')} | "
                         f"{_fmt(d, 'acc_violation')} | {_fmt(d, 'omega_violation', digits=3)} | {miss_s} |")
        lines.append("")
    lines += ["## Table V: inference time and NFE (all scenes, batch 1 scene, K samples)", "",
              "| method | time (ms) | NFE |", "| --- | --- | --- |"]
    for m, r in done.items():
        d = r["summary"]["all"]
        lines.append(f"| {m} | {_fmt(d, 'time_ms', std=True, digits=1)} | {_fmt(d, 'nfe', std=True, digits=2)} |")
    return "\n".join(lines) + "\n"
