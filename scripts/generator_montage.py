"""Montage of six generated scenarios for docs/ (one per network kind plus a
left turn and an interaction), picked from a ``flowplan generate`` manifest.

    python scripts/generator_montage.py GENERATED_DIR docs/generator_montage.png
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from flowplan.data.sources import iter_scenario_records
from flowplan.viz.scene import montage


def pick(manifest: dict) -> list[dict]:
    entries = manifest["scenarios"]
    chosen: list[dict] = []

    def take(pred):
        for e in entries:
            if pred(e) and e not in chosen and not e["stationary"]:
                chosen.append(e)
                return

    for kind in ("grid", "spider", "random", "town"):
        take(lambda e, k=kind: e["kind"] == k and e["num_tracks"] >= 6)
    take(lambda e: "left_turn" in e["tags"])
    take(lambda e: e["interactive"])
    return chosen


def main(src: str, out: str) -> None:
    root = Path(src)
    chosen = pick(json.loads((root / "manifest.json").read_text()))
    want = {(e["shard"], e["record"]): e for e in chosen}
    found = {}
    for rec in iter_scenario_records(sorted(root.glob("scenarios-*.tfrecord"))):
        key = (rec.path.name, rec.index)
        if key in want:
            found[key] = rec.scenario
    scenarios = [found[(e["shard"], e["record"])] for e in chosen]
    titles = [f"{e['kind']}: {', '.join(e['tags'][:3]) or 'no tag'}" for e in chosen]
    montage(scenarios, out, titles=titles)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
