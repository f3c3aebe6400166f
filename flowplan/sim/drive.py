"""``flowplan drive``: many rollouts of many methods on one simulator, saved one file per
(scene, method) so a killed run resumes where it stopped; then the metrics of every rollout,
aggregated per method, as ``metrics.json`` and the ``closed_loop.md`` tables.

Layout of ``out``: ``rollouts/<group>/<scene>/<method>.npz`` (group: ``sumo``,
``replay-log`` or ``replay-idm``), ``metrics.json``, ``closed_loop.md``.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import tempfile
from collections import Counter
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import wait
from pathlib import Path

import numpy as np

from flowplan.core.cluster import ClusterStats, RayConfig, run_units, worker_cached
from flowplan.core.constants import FUTURE
from flowplan.core.errors import FlowplanError
from flowplan.core.io import write_atomic
from flowplan.core.methods import BACKENDS, METHODS
from flowplan.core.progress import progress as progress_bar
from flowplan.data.sumo.network import SumoError
from flowplan.data.sources import read_scenarios
from flowplan.planner.registry import build_planner
from flowplan.sim.metrics import aggregate, rollout_metrics
from flowplan.sim.replay import AGENT_MODES, GOAL_MODES, NotDrivable, ReplaySim
from flowplan.sim.rollout import Rollout, rollout
from flowplan.sim.sumo import SumoSession, catalogue

SIMS = ("sumo", "replay")


@dataclass(frozen=True)
class DriveConfig:
    """One ``flowplan drive`` run (see the CLI's help for each field)."""

    sim: str
    methods: tuple[str, ...]
    out: Path
    data: tuple[str, ...] = ()
    agents: str = "log"
    goal: str = "log"
    scenes: int | None = None
    seed: int = 0
    ticks: int = FUTURE
    replan_every: int = 1
    samples: int = 1
    checkpoints: dict = field(default_factory=dict)  # family -> checkpoint (default: the shipped models)
    kinds: tuple[str, ...] = ()
    skip_bad: bool = False
    workers: int = 1  # sumo: scenes driven in parallel (each in its own process)
    stride: int = 1  # replay: every stride-th scenario of the inputs (spread over shards)
    backend: str = "torch"  # of the flow methods: torch | torch-graph | onnx (the others run eager torch)
    ray: RayConfig | None = None  # every scene a task on this Ray cluster (flowplan.core.cluster)

    @property
    def group(self) -> str:
        return "sumo" if self.sim == "sumo" else f"replay-{self.agents}"

    def check(self) -> None:
        if self.sim not in SIMS:
            raise FlowplanError(f"--sim {self.sim!r}: one of {', '.join(SIMS)}")
        if self.agents not in AGENT_MODES:
            raise FlowplanError(f"--agents {self.agents!r}: one of {', '.join(AGENT_MODES)}")
        if self.goal not in GOAL_MODES:
            raise FlowplanError(f"--goal {self.goal!r}: one of {', '.join(GOAL_MODES)}")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise FlowplanError(f"--methods: unknown {', '.join(unknown) or '(none given)'}; choose from "
                                f"{', '.join(METHODS)}")
        if self.sim == "replay" and not self.data:
            raise FlowplanError("--sim replay needs --data (WOMD Scenario files, globs or directories)")
        if self.ticks < 1 or self.replan_every < 1 or self.samples < 1 or self.stride < 1 or self.workers < 1:
            raise FlowplanError("--ticks, --replan-every, --samples, --stride and --workers must be >= 1")
        if self.scenes is not None and self.scenes < 1:
            raise FlowplanError("--scenes must be >= 1")
        if self.backend not in BACKENDS:
            raise FlowplanError(f"--backend {self.backend!r}: one of {', '.join(BACKENDS)}")


class _Planners:
    """Each method's planner, built once."""

    def __init__(self, cfg: DriveConfig):
        self.cfg, self._built = cfg, {}

    def __getitem__(self, name: str):
        if name not in self._built:
            spec = METHODS[name]
            backend = self.cfg.backend if spec.family == "flow" else "torch"
            planner = self._built[name] = build_planner(name, self.cfg.checkpoints.get(spec.family), backend=backend)
            planner.warm_up(None, None, self.cfg.samples)  # e.g. torch-compile's compiles, before the first tick
        return self._built[name]


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def _drive_one(sim, planner, cfg: DriveConfig, path: Path, errors: Counter) -> Rollout | None:
    try:
        r = rollout(sim, planner, replan_every=cfg.replan_every, num_samples=cfg.samples, seed=cfg.seed)
    except FlowplanError as e:  # a planner that cannot plan a tick: counted, shown, never silent
        errors[f"{getattr(planner, 'name', '?')}: {e}"[:160]] += 1
        return None
    r.save(path)
    return r


def _replay_scenes(cfg: DriveConfig):
    """The scenarios a replay run drives: every ``stride``-th of the inputs, ``scenes`` of them."""
    n = 0
    for i, sc in enumerate(read_scenarios(list(cfg.data), skip_bad=cfg.skip_bad)):
        if cfg.scenes is not None and n >= cfg.scenes:
            return
        if i % cfg.stride == 0:
            n += 1
            yield sc


def _replay_scene(sc, cfg: DriveConfig, planners: _Planners, root: Path) -> dict:
    """Every method on one replayed scenario; returns its skip reason and errors."""
    errors: Counter = Counter()
    try:
        ReplaySim(sc, agents=cfg.agents, goal=cfg.goal, ticks=cfg.ticks)
    except NotDrivable as e:
        return {"skip": e.reason, "errors": {}}
    for m in cfg.methods:
        path = root / _safe(sc.scenario_id) / f"{m}.npz"
        if not Rollout.is_current(path):
            sim = ReplaySim(sc, agents=cfg.agents, goal=cfg.goal, ticks=cfg.ticks)
            _drive_one(sim, planners[m], cfg, path, errors)
    return {"skip": None, "errors": dict(errors)}


def _account(result: dict, cfg: DriveConfig, skips: Counter, errors: Counter, bar) -> None:
    if result["skip"]:
        skips[result["skip"]] += 1
    errors.update(result["errors"])
    bar.update(len(cfg.methods))


def _replay(cfg: DriveConfig, planners: _Planners, root: Path, skips: Counter, errors: Counter, bar) -> None:
    for sc in _replay_scenes(cfg):
        _account(_replay_scene(sc, cfg, planners, root), cfg, skips, errors, bar)


def _sumo_scene(scene, cfg: DriveConfig, planners: _Planners, root: Path) -> dict:
    """Every method on one catalogue scene (the expert first); returns its skip reason and errors."""
    folder = root / scene.name
    expert_path = folder / "log.npz"
    skip_file = folder / "skipped.json"
    errors: Counter = Counter()
    if skip_file.exists():
        return {"skip": json.loads(skip_file.read_text())["reason"], "errors": {}}
    if all(Rollout.is_current(folder / f"{m}.npz") for m in cfg.methods):
        return {"skip": None, "errors": {}}
    try:
        session = SumoSession(scene, ticks=cfg.ticks)
    except (NotDrivable, SumoError) as e:
        reason = e.reason if isinstance(e, NotDrivable) else "sumo_error"
        write_atomic(skip_file, json.dumps({"reason": reason, "detail": str(e)}))
        return {"skip": reason, "errors": {}}
    with session:
        if Rollout.is_current(expert_path):
            expert = Rollout.load(expert_path)
        else:  # the expert first: every method's progress is measured against it
            expert = rollout(session.sim(expert=True), planners["log"], seed=cfg.seed)
            expert.save(expert_path)
        session.set_expert(expert.ego_xy)
        for m in cfg.methods:
            if m != "log" and not Rollout.is_current(folder / f"{m}.npz"):
                try:
                    sim = session.sim()
                except SumoError as e:
                    errors[f"{scene.name}: {e}"[:160]] += 1
                    break
                _drive_one(sim, planners[m], cfg, folder / f"{m}.npz", errors)
    return {"skip": None, "errors": dict(errors)}


def _scene_worker(conn, cfg: DriveConfig, root: Path) -> None:
    """A child process: drive the scenes the parent sends until it sends None."""
    planners = _Planners(cfg)
    while True:
        scene = conn.recv()
        if scene is None:
            return
        conn.send(_sumo_scene(scene, cfg, planners, root))


def _sumo(cfg: DriveConfig, planners: _Planners, root: Path, skips: Counter, errors: Counter, bar) -> None:
    """Scenes run in ``cfg.workers`` child processes (spawned: libsumo holds one simulation per
    process). A child that dies (libsumo can segfault) costs only its current scene, counted as
    ``sumo_crashed`` (and retried by the next resume); a new child takes the next scene."""
    todo = list(catalogue(cfg.scenes or 10, cfg.seed, cfg.kinds or None))
    ctx = mp.get_context("spawn")
    running: dict = {}  # connection -> (process, scene)

    def launch(scene):
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_scene_worker, args=(child, cfg, root), daemon=True)
        proc.start()
        child.close()
        parent.send(scene)
        running[parent] = (proc, scene)

    try:
        while todo or running:
            while todo and len(running) < max(1, cfg.workers):
                launch(todo.pop(0))
            ready = wait(list(running) + [p.sentinel for p, _ in running.values()])
            for conn in list(running):
                proc, scene = running[conn]
                if conn in ready or conn.poll():
                    try:
                        _account(conn.recv(), cfg, skips, errors, bar)
                    except EOFError:
                        pass
                    else:
                        if todo:
                            nxt = todo.pop(0)
                            conn.send(nxt)
                            running[conn] = (proc, nxt)
                        else:
                            conn.send(None)
                            proc.join()
                            del running[conn]
                        continue
                if not proc.is_alive():
                    if proc.exitcode not in (0, None):  # counted as a skip, retried by the next resume
                        skips["sumo_crashed"] += 1
                        print(f"{scene.name}: the SUMO process died (exit code {proc.exitcode})", flush=True)
                        bar.update(len(cfg.methods))
                    conn.close()
                    del running[conn]
    finally:
        for conn, (proc, _) in running.items():
            proc.kill()


def _folder_unit(kind: str, item, cfg: DriveConfig, folder: str, files: dict[str, bytes]) -> dict:
    """A Ray task: one scene's drives (``kind`` sumo or replay) in a scratch copy of its folder
    (``files``: what the driver has of it); returns the skip / errors result and the files it wrote."""
    planners = worker_cached(repr(cfg), lambda: _Planners(cfg))
    with tempfile.TemporaryDirectory(prefix="flowplan-drive-") as tmp:
        root = Path(tmp)
        (root / folder).mkdir(parents=True)
        for name, data in files.items():
            (root / folder / name).write_bytes(data)
        result = (_sumo_scene if kind == "sumo" else _replay_scene)(item, cfg, planners, root)
        now = {p.name: p.read_bytes() for p in sorted((root / folder).iterdir()) if p.is_file()}
        written = {name: data for name, data in now.items() if files.get(name) != data}
        # the metrics of what it drove, computed here rather than by the one driver afterwards
        metrics = {name: _metrics(root / folder / name) for name in written if name.endswith(".npz")}
    return {**result, "files": written, "metrics": metrics}


def _metrics(path: Path) -> tuple[dict, np.ndarray]:
    """A saved rollout's metrics and its planner latencies (what :func:`collect` reads of it)."""
    r = Rollout.load(path)
    return rollout_metrics(r), r.latency_ms


def _on_ray(cfg: DriveConfig, root: Path, skips: Counter, errors: Counter, bar, stats: ClusterStats,
            known: dict) -> None:
    """Every scene a Ray task (:func:`_folder_unit`); the driver writes what each returns, and
    keeps the metrics the tasks computed in ``known`` (rollout path -> :func:`_metrics`)."""
    def units():
        items = (catalogue(cfg.scenes or 10, cfg.seed, cfg.kinds or None) if cfg.sim == "sumo"
                 else _replay_scenes(cfg))
        for item in items:
            folder = item.name if cfg.sim == "sumo" else _safe(item.scenario_id)
            have = {p.name: p.read_bytes() for p in sorted((root / folder).glob("*")) if p.is_file()}
            yield cfg.sim, item, cfg, folder, have

    for (_, _, _, folder, _), result in run_units(_folder_unit, units(), cfg.ray, bar=bar, stats=stats,
                                                    weight=lambda u: len(cfg.methods)):
        for name, data in result["files"].items():
            write_atomic(root / folder / name, data)
        known.update({root / folder / name: m for name, m in result["metrics"].items()})
        if result["skip"]:
            skips[result["skip"]] += 1
        errors.update(result["errors"])


def drive(cfg: DriveConfig, progress: bool = True) -> dict:
    """Run (or resume) every rollout, then write ``metrics.json`` and ``closed_loop.md``; returns the report."""
    cfg.check()
    out = Path(cfg.out)
    root = out / "rollouts" / cfg.group
    root.mkdir(parents=True, exist_ok=True)
    planners = _Planners(cfg)
    skips, errors, cluster, known = Counter(), Counter(), ClusterStats(), {}
    total = len(cfg.methods) * (cfg.scenes or (10 if cfg.sim == "sumo" else 0))
    bar = progress_bar(total or None, f"drive {cfg.group}", "rollout", disable=not progress)
    try:
        if cfg.ray is not None:
            _on_ray(cfg, root, skips, errors, bar, cluster, known)
        else:
            (_sumo if cfg.sim == "sumo" else _replay)(cfg, planners, root, skips, errors, bar)
    finally:
        bar.close()
    report = collect(out, cfg.group, cfg.methods, known)
    report["skipped"] = dict(skips)
    report["planner_errors"] = dict(errors)
    report["config"] = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(cfg).items()}
    if cfg.ray is not None:
        report["cluster"] = cluster.as_dict()
    write_report(out, cfg.group, report)
    return report


def collect(out: Path, group: str, methods, known: dict | None = None) -> dict:
    """Metrics of every saved rollout of ``group``, per method (in ``methods`` order). ``known``:
    rollout path -> (metrics, latencies) already computed (by the Ray tasks that drove them)."""
    root = Path(out) / "rollouts" / group
    known = known or {}
    per: dict[str, dict] = {}
    summary: dict[str, dict] = {}
    for m in methods:
        rows, lat = {}, []
        for path in sorted(root.glob(f"*/{m}.npz")):
            metrics, latency = known[path] if path in known else _metrics(path)
            rows[path.parent.name] = metrics
            lat.append(latency)
        per[m] = rows
        summary[m] = aggregate(list(rows.values()), lat)
    return {"group": group, "methods": list(methods), "summary": summary, "per_rollout": per}


#: the closed_loop.md columns: (header, summary key, scale, digits)
COLUMNS = (
    ("nuPlan-style score", "score", 100, 1),
    ("at-fault coll. %", "at_fault_collision_rate", 100, 1),
    ("drivable %", "drivable_area", 100, 1),
    ("direction %", "driving_direction", 100, 1),
    ("making progress %", "making_progress", 100, 1),
    ("progress %", "progress", 100, 1),
    ("TTC %", "ttc", 100, 1),
    ("speed limit %", "speed_limit", 100, 1),
    ("comfort %", "comfort", 100, 1),
    ("overlap %", "overlap", 100, 1),
    ("offroad %", "offroad", 100, 1),
    ("wrong way %", "wrong_way", 100, 1),
    ("log div. m", "log_divergence_m", 1, 2),
    ("infeasible %", "kinematic_infeasible", 100, 1),
    ("max. steer %", "curvature_saturated", 100, 1),
    ("latency p50 ms", "latency_p50_ms", 1, 1),
    ("latency p99 ms", "latency_p99_ms", 1, 1),
    ("rollouts", "rollouts", 1, 0),
)

TITLES = {"sumo": "SUMO closed loop (reactive SUMO traffic)", "replay-log": "WOMD log replay, log agents (non-reactive)",
          "replay-idm": "WOMD log replay, IDM agents (reactive)"}


def table_markdown(report: dict) -> str:
    """One table: a row per method, named as in ``--methods``."""
    head = "| method | " + " | ".join(c[0] for c in COLUMNS) + " |"
    lines = [f"### {TITLES.get(report['group'], report['group'])}", "", head, "|" + " --- |" * (len(COLUMNS) + 1)]
    for m in report["methods"]:
        s = report["summary"].get(m, {})
        cells = []
        for _, key, scale, digits in COLUMNS:
            v = s.get(key)
            cells.append("-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v * scale:.{digits}f}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    if report.get("skipped"):
        lines += ["", "Scenes skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(report["skipped"].items()))]
    if report.get("planner_errors"):
        lines += ["", "Planner errors: " + "; ".join(f"{k} ({v})" for k, v in report["planner_errors"].items())]
    return "\n".join(lines) + "\n"


def write_report(out: Path, group: str, report: dict) -> None:
    """Merge ``report`` into ``out/metrics.json`` (one entry per group) and rewrite closed_loop.md."""
    out = Path(out)
    path = out / "metrics.json"
    allr = json.loads(path.read_text()) if path.exists() else {"groups": {}}
    allr["groups"][group] = report
    write_atomic(path, json.dumps(allr, indent=1, default=_json_default))
    parts = ["# Closed loop", "", "Columns: the nuPlan-style score (x100, mean over rollouts) and its parts as "
             "shares of rollouts that pass; Waymax-style overlap / offroad / wrong way / kinematic infeasibility "
             "as shares of rollouts with one; log divergence (mean distance to the expert at the same step); "
             "planner latency per tick over all ticks. Definitions: flowplan/sim/metrics.py.", ""]
    for g in ("sumo", "replay-log", "replay-idm"):
        if g in allr["groups"]:
            parts.append(table_markdown(allr["groups"][g]))
    write_atomic(out / "closed_loop.md", "\n".join(parts))


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


__all__ = ["COLUMNS", "DriveConfig", "SIMS", "collect", "drive", "table_markdown", "write_report"]
