"""``flowplan plan``: plan the SDC of one or every scenario of a file."""

from __future__ import annotations

import json
import os
from pathlib import Path

from flowplan.errors import FlowplanError


def parse_goal(text: str | None):
    """"x,y" or "x,y,heading" (world frame, metres, radians) -> Goal."""
    from flowplan.planner import Goal

    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (2, 3):
        raise FlowplanError(f"--goal {text!r}: expected x,y or x,y,heading (world frame, m and rad)")
    return Goal(vals[0], vals[1], vals[2] if len(vals) == 3 else None)


def sampler_from_args(args):
    from flowplan.planner import SamplerConfig

    if args.sampler is None and args.eta is None and args.steps is None:
        return None  # the checkpoint's calibrated sampler, or the defaults
    base = SamplerConfig()
    return SamplerConfig(method=args.sampler or "adaptive", steps=args.steps or base.steps,
                         eta=args.eta if args.eta is not None else base.eta)


def qp_from_args(args):
    from flowplan.refine import QP_PRESETS

    if args.no_qp:
        return None
    if args.qp not in QP_PRESETS:
        raise FlowplanError(f"--qp {args.qp!r}: one of {', '.join(QP_PRESETS)}")
    return QP_PRESETS[args.qp]


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def run_plan(args) -> int:
    from flowplan.data.womd.reader import iter_scenario_records
    from flowplan.planner.baselines import load_planner
    from flowplan.viz.plan import render_plan

    if args.samples < 1:
        raise FlowplanError("--samples must be >= 1")
    planner = load_planner(args.checkpoint, args.variant, backend=args.backend, sampler=sampler_from_args(args),
                           qp=qp_from_args(args), threads=args.threads, precision=args.precision, device=args.device)
    goal = parse_goal(args.goal)
    records = list(iter_scenario_records([args.path], skip_bad=args.skip_bad))
    if args.index is not None:
        if not 0 <= args.index < len(records):
            raise FlowplanError(f"{args.path}: --index {args.index} out of range ({len(records)} scenarios)")
        records = [records[args.index]]
    plans, pngs = [], []
    for n, rec in enumerate(records):
        try:
            plan = planner.plan(rec.scenario, goal=goal, num_samples=args.samples, seed=args.seed)
        except FlowplanError as e:
            raise FlowplanError(f"{rec.path} record {rec.index}: {e}") from None
        plans.append(plan)
        print(f"{plan.scenario_id}: NFE {plan.nfe.mean():.1f}, QP {plan.qp_status[plan.selected]}, "
              f"{plan.timings_ms['total']:.1f} ms")
        if args.png:
            png = Path(args.png)
            if len(records) > 1:
                png = png.with_name(f"{png.stem}_{n:03d}{png.suffix or '.png'}")
            pngs.append(render_plan(rec.scenario, plan, png))
    out = Path(args.out)
    body = plans[0].to_json() if (args.index is not None or len(plans) == 1) else [p.to_json() for p in plans]
    _write_atomic(out, json.dumps(body, indent=1))
    print(f"wrote {out}" + "".join(f", {p}" for p in pngs))
    return 0
