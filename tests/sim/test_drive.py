"""flowplan drive: files per (scene, method), a resumed run redoes only what is missing,
the tables name every method, bad arguments get one line."""

from __future__ import annotations

import json
import os

import numpy as np

from flowplan.cli.main import main
from flowplan.data.womd import write_scenarios
from flowplan.sim.drive import DriveConfig, drive

from roads import road_scene


def _scenes(tmp_path):
    path = tmp_path / "scenes.tfrecord"
    write_scenarios(path, [road_scene(agents=[(25.0, 0.0, 5.0, 1)], seed_id="a"),
                           road_scene(agents=[(-20.0, 0.0, 9.0, 1)], ego_speed=6.0, seed_id="b"),
                           road_scene(seed_id="c")])
    return path


def test_drive_writes_tables_and_resumes(tmp_path):
    data = _scenes(tmp_path)
    cfg = DriveConfig(sim="replay", methods=("idm", "constant-velocity", "log"), out=tmp_path / "out",
                      data=(str(data),), agents="idm", ticks=12)
    report = drive(cfg, progress=False)
    files = sorted((tmp_path / "out" / "rollouts" / "replay-idm").glob("*/*.npz"))
    assert len(files) == 9
    md = (tmp_path / "out" / "closed_loop.md").read_text()
    assert "score" in md.splitlines()[6] and all(f"| {m} |" in md for m in cfg.methods)
    assert report["summary"]["log"]["rollouts"] == 3 and report["summary"]["log"]["log_divergence_m"] == 0.0
    stamps = {f: os.stat(f).st_mtime_ns for f in files}
    files[0].unlink()  # as if killed before that rollout was written
    again = drive(cfg, progress=False)
    assert len(list((tmp_path / "out" / "rollouts" / "replay-idm").glob("*/*.npz"))) == 9
    assert all(os.stat(f).st_mtime_ns == s for f, s in stamps.items() if f != files[0])
    def no_timing(summary):
        return {m: {k: v for k, v in s.items() if "latency" not in k} for m, s in summary.items()}

    assert no_timing(again["summary"]) == no_timing(report["summary"])  # seeded: the redone rollout is the same
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(doc["groups"]) == {"replay-idm"}
    assert np.isfinite(doc["groups"]["replay-idm"]["summary"]["idm"]["score"])


def test_drive_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["drive", "--sim", "replay", "--methods", "bogus", "--data", "x", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bogus" in err
    assert main(["drive", "--sim", "replay", "--methods", "idm", "--out", str(tmp_path)]) == 2
    assert "--data" in capsys.readouterr().err
    assert main(["drive", "--sim", "replay", "--methods", "idm", "--data", "x", "--out", str(tmp_path),
                 "--ticks", "0"]) == 2
    assert "--ticks" in capsys.readouterr().err
