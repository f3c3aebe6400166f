"""``flowplan demo``: the first thing a new user runs.

Generate a small SUMO set (kept between runs), preprocess it, plan with the
shipped checkpoint (or train a cpu-small model first with ``train=True``),
evaluate every method, draw the paper's figures, drive a few SUMO catalogue scenes in
closed loop and write ``report.md`` and ``view.html`` (the web viewer's offline page).
Generation, preprocessing and each method's evaluation are skipped when their
outputs are already there (a rerun rewrites none of their files); the pictures
and the report are drawn again (seconds).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from flowplan.checkpoint import shipped
from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress as progress_bar
from flowplan.data.features import FEATURE_PRESETS, GoalChannel, State, from_ego_frame
from flowplan.data.preprocess import preprocess
from flowplan.data.sumo.generate import GenerateConfig, default_cache, generate
from flowplan.data.sources import read_scenarios
from flowplan.eval.harness import ALL_METHODS, default_checkpoints, evaluate, load_scenes
from flowplan.model.config import load_run_config, shipped_configs
from flowplan.planner import Goal, build_planner
from flowplan.planner.calibrate import calibrate_eta, write_calibration
from flowplan.sim.drive import DriveConfig, drive
from flowplan.sim.rollout import Rollout
from flowplan.train.trainer import Trainer, export_weights
from flowplan.viz.figures import (animate_plan, collision_curve_figure, goal_change_figure, integration_time_figure,
                                  snapshots_figure)
from flowplan.viz.plan import render_plan
from flowplan.viz.rollout import render_rollout
from flowplan.viz.web.collect import collect
from flowplan.viz.web.page import write_static

#: the closed-loop stage's methods: the expert, the strong baseline, the paper's planner, its guarded variant
DRIVE_METHODS = ("log", "idm", "flow-adaptive", "flow-adaptive-guarded")
#: scenes (and rollouts) on the report's viewer page
VIEW_LIMIT = 20



def _stage(msg: str) -> float:
    print(f"\n== {msg}", flush=True)
    return time.perf_counter()


def _generated(out: Path, scenarios: int, seed: int, workers: int) -> Path:
    man = out / "manifest.json"
    if man.exists():
        cfg = json.loads(man.read_text())["config"]
        if cfg["scenarios"] == scenarios and cfg["seed"] == seed:
            print(f"   {out}: already generated ({scenarios} scenarios, seed {seed})")
            return out
    generate(GenerateConfig(out=out, scenarios=scenarios, seed=seed, workers=workers, cache_dir=default_cache()))
    return out


def _cache(src: Path, out: Path, workers: int, features) -> Path:
    summary = preprocess([src], out, features, workers=workers)  # resumes: finished shards are kept
    print(f"   {summary.get('samples', '?')} samples in {out}")
    return out


def pick_scene(scenes, min_speed: float = 5.0) -> int:
    """Index of the first scene whose ego moves at >= min_speed now and turns least
    (a goal change is then clearly visible); 0 if none does."""
    best, best_turn = 0, np.inf
    for i, sc in enumerate(scenes):
        s = sc.sample
        v = s.ego_history[-1]
        if np.hypot(v[State.VX], v[State.VY]) < min_speed:
            continue
        turn = abs(np.arctan2(s.goal[3], s.goal[2]))
        if turn < best_turn:
            best, best_turn = i, turn
    return best


def run_demo(out: str | Path = "runs/demo", *, train: bool = False, scenes: int = 100, train_scenes: int = 2000,
             train_steps: int = 1500, samples: int = 6, workers: int = 2, seed: int = 0,
             drive_scenes: int = 5) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    features = FEATURE_PRESETS["cpu-small"]

    t = _stage(f"1/6 SUMO scenes for evaluation ({scenes}, seed 101)")
    data = _generated(out / "data", scenes, 101, workers)
    cache = _cache(data, out / "cache", workers, features)
    print(f"   {time.perf_counter() - t:.1f} s")

    cks = default_checkpoints()
    if train:
        t = _stage(f"2/6 training the cpu-small flow model and the baselines from scratch ({train_scenes} scenes, "
                   f"{train_steps} steps each)")
        tdata = _generated(out / "train-data", train_scenes, 100, workers)
        tcache = _cache(tdata, out / "train-cache", workers, features)
        base = load_run_config("cpu-small")
        cks = {}
        for method in ("flow", "transformer", "diffusion", "consistency"):
            print(f"   -- {method}", flush=True)
            own = f"{method}-cpu-small"  # the consistency tuning run has its own lr
            mbase = load_run_config(own) if own in shipped_configs() else base
            cfg = replace(mbase, method=method, train=replace(mbase.train, max_steps=train_steps))
            run = out / "train" / method
            trainer = Trainer(cfg, tcache, run, val=cache)
            last = run / "checkpoints" / "last.pt"
            if last.exists():
                trainer.load(last)
            elif method == "consistency":  # consistency tuning from the diffusion model (its encoder is the flow's)
                trainer.init_from(cks["diffusion"], "all")
            elif method != "flow":
                trainer.init_from(cks["flow"])  # the same encoder, as in the paper
            trainer.fit()
            name = "cpu-small-demo.pt" if method == "flow" else f"{method}-cpu-small-demo.pt"
            cks[method] = str(export_weights(run / "checkpoints" / "best.pt", out / name))
        checkpoint = Path(cks["flow"])
        cal = calibrate_eta(build_planner("flow-adaptive-noqp", checkpoint), cache, 5.0, samples=128)
        write_calibration(checkpoint, cal)
        print(f"   eta {cal.eta:.4g} -> mean NFE {cal.mean_nfe:.2f}; {time.perf_counter() - t:.1f} s")
    else:
        _stage("2/6 checkpoints: the shipped cpu-small models (flowplan demo --train trains them instead)")
        if "cpu-small" not in shipped():
            raise FlowplanError("the shipped cpu-small model is missing; run `flowplan demo --train`")
        checkpoint = shipped()["cpu-small"]
        print("   " + ", ".join(f"{k}: {v}" for k, v in cks.items()))

    t = _stage(f"3/6 evaluating {', '.join(ALL_METHODS)} (K = {samples})")
    cks["flow"] = str(checkpoint)
    report = evaluate([cache], list(ALL_METHODS), out / "eval", checkpoints=cks,
                      samples=samples, seed=seed, progress=_progress)
    print(f"   {time.perf_counter() - t:.1f} s")

    t = _stage("4/6 pictures")
    figs = out / "figures"
    loaded = load_scenes([cache], features)
    k = pick_scene(loaded)
    sample = loaded[k].sample
    scenario = _scenario_of(read_scenarios, data, sample.scenario_id)
    planner = build_planner("flow-adaptive", checkpoint)
    plan = planner.plan(scenario, num_samples=samples, seed=seed)
    render_plan(scenario, plan, figs / "plan.png")
    g = sample.goal.astype(np.float64)
    gh = float(np.arctan2(g[GoalChannel.SIN_H], g[GoalChannel.COS_H]))
    left = np.array([-np.sin(gh), np.cos(gh)]) * 3.5  # one lane to the left of the recorded goal

    def world_goal(xy_ego, heading_ego):
        w = from_ego_frame(np.asarray(xy_ego, np.float64), sample.origin)
        return Goal(float(w[0]), float(w[1]), heading_ego + float(sample.origin[2]))

    speed = float(np.hypot(g[GoalChannel.VX], g[GoalChannel.VY]))
    goals = [world_goal(g[:2], gh), replace(world_goal(g[:2] + left, gh), speed=speed)]
    goal_plans = [planner.plan(scenario, goal=goals[0], num_samples=samples, seed=seed),
                  planner.plan(scenario, goal=goals[1], num_samples=samples, seed=seed)]
    goal_change_figure(scenario, goal_plans, ["recorded goal", "goal one lane to the left"], figs / "goal_change.png")
    snapshots_figure(scenario, plan, figs / "snapshots.png")
    animate_plan(scenario, plan, figs / "plan.gif")
    ad = json.loads((out / "eval" / "methods" / "flow-adaptive.json").read_text())
    times = [np.asarray(x) for r in ad["scenes"] for x in r.get("step_times", [])]
    integration_time_figure(times, figs / "integration_time.png")
    curves = {m: r["collision_curve"] for m, r in report["methods"].items() if r["status"] == "done"}
    collision_curve_figure(curves, figs / "collision_curve.png")
    print(f"   {figs}: plan.png, goal_change.png, snapshots.png, plan.gif, integration_time.png, "
          f"collision_curve.png; {time.perf_counter() - t:.1f} s")

    drive_md = ""
    if drive_scenes > 0:
        t = _stage(f"5/6 closed loop: {', '.join(DRIVE_METHODS)} drive {drive_scenes} SUMO catalogue scenes")
        # each method's shipped model (flow-adaptive's sees the route), or the ones this demo trained
        cfg = DriveConfig(sim="sumo", methods=DRIVE_METHODS, out=out / "drive", scenes=drive_scenes, seed=seed,
                          checkpoints={"flow": str(checkpoint)} if train else {})
        rep = drive(cfg)
        shown = sorted((out / "drive" / "rollouts" / "sumo").glob("*/flow-adaptive-guarded.npz"))[:1]
        for f in shown:
            render_rollout(Rollout.load(f), figs / "drive.gif")
        drive_md = (out / "drive" / "closed_loop.md").read_text().replace("# Closed loop", "## Closed loop")
        if shown:
            drive_md += f"\nOne drive ({shown[0].parent.name}, flow-adaptive-guarded): [drive.gif](figures/drive.gif).\n"
        print(f"   {rep['summary']['flow-adaptive']['rollouts']} rollouts per method; {time.perf_counter() - t:.1f} s")

    _stage("6/6 report and viewer page")
    # the scenes planned with K samples and the drives, as one page that opens offline
    view_inputs = [data] + ([out / "drive"] if drive_scenes > 0 and (out / "drive" / "rollouts").is_dir() else [])
    view = write_static(collect(view_inputs, planner=planner, samples=samples, seed=seed, limit=VIEW_LIMIT),
                        out / "view.html")
    tables = (out / "eval" / "tables.md").read_text()
    md = ["# flowplan demo report", "",
          f"Checkpoints{' (trained by this demo)' if train else ' (shipped)'}: "
          + ", ".join(f"{k} `{v}`" for k, v in cks.items()) + "; "
          f"{report['scenes']} SUMO scenes ({report['interactive']} interactive); K = {samples}; seed {seed}. "
          f"Reproduce: `flowplan demo --out {out}{' --train' if train else ''}`.", "",
          tables.replace("# Evaluation", "## Evaluation"), "## Pictures", "",
          f"Plan of scene {k} (`{loaded[k].source}`): ego samples, plan before and after the QP, agent "
          "predictions, goal.", "", "![plan](figures/plan.png)", "",
          "Goal change (paper Fig. 3): the same start, the recorded goal and one a lane to the left.", "",
          "![goal change](figures/goal_change.png)", "",
          "Snapshots at 0, 5 and 8 s with the speed profile (paper Fig. 6); animated: "
          "[plan.gif](figures/plan.gif).", "", "![snapshots](figures/snapshots.png)", "",
          "Normalised integration time per step for NFE 4, 5, 6 (paper Fig. 5).", "",
          "![integration time](figures/integration_time.png)", "",
          "Cumulative collision rate along the horizon (paper Fig. 4).", "",
          "![collision curve](figures/collision_curve.png)", "", drive_md,
          f"All of it in the viewer: [view.html](view.html) ({view.stat().st_size / 1e6:.1f} MB, opens offline in a "
          f"browser: the first {VIEW_LIMIT} scenes planned with K = {samples} and every drive; "
          f"`flowplan view {data} {out / 'drive'} --method flow-adaptive` serves the same, for all scenes).", "",
          f"Total demo time: {time.perf_counter() - t_all:.0f} s."]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    print(f"\nreport: {path.resolve()}  ({time.perf_counter() - t_all:.0f} s)")
    return path


def _scenario_of(read_scenarios, data: Path, scenario_id: str):
    for sc in read_scenarios([data]):
        if sc.scenario_id == scenario_id:
            return sc
    raise FlowplanError(f"{data}: no scenario {scenario_id!r}")


def _progress(method, total, skipped=False):
    if skipped:
        print(f"   {method}: already evaluated (resumed)")
        return None
    bar = progress_bar(total, f"   {method}", "scene")

    def tick():
        bar.update(1)
        if bar.n >= bar.total:
            bar.close()

    return tick
