"""``flowplan drive``: closed-loop rollouts -> DIR/metrics.json, DIR/closed_loop.md (and GIFs)."""

from __future__ import annotations

from pathlib import Path

from flowplan.cli.evaluate import parse_checkpoints
from flowplan.cli.preprocess import ray_config
from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress as progress_bar
from flowplan.sim.drive import DriveConfig, drive
from flowplan.sim.rollout import Rollout
from flowplan.viz.rollout import render_rollout


def run_drive(args) -> int:
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    kinds = tuple(k.strip() for k in (args.kinds or "").split(",") if k.strip())
    cfg = DriveConfig(sim=args.sim, methods=methods, out=Path(args.out), data=tuple(args.data or ()),
                      agents=args.agents, goal=args.goal, scenes=args.scenes, seed=args.seed, ticks=args.ticks,
                      replan_every=args.replan_every, samples=args.samples,
                      checkpoints=parse_checkpoints(args.checkpoints), kinds=kinds, skip_bad=args.skip_bad,
                      workers=args.workers, stride=args.stride, backend=args.backend, ray=ray_config(args))
    if cfg.sim == "sumo" and cfg.scenes is None:
        cfg = DriveConfig(**{**cfg.__dict__, "scenes": 10})
    report = drive(cfg, progress=not args.quiet)
    if args.video:
        files = sorted((cfg.out / "rollouts" / cfg.group).glob("*/*.npz"))
        files = [f for f in files if f.stem in methods]
        bar = progress_bar(len(files), "video", "gif", disable=args.quiet)
        for f in files:
            gif = cfg.out / "videos" / cfg.group / f"{f.parent.name}-{f.stem}.gif"
            if not gif.exists():
                render_rollout(Rollout.load(f), gif)
            bar.update(1)
        bar.close()
    print((cfg.out / "closed_loop.md").read_text())
    if report.get("planner_errors"):
        raise FlowplanError(f"{sum(report['planner_errors'].values())} rollout(s) failed in the planner "
                            f"(listed in {cfg.out / 'closed_loop.md'})")
    return 0
