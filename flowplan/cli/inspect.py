"""``flowplan inspect``: what is in a set of scene files (WOMD TFRecords, ScenarioNet pickles)."""

from __future__ import annotations

import json
import sys
from collections import Counter

import numpy as np

from flowplan.data.types import ObjectType, Scenario
from flowplan.data.sources import ReadSummary, Source, expand_sources, iter_source
from flowplan.core.errors import RecordError

_KINDS = ("lane", "road_line", "road_edge", "stop_sign", "crosswalk", "speed_bump", "driveway")


def scenario_info(s: Scenario) -> dict:
    """The per-scenario facts ``inspect`` reports, as plain JSON-able values."""
    types = Counter(ObjectType(int(t)).name.lower() for t in s.tracks.object_type)
    sdc_valid = s.tracks.valid[s.sdc_index]
    return {
        "scenario_id": s.scenario_id,
        "duration_s": round(s.duration_s, 3),
        "num_steps": s.num_steps,
        "current_time_index": s.current_time_index,
        "tracks": s.tracks.num_agents,
        "tracks_by_type": {t.name.lower(): types.get(t.name.lower(), 0) for t in ObjectType if t != ObjectType.UNSET}
        | ({"unset": types["unset"]} if types.get("unset") else {}),
        "map_features": s.map.counts(),
        "map_points": int(sum(len(getattr(s.map, k).points) for k in
                              ("lanes", "road_lines", "road_edges", "crosswalks", "speed_bumps", "driveways"))),
        "sdc_index": s.sdc_index,
        "sdc_valid_now": bool(sdc_valid[s.current_time_index]),
        "sdc_valid_steps": int(sdc_valid.sum()),
        "traffic_lights": bool(len(s.signals)),
        "signal_lanes": int(len(np.unique(s.signals.lane_id))),
        "tracks_to_predict": int(s.tracks_to_predict.size),
        "interactive": s.is_interactive,
    }


def _row(info: dict, where: str) -> str:
    t = info["tracks_by_type"]
    m = info["map_features"]
    return (f"{info['scenario_id']:<22} {info['duration_s']:>5.1f}s {info['tracks']:>4} "
            f"{t.get('vehicle', 0):>4}/{t.get('pedestrian', 0):<3}/{t.get('cyclist', 0):<2}/{t.get('other', 0):<2} "
            + " ".join(f"{m[k]:>4}" for k in _KINDS)
            + f" {info['sdc_index']:>4} {'yes' if info['sdc_valid_now'] else 'NO':>4}{info['sdc_valid_steps']:>4}"
            f" {'yes' if info['traffic_lights'] else 'no':>3}  {where}")


_HEADER = (f"{'scenario':<22} {'dur':>6} {'trk':>4} {'veh/ped/cyc/oth':<16}"
           + " ".join(f"{k[:4]:>4}" for k in ("lane", "line", "edge", "stop", "xwlk", "bump", "dway"))
           + f" {'sdc':>4} {'now':>4}{'ok':>4} {'tl':>3}  file:record")


def run_inspect(paths, *, as_json: bool = False, skip_bad: bool = False, out=None, window=None) -> int:
    out = out or sys.stdout
    summary = ReadSummary()
    infos = []
    totals_types: Counter = Counter()
    totals_map: Counter = Counter()
    with_lights = 0
    if not as_json:
        print(_HEADER, file=out)
    format_errors: list[str] = []
    for rec in _records(paths, skip_bad, summary, format_errors, out if not as_json else None, window):
        info = scenario_info(rec.scenario)
        info["file"], info["record"] = str(rec.path), rec.index
        infos.append(info)
        totals_types.update(info["tracks_by_type"])
        totals_map.update(info["map_features"])
        with_lights += info["traffic_lights"]
        if not as_json:
            print(_row(info, f"{rec.path.name}:{rec.index}"), file=out)
    total = {
        "scenarios": summary.scenarios,
        "files_not_scenario": format_errors,
        "tracks_by_type": dict(totals_types),
        "map_features": {k: totals_map.get(k, 0) for k in _KINDS},
        "with_traffic_lights": with_lights,
        "read": summary.as_dict(),
    }
    if as_json:
        json.dump({"scenarios": infos, "total": total}, out, indent=1)
        out.write("\n")
    else:
        print(f"total: {summary.line()}", file=out)
        print("  tracks: " + ", ".join(f"{k} {v}" for k, v in totals_types.items()), file=out)
        print("  map:    " + ", ".join(f"{k} {totals_map.get(k, 0)}" for k in _KINDS), file=out)
        print(f"  traffic lights in {with_lights} of {summary.scenarios} scenarios", file=out)
        for e in summary.errors:
            print(f"  skipped: {e}", file=out)
    if format_errors or (summary.skipped and not summary.scenarios):
        return 1
    return 0


#: Errors at record 0 (or of a whole pickle) that mean "this file is not a scene
#: file": inspect reports them and goes on with the other files.
FILE_FORMAT_KINDS = {"tf_example", "empty_file", "length_crc", "not_scenario", "not_pickle", "unknown_format",
                     "refused_global"}


def _records(paths, skip_bad, summary, format_errors, out, window=None):
    for source in expand_sources(paths):
        # one unit per file, so that a bad file is reported and the others still read
        for unit in ([source] if not source.files else
                     [Source(f, source.format, (f,)) for f in source.files]):
            try:
                yield from iter_source(unit, skip_bad=skip_bad, summary=summary, **({'window': window} if window else {}))
            except RecordError as e:
                if e.index not in (0, None) or e.kind not in FILE_FORMAT_KINDS:
                    raise
                format_errors.append(str(e))
                if out is not None:
                    print(f"{'-':<22} {unit.path.name}: not a scene file: {e.reason}", file=out)
