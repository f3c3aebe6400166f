"""``flowplan evaluate``: methods x scenes -> metrics.json, metrics.csv, tables.md."""

from __future__ import annotations

from pathlib import Path

from flowplan.errors import FlowplanError

CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"


def default_checkpoints() -> dict[str, str]:
    """The shipped checkpoints that exist: flow, and the baselines' {family}-cpu-small.pt."""
    out = {"flow": str(CHECKPOINTS / "cpu-small.pt")}
    for fam in ("diffusion", "consistency", "transformer"):
        p = CHECKPOINTS / f"{fam}-cpu-small.pt"
        if p.exists():
            out[fam] = str(p)
    return out


def parse_checkpoints(text: str | None) -> dict[str, str]:
    out = default_checkpoints()
    if not text:
        return out
    for part in text.split(","):
        if "=" not in part:
            raise FlowplanError(f"--checkpoints {part!r}: expected family=PATH")
        k, v = part.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def run_evaluate(args) -> int:
    from tqdm import tqdm

    from flowplan.eval.harness import evaluate

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if args.samples < 1:
        raise FlowplanError("--samples must be >= 1")
    bars = []

    def progress(method, total, skipped=False):
        if skipped:
            print(f"{method}: already done (resumed)")
            return None
        bar = tqdm(total=total, desc=method, unit="scene", disable=args.quiet)
        bars.append(bar)
        return lambda: bar.update(1)

    report = evaluate(args.data, methods, args.out, checkpoints=parse_checkpoints(args.checkpoints),
                      samples=args.samples, seed=args.seed, max_scenes=args.max_scenes, skip_bad=args.skip_bad,
                      force=args.force, progress=progress)
    for b in bars:
        b.close()
    print((Path(args.out) / "tables.md").read_text())
    if report.get("skipped"):
        print("skipped scenes: " + ", ".join(f"{k} {v}" for k, v in report["skipped"].items()))
    print(f"wrote {args.out}/metrics.json, metrics.csv, tables.md")
    return 0
