"""``flowplan calibrate``, ``flowplan export``, ``flowplan bench`` and ``flowplan checkpoint``."""

from __future__ import annotations

import itertools
import json
import tempfile
from pathlib import Path

from flowplan.checkpoint import load_checkpoint, resolve, shipped, upgrade_checkpoint
from flowplan.cli.plan import sampler_from_args
from flowplan.core.errors import FlowplanError
from flowplan.core.io import write_atomic
from flowplan.core.methods import BACKENDS
from flowplan.core.machine import cpu_info, native_bf16
from flowplan.core.progress import progress
from flowplan.data.sources import read_scenarios
from flowplan.bench.latency import (ONLINE_MODES, bench, bench_online, format_online, format_table,
                                    untrained_checkpoint)
from flowplan.export import export_onnx
from flowplan.model.config import load_run_config
from flowplan.planner import SamplerConfig, build_planner
from flowplan.planner.calibrate import calibrate_eta, write_calibration


def run_calibrate(args) -> int:
    ck = load_checkpoint(args.checkpoint)
    # a checkpoint trained without goals is calibrated as it plans: from the route alone
    goal = not ck.run.train.augment.goal_free
    planner = build_planner("flow-adaptive-noqp" if goal else "flow-adaptive-route-only", ck, threads=args.threads,
                            qp=None)

    def show(eta, nfe):
        print(f"  eta {eta:.4g}: mean NFE {nfe:.2f}", flush=True)

    print(f"calibrating eta for mean NFE {args.target_nfe} on {args.data} ({args.samples} samples at most)")
    cal = calibrate_eta(planner, args.data, args.target_nfe, samples=args.samples, eps_min=args.eps_min,
                        progress=show, goal=goal)
    print(f"eta = {cal.eta:.4g} gives mean NFE {cal.mean_nfe:.2f} on {cal.samples} samples")
    if args.write:
        path = write_calibration(resolve(args.checkpoint), cal)
        print(f"stored in {path}")
    return 0


def run_export(args) -> int:
    out = export_onnx(args.checkpoint, args.out)
    meta = json.loads((Path(out) / "meta.json").read_text())
    par = meta.get("parity", {})
    print(f"wrote {out}/encoder.onnx, velocity.onnx, meta.json; parity with eager PyTorch: "
          f"max |dc| {par.get('c', float('nan')):.2e}, |dv| {par.get('v', float('nan')):.2e}, "
          f"|dlog_sigma| {par.get('log_sigma', float('nan')):.2e}")
    return 0


def run_bench(args) -> int:
    backends = tuple(b.strip() for b in args.backend.split(",") if b.strip())
    bad = set(backends) - set(BACKENDS)
    if bad:
        raise FlowplanError(f"--backend: unknown {', '.join(sorted(bad))} ({', '.join(BACKENDS)})")
    if "torch-compile" in backends and args.precision == "auto":
        if not native_bf16():
            raise FlowplanError(f"--backend torch-compile compiles the bf16 U-Net, and this CPU ({cpu_info()['model']}) "
                                "has no native bf16 (AMX or AVX512-BF16): leave torch-compile out, or force it with "
                                "--precision bf16-gemm")
        args.precision = "bf16-gemm"
    if "torch-compile" in backends and args.precision != "bf16-gemm":
        raise FlowplanError("--backend torch-compile compiles the bf16 U-Net: add --precision bf16-gemm")
    if "torch" not in backends:
        backends = ("torch", *backends)  # the baseline of the speed-up
    if args.samples < 1 or args.repeats < 1:
        raise FlowplanError("--samples and --repeats must be >= 1")
    if args.online:
        return _bench_online(args, backends)
    ks = len({1, args.samples})
    bar = progress(len(backends) * ks * args.repeats, "bench", "plan", leave=False)
    model, args.preset = _untrained_model(args)
    res = bench(args.preset, checkpoint=args.checkpoint, backends=backends, samples=args.samples,
                repeats=args.repeats, sampler=sampler_from_args(args), threads=args.threads,
                precision=args.precision, device=args.device, data=args.data, variant=args.method,
                model=model, progress=lambda: bar.update(1))
    bar.close()
    return _report(format_table(res), res, args.json)


def _untrained_model(args):
    """(the model config of untrained weights or None, the preset) from --config / --preset."""
    if args.config is None:
        return None, args.preset
    if args.checkpoint is not None:
        raise FlowplanError("--config gives the model of untrained weights: not with --checkpoint")
    run = load_run_config(args.config)
    return run.model, run.preset


def _report(table: str, res: dict, path: str | None) -> int:
    print(table)
    if path:
        write_atomic(path, json.dumps(res, indent=1))
        print(f"wrote {path}")
    return 0


def _bench_online(args, backends) -> int:
    if args.ticks < 4 or args.scenes < 1:
        raise FlowplanError("--ticks must be >= 4 and --scenes >= 1")
    modes = tuple(m for m in ONLINE_MODES if m[1] in backends or not m[2])
    scenes = list(itertools.islice(read_scenarios(args.online), args.scenes))
    model, preset = _untrained_model(args)
    ck = args.checkpoint or ("cpu-small" if preset == "cpu-small" and model is None else None)
    with tempfile.TemporaryDirectory(prefix="flowplan-bench-") as tmp:
        sampler = sampler_from_args(args)
        if ck is None:  # the paper preset ships no weights: time seeded random ones, as the cold bench does
            ck = untrained_checkpoint(preset, Path(tmp) / f"{preset}-untrained.pt", model=model)
            sampler = sampler or SamplerConfig(method="euler", steps=5)
            print(f"{args.config or preset}: seeded untrained weights, {sampler.method}"
                  f"{'-' + str(sampler.steps) if sampler.method == 'euler' else ''} -- the latency columns hold, "
                  "the quality columns (ADE, jerk) do not")
        return _run_online(args, backends, modes, scenes, ck, sampler)


def _run_online(args, backends, modes, scenes, ck, sampler) -> int:
    if args.precision == "bf16" and "torch-graph" in backends:
        raise FlowplanError("--online --precision bf16 runs on --backend torch; torch-graph takes fp32, "
                           "bf16-encoder or bf16-gemm")
    bar = progress(len(scenes) * args.ticks * len(modes), "bench", "plan", leave=False)
    res = bench_online(scenes, checkpoint=ck, method=args.method, ticks=args.ticks, samples=args.samples,
                       threads=args.threads, modes=modes, device=args.device, precision=args.precision,
                       sampler=sampler, progress=lambda: bar.update(1))
    bar.close()
    return _report(format_online(res), res, args.json)


def run_checkpoint(args) -> int:
    if args.action == "list":
        for name, path in sorted(shipped().items()):
            ck = load_checkpoint(path)
            print(f"{name:24s} {ck.method:12s} step {ck.step}  {path}")
        return 0
    if not args.path:
        raise FlowplanError(f"checkpoint {args.action}: give a checkpoint path or name")
    if args.action == "info":
        ck = load_checkpoint(args.path)
        m = ck.meta
        info = {"source": ck.source, "kind": ck.kind, "method": ck.method, "preset": ck.preset, "step": ck.step,
                "best_val": m.get("best_val"), "sampler": ck.sampler, "calibration": m.get("calibration"),
                "features": m["features"], "written_by": m.get("flowplan")}
        print(json.dumps(info, indent=1))
        return 0
    if not args.out:
        raise FlowplanError("checkpoint upgrade: --out is required")
    out = upgrade_checkpoint(args.path, args.out, trust_pickle=args.trust_pickle)
    print(f"wrote {out}")
    return 0
