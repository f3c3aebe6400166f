"""The viewer's inputs -> the entries of its scene list.

PATHs are sorted by what they hold: ``.json`` files are ``flowplan plan`` output (one plan
or a list), matched to scenes by scenario id; ``.npz`` files and folders with a
``rollouts/`` sub-folder (``flowplan drive`` output) or only ``.npz`` files are closed-loop
rollouts; anything else is scenes, in any format :mod:`flowplan.data.sources` reads. A log
replay whose scene is among the inputs is drawn on that scene's map.
"""

from __future__ import annotations

import json
from pathlib import Path

from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress
from flowplan.data.scenarionet.decode import WindowConfig
from flowplan.data.sources import iter_scenario_records
from flowplan.sim.metrics import rollout_metrics
from flowplan.sim.rollout import Rollout
from flowplan.viz.web.document import Entry, rollout_item, rollout_summary, scene_item, scene_summary, split_of

_SCENE_SUFFIXES = (".tfrecord", ".pkl")


def _rollout_files(p: Path) -> list[tuple[str, Path]] | None:
    """(name, file) of the rollouts under ``p``, or None when ``p`` is not a rollout input."""
    if p.is_file():
        return [(p.stem, p)] if p.suffix == ".npz" else None
    if not p.is_dir():
        return None
    root = p / "rollouts" if (p / "rollouts").is_dir() else p
    files = sorted(root.rglob("*.npz"))
    if not files:
        return None
    if root == p and any(f.is_file() and (_SCENE_SUFFIXES[0] in f.name or f.suffix == ".pkl") for f in p.rglob("*")):
        return None  # a scene folder that happens to hold .npz files
    return [(f.relative_to(root).with_suffix("").as_posix(), f) for f in files]


def read_plans(path: str | Path) -> dict[str, dict]:
    """{scenario id: plan dict} of one ``flowplan plan`` JSON file (a plan or a list of plans)."""
    path = Path(path)
    try:
        body = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FlowplanError(f"{path}: cannot read plans ({type(e).__name__}: {e})") from None
    plans = body if isinstance(body, list) else [body]
    out = {}
    for n, p in enumerate(plans):
        if not isinstance(p, dict) or "scenario_id" not in p or "ego_samples_world" not in p:
            raise FlowplanError(f"{path}: entry {n} is not a flowplan plan (no scenario_id / ego_samples_world)")
        out[str(p["scenario_id"])] = p
    return out


def collect(paths, *, plans=(), planner=None, samples: int = 1, seed: int = 0, skip_bad: bool = False,
            limit: int | None = None, window: WindowConfig = WindowConfig()) -> list[Entry]:
    """Entries for every scene and rollout of ``paths``. ``plans``: plan JSON files; ``planner``:
    plan every scene that has none (``samples`` K, ``seed``); ``limit``: at most so many scenes,
    and so many rollouts."""
    scene_paths, rollouts, plan_files = [], [], list(plans)
    for raw in paths:
        p = Path(raw)
        if p.suffix == ".json" and p.is_file():
            plan_files.append(p)
            continue
        found = _rollout_files(p)
        if found is None:
            scene_paths.append(raw)
        else:
            rollouts.extend(found)
    by_id: dict[str, dict] = {}
    for f in plan_files:
        by_id.update(read_plans(f))
    entries, used = [], set()
    by_scene: dict[str, object] = {}  # the scenes read, for the log replays that drove them
    if scene_paths:
        records = iter_scenario_records(scene_paths, skip_bad=skip_bad, window=window)
        bar = progress(limit, "view", "scene", leave=False)
        for rec in records:
            if limit is not None and len(entries) >= limit:
                print(f"note: the first {limit} scenes of the inputs are shown (--limit to see more)")
                break
            s = rec.scenario
            plan = by_id.get(s.scenario_id)
            if plan is not None:
                used.add(s.scenario_id)
            elif planner is not None:
                try:
                    plan = planner.plan(s, num_samples=samples, seed=seed).to_json()
                except FlowplanError as e:
                    print(f"{rec.path} record {rec.index}: not planned ({e})")
            source, split = f"{rec.path.name}:{rec.index}", split_of(rec.path)
            by_scene.setdefault(s.scenario_id, s)
            entries.append(Entry(scene_summary(s, source=source, split=split, plan=plan),
                                 lambda s=s, source=source, split=split, plan=plan:
                                 scene_item(s, source=source, split=split, plan=plan)))
            bar.update(1)
        bar.close()
    missing = sorted(set(by_id) - used)
    if missing and scene_paths:
        print(f"warning: {len(missing)} plan(s) match no scene of the inputs: {', '.join(missing[:5])}"
              + (" ..." if len(missing) > 5 else ""))
    elif missing:
        raise FlowplanError(f"{', '.join(map(str, plan_files))}: plans need the scenes they were made on; give the "
                            f"scene file too (flowplan view SCENES --plans PLAN.json)")
    if limit is not None and len(rollouts) > limit:
        print(f"note: the first {limit} of {len(rollouts)} rollouts are shown (--limit to see more)")
        rollouts = rollouts[:limit]
    bar = progress(len(rollouts), "view", "rollout", leave=False)
    for name, f in rollouts:
        r = Rollout.load(f)
        metrics = rollout_metrics(r)
        label = f"{r.meta.get('scenario', name)} · {r.meta.get('method', f.stem)}"
        scene = by_scene.get(r.meta.get("scenario")) if r.meta.get("sim") == "replay" else None
        entries.append(Entry(rollout_summary(r, name=label, source=name, metrics=metrics),
                             lambda r=r, label=label, name=name, metrics=metrics, scene=scene:
                             rollout_item(r, name=label, source=name, metrics=metrics, scene=scene)))
        bar.update(1)
    bar.close()
    if not entries:
        raise FlowplanError(f"{', '.join(map(str, paths))}: no scenes or rollouts to show")
    return entries


__all__ = ["collect", "read_plans"]
