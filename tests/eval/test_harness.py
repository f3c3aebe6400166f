"""flowplan evaluate on a tiny model: tables written, missing methods named, resume."""

import json

import numpy as np
import pytest

from flowplan.cli.main import main
from flowplan.core.errors import FlowplanError
from flowplan.eval.harness import collision_curve, evaluate, summarise


def test_evaluate_writes_tables_and_resumes(tiny, tmp_path):
    ck, cache, tfrecord = tiny
    out = tmp_path / "ev"
    rep = evaluate([cache], ["flow-adaptive", "flow-euler-5", "ddim"], out, checkpoints={"flow": str(ck)},
                   samples=2, max_scenes=4)
    assert rep["scenes"] == 4
    assert rep["methods"]["ddim"]["status"] == "missing"
    tables = (out / "tables.md").read_text()
    for title in ("Table I:", "Table II:", "Table III:", "Table IV:", "Table V:", "ddim: no diffusion checkpoint given"):
        assert title in tables
    summary = rep["methods"]["flow-euler-5"]["summary"]["all"]
    assert summary["nfe"]["mean"] == 5.0 and summary["nfe"]["std"] == 0.0
    assert summary["minade_k"]["mean"] <= summary["minade_1"]["mean"] + 1e-9  # more samples never hurt minADE
    csv_lines = (out / "metrics.csv").read_text().splitlines()
    assert csv_lines[0].startswith("method,status,split,scenes") and len(csv_lines) == 1 + 3 + 3 + 1
    # resume: the finished methods are not recomputed (their files are kept byte for byte)
    before = (out / "methods" / "flow-euler-5.json").read_bytes()
    seen = []
    evaluate([cache], ["flow-euler-5"], out, checkpoints={"flow": str(ck)}, samples=2, max_scenes=4,
             progress=lambda m, n, skipped=False: seen.append((m, skipped)))
    assert seen == [("flow-euler-5", True)]
    assert (out / "methods" / "flow-euler-5.json").read_bytes() == before
    # ... unless the checkpoint at that path changed: then it is evaluated again
    import shutil

    ck2 = tmp_path / "replaced.pt"
    shutil.copy(ck, ck2)
    evaluate([cache], ["flow-euler-5"], out, checkpoints={"flow": str(ck2)}, samples=2, max_scenes=4)
    seen.clear()
    evaluate([cache], ["flow-euler-5"], out, checkpoints={"flow": str(ck2)}, samples=2, max_scenes=4,
             progress=lambda m, n, skipped=False: seen.append((m, skipped)))
    assert seen == [("flow-euler-5", True)]
    with ck2.open("ab") as f:
        f.write(b"\0")  # same path, other bytes
    seen.clear()
    evaluate([cache], ["flow-euler-5"], out, checkpoints={"flow": str(ck2)}, samples=2, max_scenes=4,
             progress=lambda m, n, skipped=False: seen.append((m, skipped)))
    assert seen == [("flow-euler-5", False)]
    # scenario files work as input too (the SDC of every scenario)
    rep2 = evaluate([tfrecord], ["flow-euler-5"], tmp_path / "ev2", checkpoints={"flow": str(ck)}, samples=1)
    assert rep2["scenes"] == 8


def test_evaluate_rejects_unknown_methods_and_missing_checkpoints(tiny, tmp_path):
    with pytest.raises(FlowplanError, match="unknown method"):
        evaluate([tiny[1]], ["flow-magic"], tmp_path, checkpoints={"flow": str(tiny[0])})
    with pytest.raises(FlowplanError, match="no such checkpoint"):
        evaluate([tiny[1]], ["flow-adaptive"], tmp_path, checkpoints={"flow": "/nope.pt"})


def test_summary_splits_and_collision_curve():
    rows = [{"interactive": True, "collision_step": 10, **{m: 1.0 for m in ("minade_1", "nfe")}},
            {"interactive": False, "collision_step": -1, **{m: 3.0 for m in ("minade_1", "nfe")}}]
    for r in rows:
        for m in ("minfde_1", "minade_k", "minfde_k", "angle_change", "path_length", "curvature", "collision",
                  "collision_box", "goal_error", "acc_violation", "omega_violation", "miss_3s", "miss_5s",
                  "miss_8s", "time_ms"):
            r[m] = np.nan if m == "miss_8s" else 0.0
    s = summarise(rows)
    assert s["interactive"]["minade_1"]["mean"] == 1.0 and s["non_interactive"]["minade_1"]["mean"] == 3.0
    assert s["all"]["minade_1"]["mean"] == 2.0 and s["all"]["minade_1"]["std"] == 1.0
    assert s["all"]["miss_8s"]["n"] == 0  # NaN (truth invalid) is left out, not counted as 0
    curve = collision_curve(rows)
    assert curve[9] == 0.0 and curve[10] == 50.0 and curve[-1] == 50.0


def test_evaluate_cli_on_the_shared_womd_files(tmp_path, capsys):
    from conftest import shared_file

    a = shared_file("motion_data_one_scenario.tfrecord")
    b = shared_file("womd_scenario_input.tfrecord")
    rc = main(["evaluate", "--data", str(a), str(b), "--methods", "flow-euler-5,ddim,transformer", "--samples", "2",
               "--checkpoints", f"transformer={tmp_path / 'none.pt'}", "--out", str(tmp_path), "--quiet"])
    assert rc == 0
    rep = json.loads((tmp_path / "metrics.json").read_text())
    assert rep["scenes"] == 2 and rep["methods"]["transformer"]["status"] == "missing"
    assert rep["methods"]["ddim"]["status"] == "done"  # the shipped diffusion checkpoint
    assert "Table V" in capsys.readouterr().out
