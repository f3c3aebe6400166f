"""``flowplan convert``: scenes between WOMD TFRecords and ScenarioNet datasets."""

from __future__ import annotations

from pathlib import Path

from flowplan.core.errors import FlowplanError
from flowplan.core.progress import progress
from flowplan.data.scenarionet import WindowConfig
from flowplan.data.scenarionet.encode import write_dataset
from flowplan.data.sources import ReadSummary, expand_sources, iter_source
from flowplan.data.womd.writer import write_scenarios


def run_convert(args) -> int:
    out = Path(args.out)
    if args.to == "womd" and out.is_dir():
        raise FlowplanError(f"--out {out}: --to womd writes one TFRecord file, not a directory")
    if args.to == "scenarionet" and out.exists() and not out.is_dir():
        raise FlowplanError(f"--out {out}: --to scenarionet writes a dataset folder; {out} is a file")
    sources = expand_sources(args.inputs)
    summary = ReadSummary()
    bar = progress(sum(s.count() for s in sources), "convert", "rec", disable=args.quiet)
    window = WindowConfig(stride=args.window_stride)

    def scenes():
        for src in sources:
            before = summary.records
            for rec in iter_source(src, skip_bad=args.skip_bad, summary=summary, window=window):
                bar.update(summary.records - before)
                before = summary.records
                yield rec.scenario
            bar.update(summary.records - before)

    if args.to == "womd":
        n = write_scenarios(out, scenes())
        where = str(out)
    else:
        n = len(write_dataset(scenes(), out, dataset=args.dataset))
        where = f"{out}/ (ScenarioNet dataset: {n} sd_*.pkl, dataset_summary.pkl, dataset_mapping.pkl)"
    bar.close()
    if n == 0:
        raise FlowplanError(f"no scenes converted ({summary.line()})")
    print(f"wrote {n} scenes to {where}; read {summary.line()}")
    for e in summary.errors:
        print(f"  skipped: {e}")
    return 0
