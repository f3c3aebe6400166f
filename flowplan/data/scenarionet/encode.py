"""Typed :class:`~flowplan.data.types.Scenario` -> ScenarioNet scenario dict and files.

The dict follows the WOMD-derived ScenarioNet layout (``docs/datasets.md``, "ScenarioNet"):
string ids, per-step state arrays (positions float64 so a round trip keeps
flowplan's float64 world coordinates exactly; the rest float32), map features
by MetaDrive type name, traffic lights keyed by lane id with one state name
per step, and the WOMD metadata (``current_time_index``, ``sdc_track_index``,
``tracks_to_predict``, ``objects_of_interest``). :func:`write_dataset` writes a
loadable ScenarioNet dataset folder: ``sd_<dataset>_<id>.pkl`` files plus
``dataset_summary.pkl`` and ``dataset_mapping.pkl``, every file atomically.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Iterable

import numpy as np

from flowplan.core.io import write_atomic
from flowplan.data.scenarionet.decode import LANE_TYPES, OBJECT_TYPES, ROAD_EDGE_TYPES, ROAD_LINE_TYPES
from flowplan.data.scenarionet.reader import MAPPING, SUMMARY
from flowplan.data.types import ObjectType, Scenario, SignalState

VERSION = "flowplan-scenarionet-1"
_OBJECT_NAMES = {ObjectType.VEHICLE: "VEHICLE", ObjectType.PEDESTRIAN: "PEDESTRIAN",
                 ObjectType.CYCLIST: "CYCLIST", ObjectType.OTHER: "OTHER", ObjectType.UNSET: "UNSET"}
assert all(OBJECT_TYPES[n] == t for t, n in _OBJECT_NAMES.items() if n != "UNSET")
_LANE_NAMES = {int(t): n for n, t in LANE_TYPES.items() if n != "LANE_SURFACE_UNSTRUCTURE"}
_LINE_NAMES = {int(t): n for n, t in ROAD_LINE_TYPES.items() if n != "ROAD_LINE_UNKNOWN"}
_EDGE_NAMES = {1: "ROAD_EDGE_BOUNDARY", 2: "ROAD_EDGE_MEDIAN", 0: "UNKNOWN"}
assert all(ROAD_EDGE_TYPES[n] == t for t, n in _EDGE_NAMES.items())
_SIGNAL_NAMES = {int(s): f"LANE_STATE_{s.name}" for s in SignalState}


def encode_scenarionet(s: Scenario, dataset: str = "flowplan", source_file: str = "") -> dict:
    """One scenario as a ScenarioNet dict (plain Python and numpy, picklable)."""
    t = s.num_steps
    tr = s.tracks
    ids = [str(int(i)) for i in tr.id]
    tracks = {}
    for a, key in enumerate(ids):
        v = tr.valid[a]
        typ = _OBJECT_NAMES[ObjectType(int(tr.object_type[a]))]
        tracks[key] = {
            "type": typ,
            "state": {
                "position": np.where(v[:, None], tr.xyz[a], 0.0).astype(np.float64),
                "length": np.where(v, tr.size[a, :, 0], 0).astype(np.float32),
                "width": np.where(v, tr.size[a, :, 1], 0).astype(np.float32),
                "height": np.where(v, tr.size[a, :, 2], 0).astype(np.float32),
                "heading": np.where(v, tr.heading[a], 0).astype(np.float32),
                "velocity": np.where(v[:, None], tr.velocity[a], 0).astype(np.float32),
                "valid": v.copy(),
            },
            "metadata": {"track_length": t, "type": typ, "object_id": key, "dataset": dataset},
        }
    m = s.map
    feats: dict[str, dict] = {}
    for i in range(len(m.lanes)):
        mph = float(m.lanes.speed_limit_mph[i])
        feats[str(int(m.lanes.feature_id[i]))] = {
            "type": _LANE_NAMES.get(int(m.lanes.type[i]), "LANE_UNKNOWN"),
            "polyline": m.lanes.polyline(i).copy(),
            "speed_limit_mph": mph, "speed_limit_kmh": mph * 1.609344,
            "interpolating": bool(m.lanes.interpolating[i]),
            "entry_lanes": [int(x) for x in m.lanes.entry_lanes[i]],
            "exit_lanes": [int(x) for x in m.lanes.exit_lanes[i]],
        }
    for kind, names in (("road_lines", _LINE_NAMES), ("road_edges", _EDGE_NAMES)):
        p = getattr(m, kind)
        for i in range(len(p)):
            feats[str(int(p.feature_id[i]))] = {"type": names.get(int(p.type[i]), "UNKNOWN"),
                                                "polyline": p.polyline(i).copy()}
    for kind, name in (("crosswalks", "CROSSWALK"), ("speed_bumps", "SPEED_BUMP"), ("driveways", "DRIVEWAY")):
        p = getattr(m, kind)
        for i in range(len(p)):
            feats[str(int(p.feature_id[i]))] = {"type": name, "polygon": p.polyline(i).copy()}
    for i in range(len(m.stop_signs)):
        feats[str(int(m.stop_signs.feature_id[i]))] = {
            "type": "STOP_SIGN", "position": m.stop_signs.position[i].copy(),
            "lane": [int(x) for x in m.stop_signs.lanes[i]]}

    lights: dict[str, dict] = {}
    sig = s.signals
    for lane in np.unique(sig.lane_id):
        sel = np.flatnonzero(sig.lane_id == lane)
        states: list = [None] * t
        for r in sel:
            states[int(sig.step[r])] = _SIGNAL_NAMES[int(sig.state[r])]
        key = str(int(lane))
        lights[key] = {"type": "TRAFFIC_LIGHT", "lane": int(lane), "stop_point": sig.stop_point[sel[0]].copy(),
                       "state": {"object_state": states},
                       "metadata": {"track_length": t, "type": "TRAFFIC_LIGHT", "object_id": key,
                                    "dataset": dataset}}
    sdc = ids[s.sdc_index]
    meta = {
        "id": s.scenario_id, "scenario_id": s.scenario_id, "dataset": dataset, "coordinate": "right-handed",
        "metadrive_processed": False, "ts": s.timestamps.astype(np.float64), "sdc_id": sdc,
        "source_file": source_file, "track_length": t, "current_time_index": int(s.current_time_index),
        "sdc_track_index": int(s.sdc_index), "objects_of_interest": [str(int(x)) for x in s.objects_of_interest],
        "tracks_to_predict": {
            ids[int(k)]: {"track_index": int(k), "track_id": ids[int(k)], "difficulty": int(d),
                          "object_type": _OBJECT_NAMES[ObjectType(int(tr.object_type[int(k)]))]}
            for k, d in zip(s.tracks_to_predict, s.tracks_to_predict_difficulty)},
    }
    return {"id": s.scenario_id, "version": VERSION, "length": t, "metadata": meta, "tracks": tracks,
            "dynamic_map_states": lights, "map_features": feats}


def file_name(scenario_id: str, dataset: str = "flowplan") -> str:
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in scenario_id)
    return f"sd_{dataset}_{safe}.pkl"


def write_dataset(scenarios: Iterable[Scenario], out: str | os.PathLike, dataset: str = "flowplan",
                  source_file: str = "") -> list[Path]:
    """Write a ScenarioNet dataset folder (scenario files + summary + mapping); returns the files."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary, mapping, files = {}, {}, []
    for s in scenarios:
        name = file_name(s.scenario_id, dataset)
        if name in mapping:
            raise ValueError(f"two scenarios map to the file name {name}")
        d = encode_scenarionet(s, dataset, source_file)
        write_atomic(out / name, pickle.dumps(d, protocol=4))
        summary[name] = {k: d["metadata"][k] for k in ("id", "scenario_id", "dataset", "sdc_id", "track_length",
                                                       "current_time_index")}
        mapping[name] = ""
        files.append(out / name)
    write_atomic(out / SUMMARY, pickle.dumps(summary, protocol=4))
    write_atomic(out / MAPPING, pickle.dumps(mapping, protocol=4))
    return files
