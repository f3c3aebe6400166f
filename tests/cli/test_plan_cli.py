"""``flowplan plan``: JSON and PNG per scenario, methods and checkpoints by name, errors."""

import json

import numpy as np

from conftest import shared_file
from flowplan.cli.main import main


def test_plan_cli_writes_json_list_and_png(tiny, tmp_path, capsys):
    out = tmp_path / "plans.json"
    rc = main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--samples", "2", "--out", str(out),
               "--png", str(tmp_path / "p.png")])
    assert rc == 0
    body = json.loads(out.read_text())
    assert isinstance(body, list) and len(body) == 8
    for key in ("scenario_id", "ego_plan_world", "ego_plan_unrefined_world", "agents_pred_world", "nfe",
                "qp_status", "timings_ms"):
        assert key in body[0]
    assert len(list(tmp_path.glob("p_*.png"))) == 8
    rc = main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--index", "1", "--goal", "10,2",
               "--out", str(out)])
    assert rc == 0 and isinstance(json.loads(out.read_text()), dict)
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--goal", "oops", "--out", str(out)]) == 2
    assert "--goal" in capsys.readouterr().err
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--index", "99", "--out", str(out)]) == 2


def test_plan_cli_methods_and_variants(tiny, tiny_checkpoints, tmp_path, capsys):
    out = tmp_path / "p.json"
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny_checkpoints["diffusion"]), "--index", "0",
                 "--method", "ddim", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["nfe"] == [4]
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny[0]), "--index", "0", "--method", "flow-euler-5",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["nfe"] == [5]
    assert main(["plan", str(tiny[2]), "--checkpoint", str(tiny_checkpoints["diffusion"]), "--index", "0",
                 "--method", "flow-euler-5", "--out", str(out)]) == 2
    assert "needs a flow one" in capsys.readouterr().err


def test_shipped_model_by_name_plans_a_real_womd_scenario(tmp_path):
    path = shared_file("motion_data_one_scenario.tfrecord")
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    assert main(["plan", str(path), "--checkpoint", "cpu-small", "--samples", "3", "--out", str(out),
                 "--png", str(png)]) == 0
    body = json.loads(out.read_text())
    assert np.asarray(body["ego_plan_world"]).shape == (80, 2)
    assert png.stat().st_size > 10_000


def test_plan_cli_route_from_points_or_lane_ids(tiny, tmp_path, capsys):
    """``--route``: a user's polyline or lane ids; route-spline follows it (on it after 3 s)."""
    out = tmp_path / "p.json"
    assert main(["plan", str(tiny[2]), "--method", "route-spline", "--index", "0", "--goal", "60,3",
                 "--route=-20,3;120,3", "--out", str(out)]) == 0
    ego = np.array(json.loads(out.read_text())["ego_plan_world"])
    np.testing.assert_allclose(ego[30:, 1], 3.0, atol=1e-6)
    assert main(["plan", str(tiny[2]), "--method", "route-spline", "--index", "0", "--goal", "60,-1.75",
                 "--route", "lanes:1", "--out", str(out)]) == 0
    ego = np.array(json.loads(out.read_text())["ego_plan_world"])
    np.testing.assert_allclose(ego[30:, 1], -1.75, atol=1e-5)
    assert main(["plan", str(tiny[2]), "--method", "route-spline", "--index", "0", "--route", "lanes:77",
                 "--out", str(out)]) == 2
    assert "77" in capsys.readouterr().err
    assert main(["plan", str(tiny[2]), "--method", "route-spline", "--route", "1,2", "--out", str(out)]) == 2
    assert "--route" in capsys.readouterr().err
