"""``flowplan preprocess``: scenarios -> a sharded, memory-mappable sample cache.

Work is split into *units* of up to ``records_per_unit`` consecutive records
of one input file. Each unit becomes one cache shard, a directory of ``.npy``
files (one per :class:`~flowplan.data.features.Sample` array, stacked over
the unit's samples) plus ``index.json``; it is written under a temporary name
and renamed when complete, so a killed run leaves no half shard and a rerun
skips every finished unit. ``--shard i/n`` takes every n-th unit, so many
machines can split one dataset and their shard folders merge by copying.

Layout::

    CACHE/meta.json            feature config, ego mode, format version
    CACHE/shards/<unit>/       *.npy + index.json (scenario ids, skip counts)
    CACHE/stats.json           normalisation statistics (flowplan.data.normalize)
    CACHE/summary.json         samples written and skipped by reason

Why ``.npy`` directories: ``np.load(mmap_mode="r")`` maps them with no copy
and no extra dependency; ``benchmarks/bench_preprocess.py`` compares random
sample reads against compressed and uncompressed ``.npz``.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import shutil
import socket
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from flowplan.core.cluster import ClusterStats, RayConfig, run_units
from flowplan.core.io import write_atomic
from flowplan.core.progress import progress as progress_bar
from flowplan.data.features import CACHE_FORMAT, FeatureConfig, Sample, SkipCounter, make_samples, sample_spec
from flowplan.data.scenarionet.decode import WindowConfig
from flowplan.data.sources import ReadSummary, Source, expand_sources, iter_source
from flowplan.core.errors import FlowplanError, RecordError
from flowplan.data.normalize import fit_normalizer

FORMAT = CACHE_FORMAT


@dataclass(frozen=True)
class Unit:
    """Records ``[start, stop)`` of one source: TFRecord records, or the
    ``files`` (ScenarioNet pickles) of a folder."""

    path: str
    start: int
    stop: int
    format: str = "womd"
    files: tuple[str, ...] = ()

    def source(self) -> Source:
        return Source(Path(self.path), self.format, tuple(Path(f) for f in self.files))

    @property
    def name(self) -> str:
        digest = hashlib.sha1(self.path.encode()).hexdigest()[:8]
        return f"{Path(self.path).name}-{digest}-{self.start:06d}"


def _absolute(u: Unit) -> Unit:
    return replace(u, path=str(Path(u.path).absolute()), files=tuple(str(Path(f).absolute()) for f in u.files))


def plan_units(paths, records_per_unit: int = 64, shard: tuple[int, int] = (0, 1)) -> list[Unit]:
    """Deterministic units of the inputs; ``shard=(i, n)`` keeps every n-th from i."""
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise FlowplanError(f"--shard {i}/{n}: need 0 <= i < n")
    units = []
    for src in expand_sources(paths):
        total = src.count()
        files = tuple(str(f) for f in src.files)
        units += [Unit(str(src.path), s, min(s + records_per_unit, total), src.format, files)
                  for s in range(0, total, records_per_unit)]
    return units[i::n]


def _compute_unit(unit: Unit, cfg: FeatureConfig, ego_mode: str, skip_bad: bool,
                  window: WindowConfig = WindowConfig()) -> dict:
    """One unit's shard as data: ``{"arrays": {file stem: array}, "index": index.json's dict}``,
    or ``{"fatal": message}`` for a bad record without ``skip_bad``."""
    skips = SkipCounter()
    samples: list[Sample] = []
    read = ReadSummary()
    try:
        for rec in iter_source(unit.source(), unit.start, unit.stop, skip_bad=skip_bad, summary=read, window=window):
            samples += make_samples(rec.scenario, cfg, ego_mode, skips)
    except RecordError as e:
        return {"fatal": str(e)}
    arrays = {}
    for name, (shape, dtype) in sample_spec(cfg).items():
        arr = np.stack([getattr(s, name) for s in samples]) if samples else np.zeros((0, *shape), dtype)
        assert arr.shape[1:] == shape and arr.dtype == dtype, (name, arr.shape, arr.dtype)
        arrays[name] = arr
    arrays["interactive"] = np.array([s.interactive for s in samples], bool)
    arrays["ego_track"] = np.array([s.ego_track for s in samples], np.int32)
    index = {"source": unit.path, "records": [unit.start, unit.stop], "samples": len(samples),
             "scenario_ids": [s.scenario_id for s in samples], "skipped": dict(skips.counts),
             "bad_records": dict(read.skipped), "errors": read.errors}
    return {"arrays": arrays, "index": index}


def _save_unit(out: Path, shard: dict) -> dict:
    """Write a :func:`_compute_unit` result as the shard directory ``out`` (a temporary name,
    renamed when complete); returns its index."""
    tmp = out.parent / f".{out.name}.tmp-{socket.gethostname()}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name, arr in shard["arrays"].items():
        np.save(tmp / f"{name}.npy", arr)
    (tmp / "index.json").write_text(json.dumps(shard["index"], indent=1, sort_keys=True))
    os.replace(tmp, out)
    return shard["index"]


def _run_unit(args) -> dict:
    unit, out, cfg, ego_mode, skip_bad, window = args
    shard = _compute_unit(unit, cfg, ego_mode, skip_bad, window)
    return shard if "fatal" in shard else _save_unit(out, shard)


def preprocess(paths, cache: Path, cfg: FeatureConfig = FeatureConfig(), *, ego_mode: str = "sdc",
               workers: int = 1, shard: tuple[int, int] = (0, 1), skip_bad: bool = False,
               records_per_unit: int = 64, progress: bool = True, window: WindowConfig = WindowConfig(),
               ray: RayConfig | None = None) -> dict:
    """Build (or resume) the cache; returns the summary (also written to summary.json).

    ``window`` cuts long ScenarioNet logs into scenes (it is part of the cache's settings).
    ``ray``: each unit a task on that Ray cluster (:mod:`flowplan.core.cluster`), its shard
    written here, by the same code as a local run's workers (the same bytes); the returned
    summary then also holds ``cluster`` (:meth:`ClusterStats.as_dict`)."""
    cache = Path(cache)
    if ego_mode not in ("sdc", "tracks_to_predict"):
        raise FlowplanError(f"--ego {ego_mode}: choose sdc or tracks_to_predict")
    meta = {"format": FORMAT, "features": asdict(cfg), "ego": ego_mode, "records_per_unit": records_per_unit,
            "window": asdict(window)}
    meta_path = cache / "meta.json"
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        old.setdefault("window", asdict(WindowConfig()))  # caches from before ScenarioNet support
        if old != meta:
            raise FlowplanError(f"{cache}: cache was built with other settings ({meta_path}); use a new --out")
    (cache / "shards").mkdir(parents=True, exist_ok=True)
    if not meta_path.exists():
        write_atomic(meta_path, json.dumps(meta, indent=1, sort_keys=True))
    _remove_stale_tmp(cache / "shards")
    units = plan_units(paths, records_per_unit, shard)
    todo = [u for u in units if not (cache / "shards" / u.name).exists()]
    if not todo and (cache / "summary.json").exists() and (cache / "stats.json").exists():
        done = json.loads((cache / "summary.json").read_text())
        present = sum(1 for d in (cache / "shards").iterdir() if not d.name.startswith("."))
        if done.get("shards") == present:  # finished and no shard added since (--shard runs elsewhere)
            if progress:
                print(f"preprocess: {cache} is complete ({present} shards); nothing to do", file=sys.stderr)
            return done
    bar = progress_bar(sum(u.stop - u.start for u in units), "preprocess", "scen", disable=not progress)
    bar.update(sum(u.stop - u.start for u in units) - sum(u.stop - u.start for u in todo))
    args = [(u, cache / "shards" / u.name, cfg, ego_mode, skip_bad, window) for u in todo]
    fatal, cluster = [], ClusterStats()
    if ray is not None:
        # a worker's working directory is not this one: it reads the inputs by absolute path
        named = {_absolute(u): u for u in todo}
        units_args = [(a, cfg, ego_mode, skip_bad, window) for a in named]
        for (a, *_), shard in run_units(_compute_unit, units_args, ray, bar=bar, stats=cluster,
                                        weight=lambda a: a[0].stop - a[0].start):
            u = named[a]
            if "fatal" in shard:
                fatal.append(shard["fatal"])
                break
            shard["index"]["source"] = u.path  # as a local run writes it
            _save_unit(cache / "shards" / u.name, shard)
    elif workers <= 1 or len(todo) <= 1:
        results = map(_run_unit, args)
        for u, r in zip(todo, results):
            bar.update(u.stop - u.start)
            if "fatal" in r:
                fatal.append(r["fatal"])
                break
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            for u, r in zip(todo, pool.imap(_run_unit, args)):
                bar.update(u.stop - u.start)
                if "fatal" in r:
                    fatal.append(r["fatal"])
                    pool.terminate()
                    break
    bar.close()
    if fatal:
        raise FlowplanError(fatal[0] + " (use --skip-bad to skip such records)")
    summary = summarize(cache)

    fit_normalizer(cache, tf=cfg.future).save(cache / "stats.json")
    # how the units ran on the cluster (returned, not written: the cache is a local run's)
    return summary if ray is None else {**summary, "cluster": cluster.as_dict()}


def _remove_stale_tmp(shards: Path) -> None:
    """Delete half-written shards left by killed runs of this host (pid no longer alive)."""
    host = socket.gethostname()
    for d in shards.glob(".*.tmp-*"):
        owner = d.name.rsplit(".tmp-", 1)[1]
        h, _, pid = owner.rpartition("-")
        if h == host and pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def summarize(cache: Path) -> dict:
    """Samples written and skipped by reason over every shard present."""
    written, skipped, bad, shards, interactive = 0, Counter(), Counter(), 0, 0
    for d in sorted((Path(cache) / "shards").iterdir()):
        if d.name.startswith("."):
            continue
        idx = json.loads((d / "index.json").read_text())
        shards += 1
        written += idx["samples"]
        skipped.update(idx["skipped"])
        bad.update(idx["bad_records"])
        interactive += int(np.load(d / "interactive.npy").sum())
    summary = {"shards": shards, "samples": written, "interactive_samples": interactive,
               "skipped_samples": dict(sorted(skipped.items())), "bad_records": dict(sorted(bad.items()))}
    write_atomic(Path(cache) / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
    return summary
