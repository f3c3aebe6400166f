"""``flowplan calibrate``, ``flowplan export`` and ``flowplan bench``."""

from __future__ import annotations

import json
from pathlib import Path

from flowplan.errors import FlowplanError


def run_calibrate(args) -> int:
    from flowplan.planner import FlowPlanner
    from flowplan.planner.calibrate import calibrate_eta, write_calibration

    planner = FlowPlanner.from_checkpoint(args.checkpoint, qp=None, threads=args.threads)

    def show(eta, nfe):
        print(f"  eta {eta:.4g}: mean NFE {nfe:.2f}", flush=True)

    print(f"calibrating eta for mean NFE {args.target_nfe} on {args.data} ({args.samples} samples at most)")
    cal = calibrate_eta(planner, args.data, args.target_nfe, samples=args.samples, eps_min=args.eps_min,
                        progress=show)
    print(f"eta = {cal.eta:.4g} gives mean NFE {cal.mean_nfe:.2f} on {cal.samples} samples")
    if args.write:
        write_calibration(args.checkpoint, cal)
        print(f"stored in {args.checkpoint}")
    return 0


def run_export(args) -> int:
    from flowplan.export import export_onnx

    out = export_onnx(args.checkpoint, args.out)
    meta = json.loads((Path(out) / "meta.json").read_text())
    par = meta.get("parity", {})
    print(f"wrote {out}/encoder.onnx, velocity.onnx, meta.json; parity with eager PyTorch: "
          f"max |dc| {par.get('c', float('nan')):.2e}, |dv| {par.get('v', float('nan')):.2e}, "
          f"|dlog_sigma| {par.get('log_sigma', float('nan')):.2e}")
    return 0


def run_bench(args) -> int:
    from tqdm import tqdm

    from flowplan.cli.plan import sampler_from_args
    from flowplan.planner.bench import bench, format_table

    backends = tuple(b.strip() for b in args.backend.split(",") if b.strip())
    bad = set(backends) - {"torch", "onnx"}
    if bad:
        raise FlowplanError(f"--backend: unknown {', '.join(sorted(bad))} (torch, onnx)")
    if "torch" not in backends:
        backends = ("torch", *backends)  # the baseline of the speed-up
    if args.samples < 1 or args.repeats < 1:
        raise FlowplanError("--samples and --repeats must be >= 1")
    ks = len({1, args.samples})
    bar = tqdm(total=len(backends) * ks * args.repeats, desc="bench", unit="plan", leave=False)
    res = bench(args.preset, checkpoint=args.checkpoint, backends=backends, samples=args.samples,
                repeats=args.repeats, sampler=sampler_from_args(args), threads=args.threads,
                precision=args.precision, device=args.device, data=args.data, variant=args.variant,
                progress=lambda: bar.update(1))
    bar.close()
    print(format_table(res))
    if args.json:
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(res, indent=1))
        print(f"wrote {p}")
    return 0
