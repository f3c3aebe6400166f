import json
import subprocess
import sys

import pytest

from conftest import SHARED_WOMD, make_scenario, shared_file
from flowplan.cli.main import main
from flowplan.data.womd import write_scenarios


@pytest.fixture
def shard(tmp_path):
    path = tmp_path / "two.tfrecord"
    write_scenarios(path, [make_scenario(seed=1), make_scenario(seed=2, num_agents=6)])
    return path


def test_inspect_table_and_total(shard, capsys):
    assert main(["inspect", str(shard)]) == 0
    out = capsys.readouterr().out
    assert "synthetic-1" in out and "synthetic-2" in out
    assert "total: 2 scenarios from 2 records in 1 files" in out


def test_inspect_json(shard, capsys):
    assert main(["inspect", "--json", str(shard)]) == 0
    doc = json.loads(capsys.readouterr().out)
    first = doc["scenarios"][0]
    assert first["tracks_by_type"] == {"vehicle": 3, "pedestrian": 1, "cyclist": 0, "other": 0}
    assert first["map_features"]["crosswalk"] == 1 and first["traffic_lights"]
    assert first["sdc_valid_now"] and first["file"].endswith("two.tfrecord") and first["record"] == 0
    assert doc["total"]["scenarios"] == 2


def test_inspect_shared_files_lists_both_scenarios(capsys):
    shared_file("motion_data_one_example.tfrecord")
    rc = main(["inspect", *sorted(str(p) for p in SHARED_WOMD.glob("*.tfrecord"))])
    out = capsys.readouterr().out
    assert "637f20cafde22ff8" in out and "ee519cf571686d19" in out
    assert "motion_data_one_example.tfrecord: not a scene file: tf.Example format" in out
    assert rc == 1  # one input was not a scene file


def test_bad_input_is_one_line_and_exit_2(tmp_path, shard, capsys):
    bad = tmp_path / "bad.tfrecord"
    data = bytearray(shard.read_bytes())
    data[200] ^= 0xFF
    bad.write_bytes(bytes(data))
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.tfrecord: record 0: data CRC mismatch" in err
    assert main(["inspect", "--skip-bad", str(bad)]) == 0
    assert "1 skipped (data_crc: 1)" in capsys.readouterr().out


def test_missing_path(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "nope.tfrecord")]) == 2
    assert "no such file or directory" in capsys.readouterr().err


def test_render_writes_png(tmp_path, shard):
    out = tmp_path / "scene.png"
    assert main(["render", str(shard), "--index", "1", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["render", str(shard), "--id", "synthetic-1", "--out", str(out)]) == 0


def test_render_index_out_of_range(tmp_path, shard, capsys):
    assert main(["render", str(shard), "--index", "5", "--out", str(tmp_path / "x.png")]) == 2
    assert "index 5 out of range (2 scenarios)" in capsys.readouterr().err


def test_console_script_entry_point(shard):
    r = subprocess.run([sys.executable, "-m", "flowplan.cli.main", "inspect", str(shard)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "synthetic-2" in r.stdout
