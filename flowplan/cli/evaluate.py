"""``flowplan evaluate``: methods x scenes -> metrics.json, metrics.csv, tables.md."""

from __future__ import annotations

from pathlib import Path

from flowplan.cli.preprocess import ray_config
from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress as progress_bar
from flowplan.eval.harness import default_checkpoints, evaluate
from flowplan.core.methods import FAMILIES
from flowplan.planner.registry import shipped_methods


def parse_checkpoints(text: str | None) -> dict[str, str]:
    """``family=PATH_OR_NAME,...`` -> {family: checkpoint}; families not named keep their shipped model."""
    out = default_checkpoints()
    if not text:
        return out
    for part in text.split(","):
        if "=" not in part:
            raise FlowplanError(f"--checkpoints {part!r}: expected family=PATH")
        k, v = (x.strip() for x in part.split("=", 1))
        if k not in FAMILIES:
            raise FlowplanError(f"--checkpoints {k!r}: a family, one of {', '.join(FAMILIES)}")
        out[k] = v
    return out


def run_evaluate(args) -> int:
    text = args.methods or ",".join(shipped_methods())
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if args.samples < 1:
        raise FlowplanError("--samples must be >= 1")
    bars = []

    def progress(method, total, skipped=False):
        if skipped:
            print(f"{method}: already done (resumed)")
            return None
        bar = progress_bar(total, method, "scene", disable=args.quiet)
        bars.append(bar)
        return lambda: bar.update(1)

    report = evaluate(args.data, methods, args.out, checkpoints=parse_checkpoints(args.checkpoints),
                      samples=args.samples, seed=args.seed, max_scenes=args.max_scenes, skip_bad=args.skip_bad,
                      force=args.force, progress=progress, backend=args.backend, ray=ray_config(args))
    for b in bars:
        b.close()
    print((Path(args.out) / "tables.md").read_text())
    if report.get("skipped"):
        print("skipped scenes: " + ", ".join(f"{k} {v}" for k, v in report["skipped"].items()))
    print(f"wrote {args.out}/metrics.json, metrics.csv, tables.md")
    return 0
