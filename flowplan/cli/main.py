"""The ``flowplan`` command. Handlers are thin: they parse arguments, call
library functions and print. A :class:`~flowplan.core.errors.FlowplanError` (bad
input, bad configuration) becomes one line on stderr and exit code 2.

The handler modules are imported when their command runs (the one place in the
package with function-local imports): ``flowplan inspect`` and ``--help`` need
not load torch. Choice lists come from light modules (the method registry's names)."""

from __future__ import annotations

import argparse
import os
import sys

from flowplan import __version__
from flowplan.core.errors import FlowplanError
from flowplan.core.methods import BACKENDS, FAMILIES, METHODS


def _add_window(p) -> None:
    p.add_argument("--window-stride", type=int, default=80,
                   help="ScenarioNet logs longer than 9.1 s are cut into 91-step scenes (11 history, 80 future) "
                        "starting every this many steps (default 80; docs/datasets.md)")


def _window(args):
    from flowplan.data.scenarionet import WindowConfig

    return WindowConfig(stride=args.window_stride)


def _add_ray(p) -> None:
    p.add_argument("--ray", metavar="ADDRESS", default=None,
                   help="run the units of work as tasks on a Ray cluster: 'auto' or the head's host:port "
                        "(pip install 'flowplan[ray]'; the inputs at the same paths on every node); "
                        "outputs are written here, as a local run writes them")
    p.add_argument("--ray-memory-mb", type=int, default=2048, help="with --ray: memory reserved per task")


def _add_inspect(sub) -> None:
    p = sub.add_parser("inspect", help="summarise scene files, WOMD or ScenarioNet (ids, tracks, map, signals)",
                       description="Per scenario: id, duration, tracks by type, map features by kind, SDC "
                                   "index and validity, traffic-light presence; then a total.")
    p.add_argument("paths", nargs="+", help="WOMD TFRecords or ScenarioNet pickles / dataset folders: files, globs or directories (format found by content)")
    _add_window(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.set_defaults(func=_cmd_inspect)


def _cmd_inspect(args) -> int:
    from flowplan.cli.inspect import run_inspect

    return run_inspect(args.paths, as_json=args.json, skip_bad=args.skip_bad, window=_window(args))


def _add_convert(sub) -> None:
    p = sub.add_parser("convert", help="convert scenes: WOMD TFRecords <-> ScenarioNet datasets",
                       description="Reads any supported input (format found by content) and writes one WOMD "
                                   "Scenario TFRecord file (--to womd) or a ScenarioNet dataset folder "
                                   "(--to scenarionet: sd_*.pkl + dataset_summary.pkl + dataset_mapping.pkl). "
                                   "Long ScenarioNet logs become 91-step windows (--window-stride).")
    p.add_argument("inputs", nargs="+", help="WOMD TFRecords or ScenarioNet pickles / dataset folders")
    p.add_argument("--to", required=True, choices=["womd", "scenarionet"])
    p.add_argument("--out", required=True, help="womd: output .tfrecord file; scenarionet: output folder")
    p.add_argument("--dataset", default="flowplan", help="scenarionet: dataset name in file names and metadata")
    _add_window(p)
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_convert)


def _cmd_convert(args) -> int:
    from flowplan.cli.convert import run_convert

    return run_convert(args)


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="draw one scenario to a PNG",
                       description="Map, all tracks (past solid, future dashed), SDC highlighted in red.")
    p.add_argument("path", help="WOMD TFRecords or ScenarioNet pickles / dataset folders: files, globs or directories (format found by content)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--index", type=int, default=None, help="0-based scenario index across the inputs (default 0)")
    g.add_argument("--id", dest="scenario_id", default=None, help="scenario id")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--radius", type=float, default=60.0, help="view half-width around the SDC in m (0: all)")
    p.set_defaults(func=_cmd_render)


def _cmd_render(args) -> int:
    from flowplan.cli.render import run_render

    return run_render(args.path, out=args.out, index=args.index, scenario_id=args.scenario_id,
                      radius=args.radius or None)


def _add_generate(sub) -> None:
    p = sub.add_parser("generate", help="simulate urban traffic with SUMO and write WOMD Scenario shards",
                       description="Builds road networks with SUMO, simulates mixed traffic at 0.1 s and writes "
                                   "9.1 s WOMD-format scenarios (TFRecord shards) plus manifest.json with "
                                   "behaviour tags. Same arguments and seed: identical bytes.")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--scenarios", type=int, required=True, help="number of scenarios")
    p.add_argument("--networks", default="grid,spider,random,town",
                   help="comma-separated kinds: grid, spider, random (netgenerate), town (real OSM network)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 8)),
                   help="processes (default: all cores, at most 8)")
    p.add_argument("--cache", default=None, help="network cache (default ~/.cache/flowplan/sumo-networks)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_ray(p)
    p.set_defaults(func=_cmd_generate)


def _cmd_generate(args) -> int:
    from flowplan.cli.generate import run_generate

    return run_generate(args)


def _add_preprocess(sub) -> None:
    p = sub.add_parser("preprocess", help="scenarios -> sharded, memory-mapped sample cache (resumable)",
                       description="Ego-frame samples as docs/design.md section 2 defines them, written as cache "
                                   "shards atomically; a rerun skips finished shards. Fits normalisation "
                                   "statistics (stats.json) over the cache.")
    p.add_argument("--in", dest="inputs", nargs="+", required=True, help="WOMD TFRecords or ScenarioNet pickles / dataset folders: files, globs or directories (format found by content)")
    _add_window(p)
    p.add_argument("--out", required=True, help="cache directory")
    p.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 8)))
    p.add_argument("--shard", default="0/1", help="i/n: process every n-th unit starting at i (many machines)")
    p.add_argument("--ego", default="sdc", choices=["sdc", "tracks_to_predict"],
                   help="ego per sample: the SDC, or also every vehicle in tracks_to_predict")
    p.add_argument("--preset", default="cpu-small", help="feature sizes: cpu-small (N_ctx 64, N_m 256) or paper")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.add_argument("--records-per-unit", type=int, default=64, help="records per cache shard (default 64)")
    p.add_argument("--quiet", action="store_true")
    _add_ray(p)
    p.set_defaults(func=_cmd_preprocess)


def _cmd_preprocess(args) -> int:
    from flowplan.cli.preprocess import run_preprocess

    return run_preprocess(args)


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train the flow planner on a preprocessed cache",
                       description="AdamW + warm-up/cosine, gradient clipping, EMA, validation, best/last "
                                   "checkpoints, exact --resume; multi-GPU with torchrun.")
    p.add_argument("--config", default=None,
                   help="YAML run config: a file, or a shipped config's name (cpu-small, paper, consistency-cpu-small)")
    p.add_argument("--preset", default=None, help="model preset, overrides the config's (cpu-small | paper)")
    p.add_argument("--method", default=None, choices=FAMILIES,
                   help="what to train (default: the config's, else flow); diffusion serves ddpm-10/20 and ddim")
    p.add_argument("--init-from", default=None,
                   help="start the encoder (and dense head) from this checkpoint (path or shipped name), "
                        "e.g. cpu-small")
    p.add_argument("--init-scope", default="encoder", choices=("encoder", "all"),
                   help="with --init-from: the encoder and dense head (default), or every tensor of the same "
                        "name and shape (the consistency model from the diffusion model)")
    p.add_argument("--data", required=True, help="training cache (flowplan preprocess --out)")
    p.add_argument("--val", default=None, help="validation cache (default: 5%% held out of --data)")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoints/last.pt")
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:1 (default: cuda if available)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args) -> int:
    from flowplan.cli.train import run_train

    return run_train(args)


def _add_planner_options(p) -> None:
    p.add_argument("--backend", default="torch", choices=BACKENDS,
                   help="torch (eager), torch-graph (flow methods: encoder and velocity step as frozen TorchScript "
                        "graphs, traced once per shape) or onnx (onnxruntime, flow methods; a .pt checkpoint is "
                        "exported once into the user cache, ~/.cache/flowplan/onnx, or $FLOWPLAN_CACHE)")
    p.add_argument("--sampler", default=None, choices=("adaptive", "euler", "heun"),
                   help="default: the checkpoint's calibrated adaptive sampler (else adaptive, eta 0.1)")
    p.add_argument("--eta", type=float, default=None, help="adaptive step-size scale (paper eq. step_size)")
    p.add_argument("--steps", type=int, default=None, help="steps of euler / heun (default 5)")
    p.add_argument("--qp", default=None, help="QP preset replacing the method's refinement: default (two passes) | "
                   "fast (one pass) | paper (the paper's QP: one pass around the raw plan, its limits, no comfort term)")
    p.add_argument("--no-qp", action="store_true", help="no refinement at all (QP or guidance)")
    p.add_argument("--threads", type=int, default=None,
                   help="inference threads (torch default: all cores; onnx default: 1)")
    p.add_argument("--precision", default="auto", choices=("auto", "fp32", "bf16", "bf16-encoder", "bf16-gemm"),
                   help="torch backends: auto (default: bf16-gemm for paper-size networks on CPUs with AMX / "
                        "AVX512-BF16, else fp32); bf16 autocast of both networks or of the encoder only; bf16-gemm: "
                        "bf16-encoder, and the flow U-Net's convolutions as bf16 GEMMs on weights cast once (~1 %% "
                        "relative error in v). bf16 on a CPU without native bf16 is hundreds of times slower")
    p.add_argument("--device", default="cpu", help="torch backend: cpu, cuda, cuda:1")
    p.add_argument("--first-sample", default="mode", choices=("mode", "random"),
                   help="the first of the K samples starts at zero noise, the planner's best guess (default), "
                        "or is a random draw like the others (the paper's K = 1 protocol)")


def _add_plan(sub) -> None:
    p = sub.add_parser("plan", help="plan the SDC's trajectory and predict its neighbours (JSON, PNG)",
                       description="Encodes the scene once, draws K samples of the joint future with the "
                                   "chosen sampler, refines each ego plan with the QP and writes plan.json "
                                   "(world frame: ego plan before/after the QP, all samples, agent predictions, "
                                   "NFE, step sizes, QP status, per-stage timings). Without --index every "
                                   "scenario of PATH is planned and the JSON is a list.")
    p.add_argument("path", help="WOMD TFRecords or ScenarioNet pickles / dataset folders: files, globs or directories (format found by content)")
    p.add_argument("--checkpoint", default=None,
                   help="checkpoint (.pt), `flowplan export` directory or shipped model name (default: the "
                        "method's shipped model; `flowplan checkpoint list`)")
    p.add_argument("--method", default=None, choices=list(METHODS),
                   help="planning method (default: the checkpoint family's: flow-adaptive, ddpm-10, "
                        "consistency-guided, transformer)")
    p.add_argument("--index", type=int, default=None, help="0-based scenario index across the inputs")
    p.add_argument("--goal", default=None, help="x,y[,heading] in the world frame: replaces the recorded goal")
    p.add_argument("--route", default=None,
                   help="the route to follow: lanes:ID,ID,... (lane ids in driving order) or x,y;x,y;... (world "
                        "polyline; --route=-5,0;... when it starts negative); default: the lanes the log drives "
                        "(no --goal) or the lanes towards --goal")
    p.add_argument("--samples", type=int, default=1, help="K samples (default 1)")
    p.add_argument("--seed", type=int, default=0, help="sampler noise seed (same seed: identical plan)")
    p.add_argument("--out", required=True, help="plan.json")
    p.add_argument("--png", default=None, help="also draw the plan (one PNG per scenario)")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    _add_planner_options(p)
    p.set_defaults(func=_cmd_plan)


def _cmd_plan(args) -> int:
    from flowplan.cli.plan import run_plan

    return run_plan(args)


def _add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="choose the adaptive sampler's eta for a target mean NFE",
                       description="Bisection on eta over the first --samples samples of a validation cache "
                                   "(encoded once; same noise for every trial). --write stores the result in "
                                   "the checkpoint, which `plan`, `bench` and `export` then use.")
    p.add_argument("--checkpoint", required=True, help="flow checkpoint: path or shipped name")
    p.add_argument("--data", required=True, help="validation cache (flowplan preprocess --out)")
    p.add_argument("--target-nfe", type=float, default=5.0)
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--eps-min", type=float, default=0.01)
    p.add_argument("--write", action="store_true", help="store the calibrated sampler in the checkpoint")
    p.add_argument("--threads", type=int, default=None)
    p.set_defaults(func=_cmd_calibrate)


def _cmd_calibrate(args) -> int:
    from flowplan.cli.planning import run_calibrate

    return run_calibrate(args)


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export the encoder and the velocity step to ONNX",
                       description="Writes encoder.onnx, velocity.onnx (dynamic batch, opset 18) and meta.json "
                                   "(config, normalisation, sampler calibration, measured parity with eager "
                                   "PyTorch). Use the directory with `flowplan plan --backend onnx`.")
    p.add_argument("--checkpoint", required=True, help="flow checkpoint: path or shipped name")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args) -> int:
    from flowplan.cli.planning import run_export

    return run_export(args)


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="planner latency per stage: encoder, sampler, QP, total",
                       description="Times the full plan at K = 1 and K = --samples for each backend on the "
                                   "same weights and input (eager PyTorch is always included as the baseline). "
                                   "Without --checkpoint, seeded untrained weights of --preset are used (fine "
                                   "for timing) with Euler-5. With --online SCENES: per-tick latency along "
                                   "log-replayed drives, a cold call against the online planner on each "
                                   "backend, p50 / p90 / p99 per stage, with the plans' ADE and jerk.")
    p.add_argument("--preset", default="cpu-small", help="cpu-small | paper (ignored with --checkpoint)")
    p.add_argument("--checkpoint", default=None, help="path or shipped name (default: untrained --preset weights)")
    p.add_argument("--config", default=None,
                   help="without --checkpoint: untrained weights of this run config's model (a YAML file as "
                        "train takes, e.g. the paper preset with model.encoder.attention: full)")
    p.add_argument("--method", default=None, choices=list(METHODS),
                   help="planning method (default: the checkpoint family's default)")
    p.add_argument("--data", default=None, help="plan the first sample of this cache (default: a synthetic sample)")
    p.add_argument("--backend", default="torch,torch-graph,onnx", help="comma-separated: " + ", ".join(BACKENDS) + " (torch, eager, is always run: the speed-up baseline)")
    p.add_argument("--samples", type=int, default=6, help="K of the second row (default 6)")
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--sampler", default=None, choices=("adaptive", "euler", "heun"))
    p.add_argument("--eta", type=float, default=None)
    p.add_argument("--steps", type=int, default=None)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--precision", default="auto", choices=("auto", "fp32", "bf16", "bf16-encoder", "bf16-gemm"),
                   help="of the torch backends (auto: bf16-gemm for paper-size networks on CPUs with native bf16, "
                        "else fp32; bf16-gemm: bf16-encoder and the U-Net's convolutions as bf16 GEMMs)")
    p.add_argument("--device", default="cpu", help="of the torch backend (cuda: GPU latency)")
    p.add_argument("--online", nargs="+", default=None, metavar="SCENES",
                   help="time online ticks on these scenes (WOMD / ScenarioNet / SUMO files) instead")
    p.add_argument("--ticks", type=int, default=40, help="--online: ticks per scene (default 40)")
    p.add_argument("--scenes", type=int, default=5, help="--online: at most this many scenes (default 5)")
    p.add_argument("--json", default=None, help="also write the table as JSON")
    p.set_defaults(func=_cmd_bench)


def _cmd_bench(args) -> int:
    from flowplan.cli.planning import run_bench

    return run_bench(args)


def _add_evaluate(sub) -> None:
    p = sub.add_parser("evaluate", help="the paper's metrics and Tables I-V for a set of methods",
                       description="Plans every scene with every method (K samples, seeded), computes the "
                                   "metrics of docs/design.md section 5 per scene and writes DIR/metrics.json, "
                                   "metrics.csv and tables.md (interactive / non-interactive splits). Each method "
                                   "is saved when it finishes (DIR/methods/); a rerun resumes. Methods without a "
                                   "checkpoint are reported as missing.")
    p.add_argument("--data", nargs="+", required=True, help="sample caches and/or scene files (WOMD or ScenarioNet), globs, dirs")
    p.add_argument("--methods", default=None,
                   help=f"comma-separated from: {', '.join(METHODS)} (default: every method with a shipped model)")
    p.add_argument("--checkpoints", default=None,
                   help="family=PATH,... for the families flow, diffusion, consistency, transformer (default: the "
                        "shipped models)")
    p.add_argument("--samples", type=int, default=6, help="K (minADE/minFDE are reported at K = 1 and K)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-scenes", type=int, default=None)
    p.add_argument("--out", required=True)
    p.add_argument("--backend", default="torch", choices=BACKENDS,
                   help="inference backend of the flow methods (plans agree to ~1e-6 m; timings differ)")
    p.add_argument("--force", action="store_true", help="recompute methods already done")
    p.add_argument("--skip-bad", action="store_true")
    p.add_argument("--quiet", action="store_true")
    _add_ray(p)
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args) -> int:
    from flowplan.cli.evaluate import run_evaluate

    return run_evaluate(args)


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="generate, preprocess, plan, evaluate and draw: the one-command tour",
                       description="Generates a small SUMO set (kept between runs), preprocesses it, plans with "
                                   "the shipped checkpoint (--train: trains a cpu-small model first), evaluates "
                                   "every method, draws the paper's figures and writes OUT/report.md.")
    p.add_argument("--out", default="runs/demo")
    p.add_argument("--train", action="store_true",
                   help="train the cpu-small flow model and the three baselines from scratch first "
                        "(--train-steps each; about an hour on 2 cores at the default)")
    p.add_argument("--scenes", type=int, default=100, help="evaluation scenes (default 100)")
    p.add_argument("--train-scenes", type=int, default=2000)
    p.add_argument("--train-steps", type=int, default=1500)
    p.add_argument("--samples", type=int, default=6)
    p.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 8)))
    p.add_argument("--drive-scenes", type=int, default=5,
                   help="SUMO catalogue scenes of the closed-loop stage (0: skip it)")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args) -> int:
    from flowplan.demo import run_demo

    run_demo(args.out, train=args.train, scenes=args.scenes, train_scenes=args.train_scenes,
             train_steps=args.train_steps, samples=args.samples, workers=args.workers,
             drive_scenes=args.drive_scenes)
    return 0


def _add_drive(sub) -> None:
    p = sub.add_parser("drive", help="closed loop: methods drive in SUMO or WOMD log replay; nuPlan/Waymax metrics",
                       description="Every method drives every scene: --sim sumo (seeded catalogue scenes: unprotected "
                                   "left, merge, crosswalk, stop-and-go, signalised; SUMO's traffic reacts) or "
                                   "--sim replay (WOMD files; other agents replay the log or follow it with IDM). "
                                   "The planner replans every --replan-every steps; its plan is tracked on a "
                                   "kinematic bicycle. Each rollout is saved (DIR/rollouts/); a rerun resumes. "
                                   "Writes DIR/metrics.json and DIR/closed_loop.md.")
    p.add_argument("--sim", required=True, choices=["sumo", "replay"])
    p.add_argument("--methods", required=True, help=f"comma-separated from: {', '.join(METHODS)}")
    p.add_argument("--out", required=True)
    p.add_argument("--data", nargs="+", default=None, help="replay: scene files (WOMD or ScenarioNet), globs or directories")
    p.add_argument("--agents", default="log", choices=["log", "idm"], help="replay: log playback or IDM agents")
    p.add_argument("--goal", default="log", choices=["log", "route"],
                   help="replay: the logged pose 8 s ahead (the paper's) or an IDM driver's 8 s along the route")
    p.add_argument("--scenes", type=int, default=None, help="sumo: catalogue scenes (default 10); replay: at most")
    p.add_argument("--stride", type=int, default=1, help="replay: every stride-th scenario of the inputs")
    p.add_argument("--kinds", default=None, help="sumo: comma-separated catalogue kinds (default: all five)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ticks", type=int, default=80, help="steps driven (0.1 s each)")
    p.add_argument("--replan-every", type=int, default=1, help="steps between replans (1: 10 Hz)")
    p.add_argument("--samples", type=int, default=1, help="K samples per plan (the one nearest the goal is driven)")
    p.add_argument("--checkpoints", default=None, help="family=PATH,... (default: the shipped models)")
    p.add_argument("--backend", default="torch", choices=BACKENDS,
                   help="inference backend of the flow methods (torch-graph: frozen TorchScript graphs)")
    p.add_argument("--workers", type=int, default=1,
                   help="sumo: scenes driven in parallel, each in its own process (set OMP_NUM_THREADS=1 with > 1)")
    p.add_argument("--video", action="store_true", help="also write a GIF per rollout (DIR/videos/)")
    p.add_argument("--skip-bad", action="store_true")
    p.add_argument("--quiet", action="store_true")
    _add_ray(p)
    p.set_defaults(func=_cmd_drive)


def _cmd_drive(args) -> int:
    from flowplan.cli.drive import run_drive

    return run_drive(args)


def _add_checkpoint(sub) -> None:
    p = sub.add_parser("checkpoint", help="list the shipped models, show a checkpoint, upgrade an old one",
                       description="list: the models shipped with flowplan (usable by name). info PATH: what a "
                                   "checkpoint holds (method, preset, step, sampler calibration, feature layout). "
                                   "upgrade PATH --out NEW: rewrite an older checkpoint in the current format; "
                                   "--trust-pickle lets the full pickle loader read version-1 training checkpoints "
                                   "(it runs code named in the file: only for files you made).")
    p.add_argument("action", choices=("list", "info", "upgrade"))
    p.add_argument("path", nargs="?", default=None, help="checkpoint file, export directory or shipped name")
    p.add_argument("--out", default=None, help="upgrade: the new file")
    p.add_argument("--trust-pickle", action="store_true", help="upgrade: allow the unsafe loader (own files only)")
    p.set_defaults(func=_cmd_checkpoint)


def _cmd_checkpoint(args) -> int:
    from flowplan.cli.planning import run_checkpoint

    return run_checkpoint(args)


def _add_view(sub) -> None:
    p = sub.add_parser("view", help="web viewer of scenes, plans and closed-loop rollouts (local page or one HTML file)",
                       description="Serves a local page (127.0.0.1 by default) with the scene list, the map, agents, "
                                   "the ego's samples and plan before / after the QP, predictions, the goal, a time "
                                   "slider with real-time playback, and plots of speed, acceleration, jerk and yaw "
                                   "rate against the comfort bounds; --static writes the same page as one file that "
                                   "opens offline. docs/viewer.md")
    p.add_argument("paths", nargs="+", help="scenes (WOMD TFRecords, ScenarioNet pickles / folders), `flowplan plan` "
                                            "JSON, `flowplan drive` output folders or rollout .npz files")
    p.add_argument("--plans", action="append", default=None, metavar="PLAN.json",
                   help="`flowplan plan` output, matched to the scenes by scenario id (repeatable)")
    p.add_argument("--static", default=None, metavar="OUT.html", help="write one self-contained HTML file and exit")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8765, help="port (default 8765; 0 picks a free one)")
    p.add_argument("--limit", type=int, default=200, help="at most this many scenes, and this many rollouts (default 200)")
    p.add_argument("--checkpoint", default=None, help="plan every scene without a plan with this model (or --method)")
    p.add_argument("--method", default=None, choices=list(METHODS), help="plan every scene without a plan with this method")
    p.add_argument("--samples", type=int, default=6, help="K samples when planning here (default 6)")
    p.add_argument("--seed", type=int, default=0, help="sampler noise seed when planning here")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.add_argument("--log-requests", action="store_true", help="print every HTTP request")
    _add_window(p)
    _add_planner_options(p)
    p.set_defaults(func=_cmd_view)


def _cmd_view(args) -> int:
    from flowplan.cli.view import run_view

    return run_view(args)


_COMMANDS = [_add_inspect, _add_render, _add_convert, _add_generate, _add_preprocess, _add_train, _add_plan, _add_calibrate,
             _add_export, _add_bench, _add_evaluate, _add_drive, _add_view, _add_demo, _add_checkpoint]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flowplan", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"flowplan {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlowplanError as e:
        print(f"flowplan {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flowplan {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
