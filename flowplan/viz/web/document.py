"""What the web viewer shows, as plain JSON-ready dicts ("items"), built from scenes, plans
and closed-loop rollouts.

An item is one entry of the page's scene list. Every coordinate is in metres in a local
frame: the world frame shifted by ``origin`` (the ego at "now" for a scene, at the first step
for a rollout), rounded to 1 cm, so the page stays small and the numbers readable. Invalid
states are ``null``. Times are seconds from the first step, ``dt`` = 0.1 s.

``scene`` items: ``map`` (lanes, road lines with type, road edges, crosswalks, speed bumps,
driveways as flat ``[x0, y0, x1, y1, ...]`` lists; stop signs as points), ``signals`` (per
step, ``[x, y, state]`` triples), ``agents`` (per track: id, type, box size, x / y / heading
per step), ``plan`` (when one is known: the K samples before and after the QP, the selected
plan, the agent predictions, the goal, NFE and step sizes per sample), ``plots`` (comfort
signals of the logged ego and of the plan, :func:`flowplan.core.comfort.comfort_signals`, with
:data:`~flowplan.core.comfort.COMFORT_BOUNDS`).

``rollout`` items: the ego and the other objects per step, lane points and the route, the plan
and predictions made at each tick, per-tick latency and NFE, the driven path's comfort
signals, and :func:`flowplan.sim.metrics.rollout_metrics`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from flowplan.core.constants import DT
from flowplan.core.errors import FlowplanError
from flowplan.data.types import ObjectType, Scenario
from flowplan.core.comfort import COMFORT_BOUNDS, comfort, comfort_signals
from flowplan.eval.metrics import min_ade_fde
from flowplan.sim.metrics import rollout_metrics
from flowplan.sim.rollout import STAGES, Rollout

FORMAT = "flowplan-view"
VERSION = 1
#: the comfort signals the page plots, in order (name, unit)
PLOTS = (("speed", "m/s"), ("lon_accel", "m/s²"), ("lat_accel", "m/s²"), ("jerk", "m/s³"), ("yaw_rate", "rad/s"))
#: the bounds drawn on each plot (nuPlan's, closed_loop.md): (low, high), None where unbounded
PLOT_BOUNDS = {"speed": None, "lon_accel": tuple(COMFORT_BOUNDS["lon_accel"]),
               "lat_accel": (-COMFORT_BOUNDS["lat_accel"], COMFORT_BOUNDS["lat_accel"]),
               "jerk": (None, COMFORT_BOUNDS["jerk"]),
               "yaw_rate": (-COMFORT_BOUNDS["yaw_rate"], COMFORT_BOUNDS["yaw_rate"])}
_SPLIT = re.compile(r"(training|validation|testing)(_interactive)?|\b(train|val|test)\b")


def _num(a, digits: int = 2):
    """A numpy array as nested lists rounded to ``digits``, non-finite values as None."""
    a = np.round(np.asarray(a, np.float64), digits)
    ok = np.isfinite(a)
    if ok.all():
        return a.tolist()
    return np.where(ok, a, None).tolist()


def _flat(xy: np.ndarray, origin: np.ndarray) -> list:
    """(P, >=2) points -> [x0, y0, x1, y1, ...] in the local frame."""
    return _num((np.asarray(xy)[:, :2] - origin).reshape(-1))


def _masked(xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    return np.where(np.asarray(valid, bool)[..., None], xy, np.nan)


def split_of(path: str | Path) -> str:
    """The data split a file's name says (WOMD's training / validation / testing, with
    ``_interactive``; a train / val / test folder), else "-"."""
    m = None
    for part in reversed(Path(path).parts):
        m = _SPLIT.search(part.lower())
        if m:
            break
    if not m:
        return "-"
    if m.group(1):
        return m.group(1) + (m.group(2) or "")
    return {"train": "training", "val": "validation", "test": "testing"}[m.group(3)]


def _plots(path: np.ndarray, heading0: float, t0: float) -> dict | None:
    """Comfort signals of a (N, 2) path starting at time ``t0``; None if too short."""
    path = np.asarray(path, np.float64)
    if len(path) < 4 or not np.isfinite(path).all():
        return None
    s = comfort_signals(path, heading0=heading0)
    out = {"t0": round(t0, 3)}
    for name, _ in PLOTS:
        v = np.where(s["moving"], s[name], np.nan) if name == "yaw_rate" else s[name]
        out[name] = _num(v, 3)
    return out


def _longest_valid_run(valid: np.ndarray) -> tuple[int, int]:
    """[start, stop) of the longest run of True in ``valid`` (0, 0 if none)."""
    best, start = (0, 0), None
    for i, v in enumerate(list(valid) + [False]):
        if v and start is None:
            start = i
        elif not v and start is not None:
            if i - start > best[1] - best[0]:
                best = (start, i)
            start = None
    return best


def scene_tags(s: Scenario) -> list[str]:
    """Short labels for the scene list: interactive, lights, stop signs, crosswalks, pedestrians, cyclists."""
    types = s.tracks.object_type
    tags = []
    if s.is_interactive:
        tags.append("interactive")
    if len(s.signals):
        tags.append("lights")
    if len(s.map.stop_signs):
        tags.append("stop-signs")
    if len(s.map.crosswalks):
        tags.append("crosswalks")
    if (types == ObjectType.PEDESTRIAN).any():
        tags.append("pedestrians")
    if (types == ObjectType.CYCLIST).any():
        tags.append("cyclists")
    return tags


def _map(s: Scenario, origin: np.ndarray) -> dict:
    m = s.map

    def lines(p):
        return [_flat(p.polyline(i), origin) for i in range(len(p))]

    return {"lanes": lines(m.lanes), "lane_types": m.lanes.type.astype(int).tolist(),
            "road_lines": lines(m.road_lines), "road_line_types": m.road_lines.type.astype(int).tolist(),
            "road_edges": lines(m.road_edges), "crosswalks": lines(m.crosswalks),
            "speed_bumps": lines(m.speed_bumps), "driveways": lines(m.driveways),
            "stop_signs": _num(m.stop_signs.position[:, :2] - origin)}


def _signals(s: Scenario, origin: np.ndarray) -> list:
    sig = s.signals
    out = [[] for _ in range(s.num_steps)]
    pts = np.round(sig.stop_point[:, :2] - origin, 2)
    for t, p, st in zip(sig.step.tolist(), pts.tolist(), sig.state.tolist()):
        out[t].append([p[0], p[1], st])
    return out


def _agents(s: Scenario, origin: np.ndarray) -> list[dict]:
    tr = s.tracks
    predict = set(s.tracks_to_predict.tolist())
    interest = set(s.objects_of_interest.tolist())
    out = []
    for i in range(tr.num_agents):
        v = tr.valid[i]
        if not v.any():
            continue
        first = int(np.flatnonzero(v)[0])
        xy = _masked(tr.xyz[i, :, :2] - origin, v)
        out.append({"id": int(tr.id[i]), "type": int(tr.object_type[i]), "sdc": i == s.sdc_index,
                    "predict": i in predict, "interest": int(tr.id[i]) in interest,
                    "length": round(float(tr.size[i, first, 0]), 2), "width": round(float(tr.size[i, first, 1]), 2),
                    "x": _num(xy[:, 0]), "y": _num(xy[:, 1]), "h": _num(np.where(v, tr.heading[i], np.nan), 3)})
    return out


def _plan(plan: dict, s: Scenario, origin: np.ndarray) -> dict:
    """The page's view of a ``Plan.to_json()`` dict."""
    now = s.current_time_index

    def pts(key):
        return np.asarray(plan[key], np.float64)

    samples, raw = pts("ego_samples_world"), pts("ego_samples_unrefined_world")
    if samples.ndim != 3 or samples.shape[-1] != 2:
        raise FlowplanError(f"plan for {plan.get('scenario_id')}: ego_samples_world is not (K, Tf, 2)")
    preds = pts("agents_pred_world")
    valid = np.asarray(plan.get("agents_valid", [True] * preds.shape[1]), bool)
    sel = int(plan.get("selected_sample", 0))
    ego0 = s.tracks.xyz[s.sdc_index, now, :2]
    h0 = float(s.tracks.heading[s.sdc_index, now])
    t_now = float(now * DT)
    goal = np.asarray(plan["goal_world"], np.float64)
    out = {"selected": sel, "samples": [_flat(k, origin) for k in samples],
           "samples_raw": [_flat(k, origin) for k in raw],
           "preds": [[_flat(a, origin) if valid[j] else None for j, a in enumerate(k)] for k in preds],
           "goal": [*_num(goal[:2] - origin), round(float(goal[2]), 3) if len(goal) > 2 else None],
           "nfe": [int(n) for n in plan.get("nfe", [])], "step_sizes": plan.get("step_sizes", []),
           "qp_status": plan.get("qp_status", []), "timings_ms": plan.get("timings_ms", {}),
           "plots": {"plan": _plots(np.vstack([ego0, samples[sel]]), h0, t_now),
                     "raw": _plots(np.vstack([ego0, raw[sel]]), h0, t_now)}}
    return out


def _plan_metrics(plan: dict, s: Scenario) -> dict:
    """ADE / FDE of the selected plan and minADE over the K samples against the log, the
    plan's comfort and the mean NFE."""
    now, ego = s.current_time_index, s.sdc_index
    samples = np.asarray(plan["ego_samples_world"], np.float64)
    sel = int(plan.get("selected_sample", 0))
    tf = samples.shape[1]
    truth = s.tracks.xyz[ego, now + 1: now + 1 + tf, :2]
    valid = s.tracks.valid[ego, now + 1: now + 1 + tf]
    n = len(truth)
    out = {}
    if n and valid.any():
        ade, fde = min_ade_fde(samples[sel:sel + 1, :n], truth, valid)
        out.update(ade=ade, fde=fde, min_ade=min_ade_fde(samples[:, :n], truth, valid)[0])
    path = np.vstack([s.tracks.xyz[ego, now, :2], samples[sel]])
    if len(path) >= 4:
        c = comfort(path, heading0=float(s.tracks.heading[ego, now]))
        out.update(comfort_ok=c.ok, max_jerk=c.jerk)
        if c.failed:
            out["comfort_fails"] = ", ".join(c.failed)
    if plan.get("nfe"):
        out["nfe"] = float(np.mean(plan["nfe"]))
    return {k: (round(v, 3) if isinstance(v, float) else v) for k, v in out.items()}


def scene_summary(s: Scenario, *, source: str, split: str = "-", plan: dict | None = None) -> dict:
    """The scene list's row: kind, id, source, split, tags, metrics (those of the plan when known)."""
    metrics = {"tracks": s.tracks.num_agents}
    if plan is not None:
        metrics.update(_plan_metrics(plan, s))
    return {"kind": "scene", "id": s.scenario_id, "source": source, "split": split, "tags": scene_tags(s),
            "metrics": metrics}


def scene_item(s: Scenario, *, source: str, split: str = "-", plan: dict | None = None) -> dict:
    """The page's view of one scene (and the plan made on it, a ``Plan.to_json()`` dict)."""
    now, ego = s.current_time_index, s.sdc_index
    origin = s.tracks.xyz[ego, now, :2].astype(np.float64) if s.tracks.valid[ego, now] else np.zeros(2)
    v = s.tracks.valid[ego]
    a, b = _longest_valid_run(v)
    log = None
    if b - a >= 4:
        log = _plots(s.tracks.xyz[ego, a:b, :2], float(s.tracks.heading[ego, a]), a * DT)
    item = scene_summary(s, source=source, split=split, plan=plan)
    item.update({"dt": DT, "now": now, "num_steps": s.num_steps, "origin": _num(origin, 3),
                 "map": _map(s, origin), "signals": _signals(s, origin), "agents": _agents(s, origin),
                 "plan": None if plan is None else _plan(plan, s, origin), "plots": {"log": log},
                 "plot_names": [list(p) for p in PLOTS], "bounds": PLOT_BOUNDS})
    return item


_ROLLOUT_METRICS = ("score", "status", "steps", "at_fault_collisions", "collisions", "progress_m", "expert_progress_m",
                    "min_ttc_s", "offroad", "wrong_way", "log_divergence_m", "comfort", "latency_p50_ms",
                    "latency_p99_ms", "nfe_mean")


_ROLLOUT_META = ("scenario", "sim", "agents", "goal", "method", "ticks", "replan_every")


def rollout_summary(r: Rollout, *, name: str, source: str, metrics: dict | None = None) -> dict:
    """The scene list's row of a rollout: its closed-loop metrics (computed unless given)."""
    metrics = rollout_metrics(r) if metrics is None else metrics
    meta = r.meta
    return {"kind": "rollout", "id": name, "source": source, "split": meta.get("sim", "-"),
            "tags": [str(meta.get("method", "")), str(meta.get("status", ""))],
            "metrics": {k: (round(v, 3) if isinstance(v, float) else v) for k, v in metrics.items()
                        if k in _ROLLOUT_METRICS}}


def rollout_item(r: Rollout, *, name: str, source: str, metrics: dict | None = None,
                 scene: Scenario | None = None) -> dict:
    """The page's view of one closed-loop drive (``metrics``: its :func:`rollout_metrics`, if known).
    ``scene``: the scenario a log replay drove (its map and signal states are drawn instead of
    the rollout's lane points; rollout step k is the scene's step ``meta["start"]`` + k)."""
    origin = np.asarray(r.ego_xy[0], np.float64)
    t = r.num_steps
    plans = [_flat(r.plan_xy[k], origin) if r.plan_valid[k] else None for k in range(len(r.plan_xy))]
    preds = [[_flat(r.pred_xy[k, j], origin) if r.pred_valid[k, j] else None for j in range(r.pred_xy.shape[1])]
             if r.plan_valid[k] else None for k in range(len(r.pred_xy))]
    agents = []
    for a in range(len(r.agent_id)):
        xy = _masked(r.agent_xy[a] - origin, r.agent_valid[a])
        agents.append({"id": int(r.agent_id[a]) if np.issubdtype(r.agent_id.dtype, np.integer) else str(r.agent_id[a]),
                       "type": int(r.agent_type[a]), "length": round(float(r.agent_size[a, 0]), 2),
                       "width": round(float(r.agent_size[a, 1]), 2), "x": _num(xy[:, 0]), "y": _num(xy[:, 1]),
                       "h": _num(np.where(r.agent_valid[a], r.agent_heading[a], np.nan), 3)})
    expert = _masked(r.expert_xy - origin, r.expert_valid)
    stage = r.stage_ms if r.stage_ms is not None else np.full((len(r.latency_ms), len(STAGES)), np.nan)
    meta = r.meta
    item = rollout_summary(r, name=name, source=source, metrics=metrics)
    item.update({"dt": float(meta.get("dt", DT)), "now": 0, "num_steps": t, "origin": _num(origin, 3),
                 "lanes": {"points": _flat(r.lane_xy, origin),
                           "tangents": _num(np.asarray(r.lane_tangent).reshape(-1), 3)},
                 "route": _flat(r.route_xy, origin), "expert": {"x": _num(expert[:, 0]), "y": _num(expert[:, 1])},
                 "ego": {"length": round(float(r.ego_size[0]), 2), "width": round(float(r.ego_size[1]), 2),
                         "x": _num(r.ego_xy[:, 0] - origin[0]), "y": _num(r.ego_xy[:, 1] - origin[1]),
                         "h": _num(r.ego_heading, 3), "speed": _num(r.ego_speed, 3)},
                 "agents": agents, "ticks": {"plan": plans, "preds": preds, "nfe": [int(n) for n in r.nfe],
                                             "latency_ms": _num(r.latency_ms, 2), "stages": list(STAGES),
                                             "stage_ms": _num(stage, 2)},
                 "plots": {"ego": _plots(r.ego_xy, float(r.ego_heading[0]), 0.0)},
                 "plot_names": [list(p) for p in PLOTS], "bounds": PLOT_BOUNDS,
                 "meta": {k: meta.get(k) for k in _ROLLOUT_META}})
    if scene is not None:
        start = int(meta.get("start", 0))
        signals = _signals(scene, origin)
        item["map"] = _map(scene, origin)
        item["signals"] = [signals[start + k] if start + k < len(signals) else [] for k in range(t)]
    return item


@dataclass
class Entry:
    """One row of the scene list: its summary now, the full item when asked (built once)."""

    summary: dict
    build: Callable[[], dict]
    _item: dict | None = None

    def item(self) -> dict:
        if self._item is None:
            self._item = self.build()
        return self._item


def summary_of(item: dict) -> dict:
    return {k: item[k] for k in ("kind", "id", "source", "split", "tags", "metrics")}


def document(entries: list[Entry]) -> dict:
    """Everything, for the self-contained page: the list and every item. The scene maps that
    log-replay rollouts carry are stored once each (``maps``, keyed by scene id and origin) and
    referenced by ``map_ref``: seven methods' drives of one scene hold one map, not seven."""
    items, maps = [], {}
    for e in entries:
        item = e.item()
        if item["kind"] == "rollout" and "map" in item:
            key = f"{item['meta'].get('scenario')}@{item['origin'][0]},{item['origin'][1]}"
            maps.setdefault(key, item["map"])
            item = {**{k: v for k, v in item.items() if k != "map"}, "map_ref": key}
        items.append(item)
    return {"format": FORMAT, "version": VERSION, "index": [summary_of(i) for i in items], "items": items,
            "maps": maps}


def _finite(obj):
    """``obj`` with every NaN / inf float replaced by None (recursively)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def dumps(obj) -> str:
    """Compact JSON; NaN and inf (which JSON has no word for) become null."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except ValueError:
        return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False)


__all__ = ["Entry", "FORMAT", "PLOTS", "PLOT_BOUNDS", "document", "dumps", "rollout_item", "rollout_summary", "scene_item", "scene_summary", "scene_tags",
           "split_of", "summary_of"]
