"""What the scene benchmarks share (bench_agent_reference, bench_goal_gap, bench_interaction): the
arguments that choose their scenes and where their result goes, and the scenes themselves."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Iterator

from flowplan.data.sources import read_scenarios
from flowplan.data.types import Scenario

RESULTS = Path(__file__).resolve().parent / "results"


def scene_parser(doc: str, result: str, scenes: int, stride: int) -> argparse.ArgumentParser:
    """A parser with --data, --scenes, --stride and --json (default ``results/RESULT``)."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("--data", nargs="+", required=True, help="WOMD / ScenarioNet scene files or folders")
    ap.add_argument("--scenes", type=int, default=scenes)
    ap.add_argument("--stride", type=int, default=stride, help="every stride-th scene of the inputs")
    ap.add_argument("--json", type=Path, default=RESULTS / result)
    return ap


def strided(paths, stride: int) -> Iterator[Scenario]:
    """Every ``stride``-th scene of ``paths``, in order."""
    for i, sc in enumerate(read_scenarios(paths)):
        if i % stride == 0:
            yield sc


def command(script: str, args: argparse.Namespace, extra: str = "") -> str:
    """The command line that reproduces a run (stored with its result)."""
    return f"python benchmarks/{script} --data {' '.join(args.data)} --scenes {args.scenes} --stride {args.stride}{extra}"
