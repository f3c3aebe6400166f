"""``flowplan plan``: plan the SDC of one or every scenario of a file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from flowplan.checkpoint import load_checkpoint
from flowplan.core.constants import FUTURE
from flowplan.core.errors import FlowplanError
from flowplan.core.io import write_atomic
from flowplan.data.sources import iter_scenario_records
from flowplan.planner import DEFAULT_METHOD, Goal, SamplerConfig, build_planner, method
from flowplan.planner.registry import METHOD_QP
from flowplan.refine import QP_PRESETS
from flowplan.viz.plan import render_plan


def parse_goal(text: str | None):
    """"x,y" or "x,y,heading" (world frame, metres, radians) -> Goal."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3):
        raise FlowplanError(f"--goal {text!r}: expected x,y or x,y,heading (world frame, m and rad)")
    return Goal(vals[0], vals[1], vals[2] if len(vals) == 3 else None)


def parse_route(text: str | None):
    """``lanes:ID,ID,...`` (lane feature ids, in driving order) or ``x,y;x,y;...`` (a world-frame
    polyline, at least two points) -> ("lanes", ids) / ("points", (R, 2) array), or None."""
    if text is None:
        return None
    try:
        if text.startswith("lanes:"):
            ids = [int(v) for v in text[len("lanes:"):].split(",") if v.strip()]
            if ids:
                return "lanes", ids
        else:
            pts = np.array([[float(v) for v in p.split(",")] for p in text.split(";") if p.strip()], np.float64)
            if pts.ndim == 2 and pts.shape[1] == 2 and len(pts) >= 2:
                return "points", pts
    except ValueError:
        pass
    raise FlowplanError(f"--route {text!r}: expected lanes:ID,ID,... or x,y;x,y;... (world frame, >= 2 points)")


def route_of(scenario, route) -> np.ndarray:
    """(R, 2) world-frame centre line of a parsed ``--route`` in ``scenario`` (lane ids joined in order)."""
    kind, value = route
    if kind == "points":
        return value
    lanes = scenario.map.lanes
    rows = {int(f): i for i, f in enumerate(lanes.feature_id)}
    missing = [i for i in value if i not in rows]
    if missing:
        raise FlowplanError(f"--route: lane id(s) {', '.join(map(str, missing))} not in the map")
    return np.concatenate([lanes.polyline(rows[i])[:, :2] for i in value]).astype(np.float64)


def goal_with_route(scenario, goal: Goal | None, route) -> Goal | None:
    """``goal`` with the ``--route`` of this scenario; without --goal the recorded goal (the
    SDC's logged pose 8 s ahead), which the scene must then record."""
    if route is None:
        return goal
    xy = route_of(scenario, route)
    if goal is None:
        tr, last = scenario.tracks, scenario.current_time_index + FUTURE
        sdc = scenario.sdc_index
        if last >= scenario.num_steps or not tr.valid[sdc, last]:
            raise FlowplanError("--route without --goal needs the SDC's recorded pose 8 s ahead; give --goal x,y")
        v = tr.velocity[sdc, last].astype(np.float64)
        goal = Goal(float(tr.xyz[sdc, last, 0]), float(tr.xyz[sdc, last, 1]), float(tr.heading[sdc, last]),
                    float(np.hypot(*v)))
    return replace(goal, route=xy)


def sampler_from_args(args):
    """A flow sampler override from --sampler/--eta/--steps, or None (the method's own)."""
    if args.sampler is None and args.eta is None and args.steps is None:
        return None
    base = SamplerConfig()
    return SamplerConfig(method=args.sampler or "adaptive", steps=args.steps or base.steps,
                         eta=args.eta if args.eta is not None else base.eta)


def qp_from_args(args):
    """A QP override from --qp/--no-qp: a QPConfig, None (no refinement), or the method's own."""
    if args.no_qp:
        return None
    if args.qp is None:
        return METHOD_QP
    if args.qp not in QP_PRESETS:
        raise FlowplanError(f"--qp {args.qp!r}: one of {', '.join(QP_PRESETS)}")
    return QP_PRESETS[args.qp]


def method_from_args(args) -> tuple[str, object]:
    """(method name, loaded checkpoint or None): --method, else the default method of the
    --checkpoint's family, else flow-adaptive on the shipped model."""
    name = args.method
    ck = load_checkpoint(args.checkpoint) if args.checkpoint else None
    if name is None:
        name = DEFAULT_METHOD[ck.method] if ck is not None else "flow-adaptive"
    method(name)  # a clear error for an unknown name
    return name, ck


def planner_from_args(args):
    name, ck = method_from_args(args)
    sampler = sampler_from_args(args)
    if sampler is not None and method(name).family != "flow":
        raise FlowplanError(f"--sampler/--eta/--steps apply to the flow methods, not {name}")
    return build_planner(name, ck, backend=args.backend, sampler=sampler, qp=qp_from_args(args),
                         threads=args.threads, precision=args.precision, device=args.device,
                         first_sample=args.first_sample)


def run_plan(args) -> int:
    if args.samples < 1:
        raise FlowplanError("--samples must be >= 1")
    planner = planner_from_args(args)
    goal = parse_goal(args.goal)
    route = parse_route(args.route)
    records = list(iter_scenario_records([args.path], skip_bad=args.skip_bad))
    if args.index is not None:
        if not 0 <= args.index < len(records):
            raise FlowplanError(f"{args.path}: --index {args.index} out of range ({len(records)} scenarios)")
        records = [records[args.index]]
    plans, pngs = [], []
    for n, rec in enumerate(records):
        try:
            plan = planner.plan(rec.scenario, goal=goal_with_route(rec.scenario, goal, route),
                                num_samples=args.samples, seed=args.seed)
        except FlowplanError as e:
            raise FlowplanError(f"{rec.path} record {rec.index}: {e}") from None
        plans.append(plan)
        print(f"{plan.scenario_id}: {planner.name}, NFE {plan.nfe.mean():.1f}, {plan.qp_status[plan.selected]}, "
              f"{plan.timings_ms['total']:.1f} ms")
        if args.png:
            png = Path(args.png)
            if len(records) > 1:
                png = png.with_name(f"{png.stem}_{n:03d}{png.suffix or '.png'}")
            pngs.append(render_plan(rec.scenario, plan, png))
    out = Path(args.out)
    body = plans[0].to_json() if (args.index is not None or len(plans) == 1) else [p.to_json() for p in plans]
    write_atomic(out, json.dumps(body, indent=1))
    print(f"wrote {out}" + "".join(f", {p}" for p in pngs))
    return 0
