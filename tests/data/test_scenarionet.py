"""ScenarioNet pickles: both real variants (built in code), windows, type mapping,
the restricted unpickler against hostile and broken files, format detection,
WOMD <-> ScenarioNet round trips and the commands that read scenes."""

from __future__ import annotations

import dataclasses
import os
import pickle

import numpy as np
import pytest

from flowplan.core.errors import RecordError
from flowplan.data.scenarionet import WindowConfig, decode_scenarionet, read_pickle
from flowplan.data.scenarionet.decode import DecodeCounts, ScenarioNetError
from flowplan.data.scenarionet.encode import encode_scenarionet, write_dataset
from flowplan.data.scenarionet.safe_pickle import loads
from flowplan.data.sources import ReadSummary, detect_format, expand_sources, read_scenarios
from flowplan.data.types import LaneType, ObjectType, RoadEdgeType, RoadLineType, SignalState
from flowplan.data.womd import write_scenarios

from conftest import REPO, make_scenario

SHARED_SN = REPO.parent / "shared" / "data" / "scenarionet"


def sn_dict(steps=191, variant="nuscenes", current=None, dt=0.1, seed=0) -> dict:
    """A ScenarioNet scene like the real files: ``nuscenes`` (float64, float valid,
    (T, 1) sizes, 2-D list polylines, hex ids, no current index) or ``waymo``
    (float32, bool valid, (T,) sizes, (N, 3) polylines, decimal ids, lights)."""
    rng = np.random.default_rng(seed)
    f = np.float64 if variant == "nuscenes" else np.float32
    t = np.arange(steps) * dt
    tracks = {}
    kinds = ["VEHICLE", "VEHICLE", "PEDESTRIAN", "TRAFFIC_CONE", "CYCLIST", "UNSET"]
    for i, typ in enumerate(kinds):
        key = ("ego" if i == 0 else f"{rng.integers(1 << 60):x}") if variant == "nuscenes" else str(10 + i)
        speed = 8.0 if typ == "VEHICLE" else 1.0
        pos = np.stack([speed * t + 5 * i, np.full(steps, 1.75 * (i % 2)), np.zeros(steps)], -1)
        valid = np.ones(steps, bool)
        if i == 1:
            valid[:120] = False  # appears late: absent from the first window
        size = [np.full(steps, v) for v in (4.5, 1.9, 1.6)]
        if variant == "nuscenes":
            size = [s[:, None] for s in size]
        tracks[key] = {"type": typ, "state": {
            "position": (pos * valid[:, None]).astype(f), "heading": np.zeros(steps, f),
            "velocity": np.stack([np.full(steps, speed), np.zeros(steps)], -1).astype(f) * valid[:, None],
            "valid": valid.astype(f) if variant == "nuscenes" else valid,
            "length": size[0].astype(f), "width": size[1].astype(f), "height": size[2].astype(f)},
            "metadata": {"type": "vehicle.car" if typ == "VEHICLE" else typ.lower()}}
    sdc = next(iter(tracks))
    xs = np.arange(-20.0, 200.0, 2.0)
    lane_a, lane_b = ("a1b2", "c3d4") if variant == "nuscenes" else ("1", "2")
    feats = {
        lane_a: {"type": "LANE_SURFACE_STREET", "polyline": [[x, 0.0, 0.0] for x in xs], "exit_lanes": [lane_b],
                 "speed_limit_kmh": 50.0},
        lane_b: {"type": "LANE_SURFACE_UNSTRUCTURE", "polyline": np.stack([xs + 220, 0 * xs], 1),
                 "entry_lanes": [lane_a]},
        "b0" if variant == "nuscenes" else "3": {"type": "ROAD_LINE_BROKEN_SINGLE_WHITE",
                                               "polyline": np.stack([xs, 0 * xs + 1.75], 1).tolist()},
        "b1" if variant == "nuscenes" else "4": {"type": "ROAD_EDGE_SIDEWALK",
                                               "polygon": [[0, 4], [10, 4], [10, 6], [0, 6]]},
        "x0" if variant == "nuscenes" else "5": {"type": "CROSSWALK", "polygon": np.array([[30, -3, 0], [33, -3, 0],
                                                                                          [33, 3, 0], [30, 3, 0.]])},
        "s0" if variant == "nuscenes" else "6": {"type": "STOP_SIGN", "lane": [lane_a],
                                               "position": np.array([29, -2, 0.])},
        "z0" if variant == "nuscenes" else "7": {"type": "SOMETHING_NEW", "polyline": [[0, 0]]},
    }
    meta = {"ts": t.astype(f), "sdc_id": sdc, "coordinate": "right-handed", "dataset": variant,
            "scenario_id": f"scene-{seed}", "metadrive_processed": False}
    lights = {}
    if variant == "waymo":
        meta.update(current_time_index=current if current is not None else 0, sdc_track_index=0,
                    objects_of_interest=["11", "12"],
                    tracks_to_predict={"12": {"track_index": 2, "track_id": "12", "difficulty": 1,
                                              "object_type": "PEDESTRIAN"}})
        lights[lane_a] = {"type": "TRAFFIC_LIGHT", "lane": int(lane_a), "stop_point": np.array([28.0, 0, 0], f),
                          "state": {"object_state": ["LANE_STATE_GO" if k < 60 else "LANE_STATE_STOP"
                                                     for k in range(steps)]}}
    else:
        lights[lane_b] = {"type": "TRAFFIC_LIGHT", "lane": lane_b, "stop_point": None,
                          "state": {"object_state": [None] * 5 + ["TRAFFIC_LIGHT_RED"] * (steps - 5)}}
    return {"id": f"scene-{seed}", "version": "test", "length": steps, "metadata": meta, "tracks": tracks,
            "dynamic_map_states": lights, "map_features": feats}


@pytest.mark.parametrize("variant", ["nuscenes", "waymo"])
def test_both_variants_decode_into_valid_windows(variant):
    d = sn_dict(variant=variant)
    counts = DecodeCounts()
    scenes = decode_scenarionet(d, counts=counts)
    assert [s.scenario_id for s in scenes] == ["scene-0_t000", "scene-0_t080"]  # 191 steps, stride 80
    for s, start in zip(scenes, (0, 80)):
        s.validate()
        assert s.num_steps == 91 and s.current_time_index == 10
        assert s.timestamps[0] == pytest.approx(start * 0.1, abs=1e-5)
        sdc = s.tracks
        assert sdc.xyz[s.sdc_index, 0, 0] == pytest.approx(8.0 * start * 0.1, abs=1e-4)
        assert sdc.size.dtype == np.float32 and sdc.size[s.sdc_index, 0].tolist() == pytest.approx([4.5, 1.9, 1.6])
    # the late track is absent from the first window, present in the second; UNSET is skipped and counted
    assert scenes[0].tracks.num_agents == 4 and scenes[1].tracks.num_agents == 5
    assert counts.skipped["track_type_UNSET"] == 1 and counts.skipped["map_type_SOMETHING_NEW"] == 1
    types = scenes[1].tracks.object_type.tolist()
    assert types == [ObjectType.VEHICLE, ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.OTHER,
                     ObjectType.CYCLIST]
    m = scenes[0].map
    assert m.lanes.type.tolist() == [LaneType.SURFACE_STREET, LaneType.UNDEFINED]
    assert m.lanes.exit_lanes[0].tolist() == [m.lanes.feature_id[1]]
    assert m.lanes.entry_lanes[1].tolist() == [m.lanes.feature_id[0]]
    assert m.road_lines.type.tolist() == [RoadLineType.BROKEN_SINGLE_WHITE]
    assert m.road_lines.points[:, 2].tolist() == [0.0] * len(m.road_lines.points)  # 2-D polyline, z = 0
    assert m.road_edges.type.tolist() == [RoadEdgeType.BOUNDARY]
    edge = m.road_edges.polyline(0)
    assert len(edge) == 5 and edge[0].tolist() == edge[-1].tolist()  # sidewalk outline closed
    assert len(m.crosswalks) == 1 and len(m.stop_signs) == 1
    assert m.stop_signs.lanes[0].tolist() == [m.lanes.feature_id[0]]
    if variant == "nuscenes":
        assert m.lanes.speed_limit_mph[0] == pytest.approx(50 / 1.609344)
        # red from step 5 on, stop point at the start of the controlled lane
        sig = scenes[0].signals
        assert sig.step.min() == 5 and set(sig.state.tolist()) == {SignalState.STOP}
        assert sig.stop_point[0].tolist() == m.lanes.polyline(1)[0].tolist()
    else:
        sig = scenes[0].signals
        assert sig.at_step(59) == {1: SignalState.GO} and sig.at_step(60) == {1: SignalState.STOP}
        assert scenes[0].objects_of_interest.tolist() == [12]  # track 11 not in the first window
        assert scenes[0].tracks.id[scenes[0].tracks_to_predict].tolist() == [12]


def test_window_rule():
    w = WindowConfig()
    assert w.starts(191) == [0, 80] and w.starts(91) == [0] and w.starts(50) == [0] and w.starts(10) == []
    assert WindowConfig(stride=20).starts(131) == [0, 20, 40]
    # a 91-step scene with its current index is taken as it is, id unchanged
    s = decode_scenarionet(sn_dict(steps=91, variant="waymo", current=10))
    assert [x.scenario_id for x in s] == ["scene-0"] and s[0].current_time_index == 10
    short = decode_scenarionet(sn_dict(steps=50))
    assert len(short) == 1 and short[0].num_steps == 50 and short[0].current_time_index == 10
    with pytest.raises(ScenarioNetError, match="fewer than the 11"):
        decode_scenarionet(sn_dict(steps=8))
    many = decode_scenarionet(sn_dict(), WindowConfig(stride=25))
    assert [x.scenario_id[-4:] for x in many] == ["t000", "t025", "t050", "t075", "t100"]


def test_20hz_is_decimated_and_odd_rates_refused():
    s = decode_scenarionet(sn_dict(steps=382, dt=0.05))
    assert len(s) == 2 and np.allclose(np.diff(s[0].timestamps), 0.1)
    assert s[1].scenario_id.endswith("_t160")  # ids count steps of the original log
    with pytest.raises(ScenarioNetError, match="10 Hz"):
        decode_scenarionet(sn_dict(steps=200, dt=0.07))


def _write(path, obj, protocol=4):
    path.write_bytes(pickle.dumps(obj, protocol=protocol))
    return path


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_every_pickle_protocol_loads_with_the_allow_list(tmp_path, protocol):
    d = sn_dict(variant="waymo")
    d["metadata"]["number_summary"] = {"num_objects_each_type": __import__("collections").defaultdict(int, a=1),
                                       "types": {"VEHICLE"}, "frozen": frozenset({1})}
    scenes = read_pickle(_write(tmp_path / "sd_x.pkl", d, protocol))
    assert len(scenes) == 2


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_a_pickle_that_would_run_a_command_runs_nothing(tmp_path):
    marker = tmp_path / "pwned"
    bad = _write(tmp_path / "sd_evil.pkl", {"tracks": _Payload(marker), "map_features": {}, "metadata": {}})
    with pytest.raises(RecordError) as e:
        read_pickle(bad)
    assert not marker.exists()
    assert e.value.kind == "refused_global" and "posix.system" in str(e.value) or "os.system" in str(e.value)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("kind,data", [
    ("truncated", pickle.dumps(sn_dict(steps=20), protocol=4)[:5000]),
    ("not_pickle", b"\x80\x04" + bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8))),
    ("not_scenario", pickle.dumps([1, 2, 3])),
    ("not_scenario", pickle.dumps({"hello": np.zeros(3)})),
    ("invalid", pickle.dumps({"tracks": {"1": {"type": "VEHICLE", "state": {}}}, "map_features": {},
                              "metadata": {"sdc_id": "1"}, "length": 20})),
])
def test_broken_pickles_get_one_line_errors_and_are_counted(tmp_path, kind, data):
    f = tmp_path / "sd_bad.pkl"
    f.write_bytes(data)
    with pytest.raises(RecordError) as e:
        read_pickle(f)
    assert e.value.kind == kind and str(f) in str(e.value) and "\n" not in str(e.value)
    _write(tmp_path / "sd_good.pkl", sn_dict())
    summary = ReadSummary()
    got = list(read_scenarios([tmp_path], skip_bad=True, summary=summary))
    assert len(got) == 2 and summary.skipped == {kind: 1} and summary.records == 2


def test_dataset_folder_with_mapping_and_nested_folders(tmp_path):
    ds = tmp_path / "ds"
    for i, sub in enumerate(["ds_0", "ds_1"]):
        (ds / sub).mkdir(parents=True)
        _write(ds / sub / f"sd_{i}.pkl", sn_dict(seed=i))
    _write(ds / "dataset_mapping.pkl", {"sd_0.pkl": "ds_0", "sd_1.pkl": "ds_1"})
    _write(ds / "dataset_summary.pkl", {"sd_0.pkl": {}, "sd_1.pkl": {}})
    (ds / "ds_1" / "stray.pkl").write_bytes(b"not listed in the mapping: never read")
    src = expand_sources([ds])
    assert len(src) == 1 and src[0].format == "scenarionet" and src[0].count() == 2
    assert [s.scenario_id for s in read_scenarios([ds])] == ["scene-0_t000", "scene-0_t080", "scene-1_t000",
                                                             "scene-1_t080"]


def test_format_is_chosen_by_content(tmp_path, scenario):
    womd_as_pkl = tmp_path / "scenes.pkl"
    write_scenarios(womd_as_pkl, [scenario])
    sn_as_tfrecord = _write(tmp_path / "scene.tfrecord", sn_dict())
    assert detect_format(womd_as_pkl) == "womd" and detect_format(sn_as_tfrecord) == "scenarionet"
    assert [s.scenario_id for s in read_scenarios([womd_as_pkl])] == [scenario.scenario_id]
    assert len(list(read_scenarios([sn_as_tfrecord]))) == 2
    junk = tmp_path / "notes.txt"
    junk.write_text("hello, not a scene file")
    with pytest.raises(RecordError, match="neither a WOMD TFRecord nor a ScenarioNet pickle"):
        list(read_scenarios([junk]))


def _same_on_valid(a, b):
    """Every field equal; track states compared where valid (elsewhere they are meaningless)."""
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "tracks":
            v = x.valid
            assert np.array_equal(v, y.valid) and np.array_equal(x.id, y.id)
            assert np.array_equal(x.object_type, y.object_type)
            for n in ("xyz", "size", "heading", "velocity"):
                assert getattr(x, n).dtype == getattr(y, n).dtype
                assert np.array_equal(getattr(x, n)[v], getattr(y, n)[v]), n
        elif f.name == "signals":
            for t in range(a.num_steps):
                assert x.at_step(t) == y.at_step(t)
            assert np.array_equal(np.unique(x.stop_point, axis=0), np.unique(y.stop_point, axis=0))
        elif dataclasses.is_dataclass(x):
            _same_on_valid_map(x, y)
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


def _same_on_valid_map(x, y):
    for f in dataclasses.fields(x):
        p, q = getattr(x, f.name), getattr(y, f.name)
        if dataclasses.is_dataclass(p):
            _same_on_valid_map(p, q)
        else:
            assert p.dtype == q.dtype and np.array_equal(p, q), f.name


def test_womd_to_scenarionet_to_womd_keeps_every_field(tmp_path):
    scenes = [make_scenario(seed=i, num_agents=3 + i) for i in range(3)]
    write_scenarios(tmp_path / "in.tfrecord", scenes)
    write_dataset(read_scenarios([tmp_path / "in.tfrecord"]), tmp_path / "sn")
    write_scenarios(tmp_path / "back.tfrecord", read_scenarios([tmp_path / "sn"]))
    back = list(read_scenarios([tmp_path / "back.tfrecord"]))
    assert len(back) == 3
    for a, b in zip(scenes, back):
        _same_on_valid(a, b)


def test_encoded_dict_has_the_format_fields(scenario):
    d = encode_scenarionet(scenario)
    assert {"id", "version", "length", "metadata", "tracks", "dynamic_map_states", "map_features"} <= set(d)
    st = d["tracks"]["100"]["state"]
    assert st["position"].shape == (91, 3) and st["valid"].dtype == bool and st["length"].shape == (91,)
    assert d["metadata"]["sdc_id"] == "100" and d["metadata"]["current_time_index"] == 10
    assert {f["type"] for f in d["map_features"].values()} >= {"LANE_SURFACE_STREET", "ROAD_EDGE_BOUNDARY",
                                                              "CROSSWALK", "DRIVEWAY", "STOP_SIGN"}
    assert d["dynamic_map_states"]["1"]["state"]["object_state"][:1] == ["LANE_STATE_GO"]
    assert len(loads(pickle.dumps(d))["tracks"]) == scenario.tracks.num_agents


def _shared():
    files = sorted(SHARED_SN.glob("*.pkl")) if SHARED_SN.exists() else []
    if not files:
        pytest.skip(f"shared ScenarioNet files not present in {SHARED_SN}")
    return files


def test_shared_pickles_decode_and_round_trip_through_womd(tmp_path):
    files = _shared()
    scenes = list(read_scenarios(files))
    assert len(scenes) >= 2
    for s in scenes:
        assert s.num_steps == 91 and s.tracks.valid[s.sdc_index, s.current_time_index]
    write_scenarios(tmp_path / "sn.tfrecord", scenes)
    for a, b in zip(scenes, read_scenarios([tmp_path / "sn.tfrecord"])):
        _same_on_valid(a, b)


def test_commands_take_scenarionet_paths(tmp_path, capsys, tiny):
    from flowplan.cli.main import main

    sn = tmp_path / "sn"
    sn.mkdir()
    _write(sn / "sd_a.pkl", sn_dict(variant="nuscenes"))
    _write(sn / "sd_b.pkl", sn_dict(variant="waymo", seed=1))
    assert main(["inspect", str(sn)]) == 0
    out = capsys.readouterr().out
    assert "scene-0_t080" in out and "4 scenarios from 2 records in 2 files" in out
    assert main(["render", str(sn), "--index", "3", "--out", str(tmp_path / "r.png")]) == 0
    assert main(["plan", str(sn / "sd_a.pkl"), "--checkpoint", str(tiny[0]), "--index", "1",
                 "--out", str(tmp_path / "plan.json")]) == 0
    assert main(["convert", str(sn), "--to", "womd", "--out", str(tmp_path / "x.tfrecord"), "--quiet"]) == 0
    assert main(["convert", str(tmp_path / "x.tfrecord"), "--to", "scenarionet", "--out", str(tmp_path / "y"),
                 "--quiet"]) == 0
    assert (tmp_path / "y" / "dataset_mapping.pkl").exists()
    assert len(list(read_scenarios([tmp_path / "y"]))) == 4
    assert main(["preprocess", "--in", str(sn), "--out", str(tmp_path / "cache"), "--workers", "1",
                 "--quiet", "--records-per-unit", "1"]) == 0
    assert "4 samples in 2 shards" in capsys.readouterr().out


def test_shared_pickles_inspect_and_plan(tmp_path, capsys):
    files = _shared()
    from flowplan.cli.main import main

    assert main(["inspect", *map(str, files)]) == 0
    assert "scene-0061_t000" in capsys.readouterr().out
    assert main(["plan", str(files[0]), "--index", "0", "--out", str(tmp_path / "p.json")]) == 0


def test_a_vehicle_box_wider_than_long_is_swapped_and_counted(tmp_path):
    """The shared nuScenes file's ego is 1.73 m long and 4.08 m wide: a vehicle's long side lies
    along its heading, so such a box is read swapped, and the read says so; other types are kept."""
    d = sn_dict(steps=91)
    keys = list(d["tracks"])
    ego, ped = d["tracks"][keys[0]]["state"], d["tracks"][keys[2]]["state"]
    ego["length"], ego["width"] = ego["width"].copy(), ego["length"].copy()  # 1.9 long, 4.5 wide
    ped["length"], ped["width"] = np.full_like(ped["length"], 0.5), np.full_like(ped["width"], 0.8)
    counts = DecodeCounts()
    s = decode_scenarionet(d, WindowConfig(), counts)[0]
    np.testing.assert_allclose(s.tracks.size[s.sdc_index, 0, :2], [4.5, 1.9], rtol=1e-6)
    assert counts.repaired == {"vehicle_length_width_swapped": 1}
    ped_row = int(np.flatnonzero(s.tracks.object_type == ObjectType.PEDESTRIAN)[0])
    np.testing.assert_allclose(s.tracks.size[ped_row, 0, :2], [0.5, 0.8])
    _write(tmp_path / "sd_x.pkl", d)
    summary = ReadSummary()
    list(read_scenarios([tmp_path / "sd_x.pkl"], summary=summary))
    assert summary.repaired["vehicle_length_width_swapped"] == 1 and "repaired" in summary.line()


def test_shared_nuscenes_ego_is_longer_than_wide():
    files = [f for f in _shared() if "nuscenes" in f.name]
    if not files:
        pytest.skip("no shared nuScenes pickle")
    for s in read_scenarios(files):
        length, width = s.tracks.size[s.sdc_index, s.current_time_index, :2]
        assert length > width
