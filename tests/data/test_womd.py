import dataclasses

import numpy as np
import pytest

from conftest import make_scenario, shared_file
from flowplan.data.types import Scenario
from flowplan.data.womd import ReadSummary, encode_scenario, read_scenarios, write_scenarios
from flowplan.data.womd import schema
from flowplan.data.womd.decode import decode_scenario
from womd_reference import decode_scenario_reference
from flowplan.data.womd.reader import expand_paths
from flowplan.data.womd.tfrecord import TFRecordWriter, frame, iter_records
from flowplan.data.womd.writer import _field
from flowplan.core.errors import InputPathError, RecordError


def assert_same(a, b, valid=None, path="scenario"):
    """Field-by-field equality; track values compared at valid steps only."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), path
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), valid, f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, (path, a.dtype, b.dtype, a.shape, b.shape)
        if valid is not None and path.startswith("scenario.tracks.") and a.ndim >= 2:
            a, b = a[valid], b[valid]
        np.testing.assert_array_equal(a, b, err_msg=path)
    else:
        assert a == b, path


def test_round_trip_writer_reader(tmp_path):
    scenarios = [make_scenario(seed=i, num_agents=3 + i) for i in range(3)]
    path = tmp_path / "shard.tfrecord"
    assert write_scenarios(path, scenarios) == 3
    back = list(read_scenarios(path))
    assert len(back) == 3
    for s, b in zip(scenarios, back):
        assert_same(s, b, valid=s.tracks.valid)
    # invalid steps are stored as 'valid: false' only and read back as zeros
    assert (back[0].tracks.xyz[~back[0].tracks.valid] == 0).all()


def test_written_bytes_parse_with_the_full_schema(scenario):
    """What the writer emits is a standard Scenario message (not only our view)."""
    msg = schema.Scenario.FromString(encode_scenario(scenario))
    assert msg.scenario_id == scenario.scenario_id
    assert len(msg.tracks) == scenario.tracks.num_agents
    assert len(msg.tracks[0].states) == scenario.num_steps
    assert msg.tracks[0].states[3].center_x == scenario.tracks.xyz[0, 3, 0]
    assert not msg.tracks[-1].states[0].valid
    assert sum(f.WhichOneof("feature_data") == "lane" for f in msg.map_features) == 2
    assert len(msg.dynamic_map_states) == scenario.num_steps
    assert msg.dynamic_map_states[0].lane_states[0].state == 6
    # canonical order: re-serialising the parsed message gives the same bytes
    assert msg.SerializeToString() == encode_scenario(scenario)


def test_large_offsets_survive(tmp_path):
    s = make_scenario(offset=(1e6, -2e6))
    (b,) = list(read_scenarios(_write(tmp_path, [encode_scenario(s)])))
    assert_same(s, b, valid=s.tracks.valid)


def test_fast_decoder_equals_reference_on_real_files():
    for name in ("motion_data_one_scenario.tfrecord", "womd_scenario_input.tfrecord"):
        (_, data), = list(iter_records(shared_file(name)))
        fast, info = decode_scenario(data)
        assert_same(fast, decode_scenario_reference(data))
        assert info.unknown_map_features == 0


def test_real_file_known_counts():
    (s,) = list(read_scenarios(shared_file("motion_data_one_scenario.tfrecord")))
    assert s.scenario_id == "637f20cafde22ff8"
    assert s.num_steps == 91 and s.current_time_index == 10
    assert s.tracks.num_agents == 83 and s.sdc_index == 82
    assert np.bincount(s.tracks.object_type, minlength=5).tolist() == [0, 70, 10, 3, 0]
    assert s.map.counts() == {"lane": 199, "road_line": 59, "road_edge": 28, "stop_sign": 8,
                              "crosswalk": 4, "speed_bump": 3, "driveway": 0}
    assert len(s.signals) == 1092
    assert s.tracks_to_predict.tolist() == [72, 43, 42]
    assert s.tracks.valid[s.sdc_index].all()
    np.testing.assert_allclose(s.timestamps[1] - s.timestamps[0], 0.1, atol=1e-3)


def test_real_file_rewrite_is_lossless_at_valid_states(tmp_path):
    (s,) = list(read_scenarios(shared_file("womd_scenario_input.tfrecord")))
    (b,) = list(read_scenarios(_write(tmp_path, [encode_scenario(s)])))
    assert_same(s, b, valid=s.tracks.valid)


# ------------------------------------------------------------------ bad input


def _write(tmp_path, payloads, name="bad.tfrecord"):
    path = tmp_path / name
    with TFRecordWriter(path) as w:
        for p in payloads:
            w.write(p)
    return path


def _read_error(path) -> RecordError:
    with pytest.raises(RecordError) as e:
        list(read_scenarios(path))
    assert str(path) in str(e.value)
    return e.value


def _replace(s: Scenario, **tracks_changes) -> Scenario:
    return dataclasses.replace(s, tracks=dataclasses.replace(s.tracks, **tracks_changes))


def test_nan_in_valid_state(tmp_path, scenario):
    xyz = scenario.tracks.xyz.copy()
    xyz[2, 30, 0] = np.nan
    path = _write(tmp_path, [encode_scenario(scenario), encode_scenario(_replace(scenario, xyz=xyz))])
    e = _read_error(path)
    assert e.kind == "invalid" and e.index == 1 and "NaN/inf" in e.reason and "track index 2" in e.reason


def test_inf_in_invalid_state_is_fine(tmp_path, scenario):
    vel = scenario.tracks.velocity.copy()
    vel[-1, 0] = np.inf  # agent -1 is invalid at step 0
    assert len(list(read_scenarios(_write(tmp_path, [encode_scenario(_replace(scenario, velocity=vel))])))) == 1


def test_sdc_index_out_of_range(tmp_path, scenario):
    e = _read_error(_write(tmp_path, [encode_scenario(dataclasses.replace(scenario, sdc_index=99))]))
    assert e.kind == "invalid" and "sdc_index 99" in e.reason


def test_zero_tracks(tmp_path, scenario):
    msg = schema.Scenario.FromString(encode_scenario(scenario))
    del msg.tracks[:]
    e = _read_error(_write(tmp_path, [msg.SerializeToString()]))
    assert e.kind == "invalid" and "zero tracks" in e.reason


def test_empty_map(tmp_path, scenario):
    msg = schema.Scenario.FromString(encode_scenario(scenario))
    del msg.map_features[:]
    e = _read_error(_write(tmp_path, [msg.SerializeToString()]))
    assert e.kind == "invalid" and "empty map" in e.reason


def test_track_with_wrong_number_of_states(tmp_path, scenario):
    msg = schema.Scenario.FromString(encode_scenario(scenario))
    del msg.tracks[1].states[5:]
    e = _read_error(_write(tmp_path, [msg.SerializeToString()]))
    assert "track index 1 has 5 states" in e.reason


def test_payload_that_is_not_a_scenario(tmp_path):
    e = _read_error(_write(tmp_path, [b"\xff\xff\xff\xff garbage"]))
    assert e.kind == "not_scenario"
    e = _read_error(_write(tmp_path, [b""], name="empty_record.tfrecord"))
    assert e.kind == "not_scenario"


def test_tf_example_payload(tmp_path):
    fake_example = _field(1, _field(1, _field(1, b"state/x") + _field(2, b"")))
    e = _read_error(_write(tmp_path, [fake_example]))
    assert e.kind == "tf_example" and "tf.Example" in e.reason


def test_unknown_map_feature_kind_is_skipped_and_counted(tmp_path, scenario):
    future_kind = _field(8, schema.MapFeature(id=777).SerializeToString() + _field(11, b"\x08\x01"))
    path = _write(tmp_path, [encode_scenario(scenario) + future_kind])
    summary = ReadSummary()
    (s,) = list(read_scenarios(path, summary=summary))
    assert s.map.num_features == scenario.map.num_features
    assert summary.unknown_map_features == 1


def test_skip_bad_counts_every_class(tmp_path, scenario):
    good = encode_scenario(scenario)
    nan = scenario.tracks.xyz.copy()
    nan[0, 50, 1] = np.inf
    records = frame(good) + frame(b"\xff\xff") + frame(encode_scenario(_replace(scenario, xyz=nan)))
    bad_crc = bytearray(frame(good))
    bad_crc[100] ^= 1
    (tmp_path / "a.tfrecord").write_bytes(records + bytes(bad_crc) + frame(good))
    (tmp_path / "b.tfrecord").write_bytes(frame(good) + frame(good)[:50])  # truncated
    (tmp_path / "c.tfrecord").write_bytes(b"")
    summary = ReadSummary()
    got = list(read_scenarios(tmp_path, skip_bad=True, summary=summary))
    assert len(got) == 3
    assert dict(summary.skipped) == {"not_scenario": 1, "invalid": 1, "data_crc": 1, "truncated": 1,
                                     "empty_file": 1}
    assert summary.files == 3
    assert any("a.tfrecord: record 3: data CRC mismatch" in e for e in summary.errors)


def test_expand_paths(tmp_path, scenario):
    for name in ("b.tfrecord", "a.tfrecord-00000-of-00002", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in expand_paths([tmp_path])] == ["a.tfrecord-00000-of-00002", "b.tfrecord"]
    assert [p.name for p in expand_paths([str(tmp_path / "*.tfrecord")])] == ["b.tfrecord"]
    with pytest.raises(InputPathError):
        expand_paths([tmp_path / "missing.tfrecord"])
    with pytest.raises(InputPathError):
        expand_paths([str(tmp_path / "*.nothing")])


def test_streaming_does_not_read_ahead(tmp_path, scenario):
    path = _write(tmp_path, [encode_scenario(scenario)] * 3 + [b"\xff"])
    it = read_scenarios(path)
    assert next(it).scenario_id == scenario.scenario_id  # a later bad record does not matter yet


def _same(a, b):
    import dataclasses

    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if dataclasses.is_dataclass(x):
            _same(x, y)
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), f.name
        else:
            assert x == y, f.name


def test_bulk_paths_and_their_fallbacks_equal_the_reference(scenario):
    """Regular records take the numpy scan of raw tracks and merged map points; a
    record that breaks what the scan relies on is decoded by the view path, and
    both equal the one-attribute-at-a-time reference."""
    from flowplan.data.womd import decode as D

    regular = encode_scenario(scenario)
    v = schema.ScenarioBulk.FromString(regular)
    assert D._bulk_tracks(list(v.tracks), scenario.num_steps) is not None
    assert D._bulk_map(v) is not None and D._bulk_signals(v) is not None
    _same(D.decode_scenario(regular)[0], decode_scenario_reference(regular))

    msg = schema.Scenario.FromString(regular)
    msg.tracks[1].states[3].ClearField("center_z")          # a state of another layout
    msg.tracks[2].ClearField("object_type")                 # a track without its type field
    msg.map_features[0].lane.polyline[2].ClearField("z")    # a point missing a coordinate
    msg.dynamic_map_states[5].lane_states[0].ClearField("stop_point")
    odd = msg.SerializeToString()
    v = schema.ScenarioBulk.FromString(odd)
    assert D._bulk_tracks(list(v.tracks), scenario.num_steps) is None
    assert D._bulk_map(v) is None and D._bulk_signals(v) is None
    _same(D.decode_scenario(odd)[0], decode_scenario_reference(odd))

    msg = schema.Scenario.FromString(regular)
    msg.dynamic_map_states[6].lane_states[0].ClearField("state")  # caught by the merged totals only
    odd = msg.SerializeToString()
    assert D._bulk_signals(schema.ScenarioBulk.FromString(odd)) is None
    _same(D.decode_scenario(odd)[0], decode_scenario_reference(odd))

    msg = schema.Scenario.FromString(regular)
    msg.tracks[0].id = -7                                   # a 10-byte varint id
    del msg.tracks[1].states[-1]                            # a track one state short: the view path's error
    with pytest.raises(D.NotAScenarioError, match="track index 1 has 90 states"):
        D.decode_scenario(msg.SerializeToString())
    del msg.tracks[1]
    s = D.decode_scenario(msg.SerializeToString())[0]
    assert s.tracks.id[0] == -7
