"""The ``flowplan`` command. Handlers are thin: they parse arguments, call
library functions and print. A :class:`~flowplan.errors.FlowplanError` (bad
input, bad configuration) becomes one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import os
import sys

from flowplan import __version__
from flowplan.errors import FlowplanError


def _add_inspect(sub) -> None:
    p = sub.add_parser("inspect", help="summarise WOMD Scenario files (ids, tracks, map, signals)",
                       description="Per scenario: id, duration, tracks by type, map features by kind, SDC "
                                   "index and validity, traffic-light presence; then a total.")
    p.add_argument("paths", nargs="+", help="TFRecord files, globs or directories")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.set_defaults(func=_cmd_inspect)


def _cmd_inspect(args) -> int:
    from flowplan.cli.inspect import run_inspect

    return run_inspect(args.paths, as_json=args.json, skip_bad=args.skip_bad)


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="draw one scenario to a PNG",
                       description="Map, all tracks (past solid, future dashed), SDC highlighted in red.")
    p.add_argument("path", help="TFRecord file, glob or directory")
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
    p.set_defaults(func=_cmd_generate)


def _cmd_generate(args) -> int:
    from flowplan.cli.generate import run_generate

    return run_generate(args)


def _add_preprocess(sub) -> None:
    p = sub.add_parser("preprocess", help="scenarios -> sharded, memory-mapped sample cache (resumable)",
                       description="Ego-frame samples as DESIGN.md section 2 defines them, written as cache "
                                   "shards atomically; a rerun skips finished shards. Fits normalisation "
                                   "statistics (stats.json) over the cache.")
    p.add_argument("--in", dest="inputs", nargs="+", required=True, help="TFRecord files, globs or directories")
    p.add_argument("--out", required=True, help="cache directory")
    p.add_argument("--workers", type=int, default=max(1, min(os.cpu_count() or 1, 8)))
    p.add_argument("--shard", default="0/1", help="i/n: process every n-th unit starting at i (many machines)")
    p.add_argument("--ego", default="sdc", choices=["sdc", "tracks_to_predict"],
                   help="ego per sample: the SDC, or also every vehicle in tracks_to_predict")
    p.add_argument("--preset", default="cpu-small", help="feature sizes: cpu-small (N_ctx 64, N_m 256) or paper")
    p.add_argument("--skip-bad", action="store_true", help="skip and count bad records instead of failing")
    p.add_argument("--records-per-unit", type=int, default=64, help="records per cache shard (default 64)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_preprocess)


def _cmd_preprocess(args) -> int:
    from flowplan.cli.preprocess import run_preprocess

    return run_preprocess(args)


def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train the flow planner on a preprocessed cache",
                       description="AdamW + warm-up/cosine, gradient clipping, EMA, validation, best/last "
                                   "checkpoints, exact --resume; multi-GPU with torchrun.")
    p.add_argument("--config", default=None, help="YAML run config (configs/cpu-small.yaml, configs/paper.yaml)")
    p.add_argument("--preset", default=None, help="model preset, overrides the config's (cpu-small | paper)")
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


_COMMANDS = [_add_inspect, _add_render, _add_generate, _add_preprocess, _add_train]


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
