"""``flowplan generate``: SUMO scenes written as WOMD Scenario TFRecord shards.

The work is split into *jobs*: one network variant + one seeded demand + one
simulation, cut into up to ``quota`` scenarios, written to its own shard
``scenarios-JJJJ.tfrecord`` (atomically). Jobs run in ``workers`` processes;
results are assembled in job order, so the output is byte-identical for the
same arguments and seed whatever the scheduling. A job whose SUMO run fails
(a network that cannot be built, gridlock) is retried once with another seed
and lighter demand, then skipped and reported.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import shutil
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from flowplan.core.cluster import RayConfig, run_units
from flowplan.core.constants import DT
from flowplan.data.sumo.network import KINDS, NetworkSpec, SumoError, build, extract_map
from flowplan.data.sumo.scenes import WINDOW, SceneConfig, build_scenario, choose_egos, window
from flowplan.data.sumo.simulate import DemandSpec, make_demand, simulate
from flowplan.data.womd.tfrecord import TFRecordWriter
from flowplan.data.womd.writer import encode_scenario
from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress as progress_bar
from flowplan.core.io import cache_dir, write_atomic

WARMUP_S = 60.0
#: the order jobs start in: heaviest networks first, so the last jobs to finish are short ones
_COST = {"town": 0, "random": 1, "spider": 2, "grid": 3}


def default_cache() -> Path:
    """Where built SUMO networks are kept between runs."""
    return cache_dir() / "sumo-networks"


@dataclass(frozen=True)
class GenerateConfig:
    out: Path
    scenarios: int
    networks: tuple[str, ...] = ("grid", "spider", "random", "town")
    seed: int = 0
    workers: int = 1
    cache_dir: Path = field(default_factory=default_cache)
    quota: int = 250  # scenarios per job at most
    scene: SceneConfig = SceneConfig()
    ray: RayConfig | None = None  # every job a task on this Ray cluster (flowplan.core.cluster)


@dataclass(frozen=True)
class Job:
    index: int
    kind: str
    variant: int
    sim_seed: int
    quota: int
    density: float


def plan_jobs(cfg: GenerateConfig) -> list[Job]:
    """Deterministic job list: networks round-robin, quotas summing to ``scenarios``."""
    for k in cfg.networks:
        if k not in KINDS:
            raise FlowplanError(f"unknown network kind {k!r}; choose from {', '.join(KINDS)}")
    if cfg.scenarios < 1:
        raise FlowplanError("--scenarios must be >= 1")
    n_jobs = max(math.ceil(cfg.scenarios / cfg.quota), min(len(cfg.networks), cfg.scenarios))
    rng = np.random.default_rng([cfg.seed, 7])
    base, extra = divmod(cfg.scenarios, n_jobs)
    jobs = []
    for j in range(n_jobs):
        kind = cfg.networks[j % len(cfg.networks)]
        jobs.append(Job(index=j, kind=kind, variant=int(cfg.seed * 1000 + j // len(cfg.networks)) % 7,
                        sim_seed=int(rng.integers(1, 2**31 - 1)), quota=base + (j < extra),
                        density=float(rng.uniform(130, 230))))
    return jobs


def run_job(job: Job, cfg: GenerateConfig) -> dict:
    """Simulate one job and write its shard; returns its manifest part and stats."""
    shard = Path(cfg.out) / f"scenarios-{job.index:04d}.tfrecord"
    last_error = None
    for attempt in range(2):
        seed = job.sim_seed + 1000 * attempt
        density = job.density * (0.65 ** attempt)
        try:
            result = _run_job_once(job, cfg, shard, seed, density, length=1.0)
            if len(result["entries"]) < job.quota:  # too few eligible egos: simulate longer
                result = _run_job_once(job, cfg, shard, seed, density, length=3.0)
            return result
        except SumoError as e:
            last_error = str(e)
    return {"job": job.index, "kind": job.kind, "error": last_error, "entries": [], "teleports": 0}


def _run_job_once(job: Job, cfg: GenerateConfig, shard: Path, seed: int, density: float, length: float) -> dict:
    spec = NetworkSpec.variant(job.kind, job.variant)
    net = build(spec, cfg.cache_dir)
    netmap = extract_map(net)
    sc = cfg.scene
    n_windows = math.ceil(length * job.quota / max(sc.egos_per_window * 0.5, 1)) + 2
    end_s = WARMUP_S + (n_windows * sc.window_stride + WINDOW) * DT + 1
    rng = np.random.default_rng([seed, job.index])
    offset = np.array([rng.uniform(-8000, 8000), rng.uniform(-8000, 8000), 0.0]).round(1)
    work = Path(tempfile.mkdtemp(prefix=f"flowplan-job{job.index}-"))
    try:
        files = make_demand(net, work, DemandSpec(seed=seed % 100000, density=density, end_s=end_s), netmap)
        log = simulate(net, files, netmap, seed=seed % 100000, end_s=end_s)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    entries = []
    stats: dict = {}
    stationary_budget = sc.max_stationary_share * job.quota
    with TFRecordWriter(shard) as writer:
        t0 = int(round(WARMUP_S / DT))
        while t0 + WINDOW <= log.num_steps and len(entries) < job.quota:
            w = window(log, t0)
            for ego in choose_egos(log, w, sc, rng, stationary_budget, stats):
                if len(entries) == job.quota:
                    break
                sid = f"{job.kind}-{job.index:04d}-{t0:05d}-{int(w.actors[ego]):05d}"
                scenario, entry = build_scenario(log, netmap, w, ego, sc, scenario_id=sid, offset=offset)
                scenario.validate()
                writer.write(encode_scenario(scenario))
                stationary_budget -= entry["stationary"]
                entry.update(network=spec.key(), kind=job.kind, shard=shard.name, record=len(entries))
                entries.append(entry)
            t0 += sc.window_stride
    return {"job": job.index, "kind": job.kind, "network": spec.key(), "entries": entries,
            "teleports": log.teleports, "error": None, "sim_s": end_s, "eligible": stats.get("eligible", 0),
            "eligible_stationary": stats.get("eligible_stationary", 0)}


def _worker(args):
    job, cfg = args
    t = time.perf_counter()
    result = run_job(job, cfg)
    result["wall_s"] = time.perf_counter() - t
    return result


def _ray_job(job: Job, cfg: GenerateConfig) -> tuple[dict, bytes | None]:
    """A Ray task: one job into a scratch folder; its result and its shard's bytes (None: the job
    wrote no shard)."""
    with tempfile.TemporaryDirectory(prefix="flowplan-generate-") as tmp:
        result = _worker((job, replace(cfg, out=Path(tmp), ray=None)))
        shard = Path(tmp) / f"scenarios-{job.index:04d}.tfrecord"
        return result, shard.read_bytes() if shard.exists() else None


def generate(cfg: GenerateConfig, progress: bool = True) -> dict:
    """Run all jobs, write shards + ``manifest.json`` into ``cfg.out``; returns the summary."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = plan_jobs(cfg)
    for stale in out.glob("scenarios-*.tfrecord"):
        if int(stale.stem.split("-")[1]) >= len(jobs):
            stale.unlink()  # from an earlier, larger run into the same folder
    results = []
    bar = progress_bar(cfg.scenarios, "generate", "scen", disable=not progress)
    if cfg.ray is not None:
        ordered = sorted(jobs, key=lambda j: (_COST.get(j.kind, 9), j.index))
        for (job, _), (r, shard) in run_units(_ray_job, [(j, cfg) for j in ordered], cfg.ray, bar=bar,
                                               weight=lambda u: u[0].quota):
            if shard is not None:  # the driver writes what a local worker would have written
                write_atomic(out / f"scenarios-{job.index:04d}.tfrecord", shard)
            results.append(r)
    elif cfg.workers <= 1:
        for job in jobs:
            results.append(_worker((job, cfg)))
            bar.update(len(results[-1]["entries"]))
    else:
        ctx = mp.get_context("spawn")  # libsumo holds one simulation per process
        ordered = sorted(jobs, key=lambda j: (_COST.get(j.kind, 9), j.index))
        with ctx.Pool(min(cfg.workers, len(jobs)), maxtasksperchild=1) as pool:
            for r in pool.imap_unordered(_worker, [(j, cfg) for j in ordered]):
                results.append(r)
                bar.update(len(r["entries"]))
    bar.close()
    results.sort(key=lambda r: r["job"])
    entries = [e for r in results for e in r["entries"]]
    summary = summarize(entries)
    summary["teleports"] = int(sum(r["teleports"] for r in results))
    eligible = sum(r.get("eligible", 0) for r in results)
    summary["eligible_stationary_share"] = round(sum(r.get("eligible_stationary", 0) for r in results)
                                                 / max(eligible, 1), 4)
    summary["failed_jobs"] = [f"job {r['job']} ({r['kind']}): {r['error']}" for r in results if r["error"]]
    manifest = {
        "format": "flowplan-sumo-manifest/1",
        "config": {"scenarios": cfg.scenarios, "networks": list(cfg.networks), "seed": cfg.seed,
                   "scene": asdict(cfg.scene)},
        "jobs": [{k: r.get(k) for k in ("job", "kind", "network", "error")} | {"scenarios": len(r["entries"])}
                 for r in results],
        "summary": summary,
        "scenarios": entries,
    }
    write_atomic(out / "manifest.json", json.dumps(manifest, indent=1, sort_keys=True))
    summary["wall_s_per_job"] = [round(r["wall_s"], 2) for r in results]
    return summary


def summarize(entries: list[dict]) -> dict:
    n = len(entries)
    tags = Counter(t for e in entries for t in e["tags"])
    return {
        "scenarios": n,
        "tags": dict(sorted(tags.items(), key=lambda kv: -kv[1])),
        "stationary_share": round(sum(e["stationary"] for e in entries) / max(n, 1), 4),
        "interactive_share": round(sum(e["interactive"] for e in entries) / max(n, 1), 4),
        "by_kind": dict(Counter(e["kind"] for e in entries)),
    }
