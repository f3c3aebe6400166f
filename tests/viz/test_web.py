"""The web viewer's data and server: items in the local frame with nulls for invalid states,
plans and rollouts, plan matching, the self-contained page (parseable, offline, script-safe),
the served routes, the CLI. The page in a real browser: test_browser.py."""

from __future__ import annotations

import json
import re
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from flowplan.cli.main import main
from flowplan.core.errors import FlowplanError
from flowplan.data.womd import write_scenarios
from flowplan.core.comfort import comfort_signals
from flowplan.eval.metrics import min_ade_fde
from flowplan.planner.registry import build_planner
from flowplan.sim.replay import ReplaySim
from flowplan.sim.rollout import rollout
from flowplan.viz.web.collect import collect, read_plans
from flowplan.viz.web.document import dumps, rollout_item, scene_item, split_of
from flowplan.viz.web.page import static_html
from flowplan.viz.web.server import ViewerServer

from conftest import make_scenario


def _plan(tiny, sc, k=3):
    return build_planner("flow-adaptive", tiny[0]).plan(sc, num_samples=k, seed=1).to_json()


def test_scene_item_is_local_with_nulls_for_invalid_states(scenario):
    it = scene_item(scenario, source="x.tfrecord:0")
    now, sdc = scenario.current_time_index, scenario.sdc_index
    origin = scenario.tracks.xyz[sdc, now, :2]
    assert it["origin"] == pytest.approx(origin.tolist(), abs=1e-3)
    ego = next(a for a in it["agents"] if a["sdc"])
    assert ego["x"][now] == 0.0 and ego["y"][now] == 0.0
    late = it["agents"][-1]  # valid from step 5 on
    assert late["x"][:5] == [None] * 5 and late["x"][5] == pytest.approx(
        scenario.tracks.xyz[-1, 5, 0] - origin[0], abs=0.006)
    assert len(it["map"]["lanes"]) == 2 and len(it["map"]["lanes"][0]) == 2 * len(scenario.map.lanes.polyline(0))
    assert it["map"]["road_line_types"] == [1] and len(it["map"]["stop_signs"]) == 1
    assert [s[0][2] for s in (it["signals"][0], it["signals"][50])] == [6, 4]  # GO, then STOP
    assert set(it["tags"]) >= {"interactive", "lights", "stop-signs", "crosswalks", "pedestrians"}
    assert len(it["plots"]["log"]["speed"]) == scenario.num_steps and it["plan"] is None
    json.loads(dumps(it))  # valid JSON, no NaN


def test_plan_item_and_metrics(tiny, scenario):
    plan = _plan(tiny, scenario)
    it = scene_item(scenario, source="x", plan=plan)
    p, origin = it["plan"], np.asarray(it["origin"])
    samples = np.asarray(plan["ego_samples_world"])
    assert len(p["samples"]) == 3 and len(p["samples"][0]) == 2 * samples.shape[1]
    assert np.allclose(np.asarray(p["samples"][1]).reshape(-1, 2), samples[1] - origin, atol=0.006)
    assert p["nfe"] == plan["nfe"] and len(p["step_sizes"]) == 3
    assert all(abs(sum(s) - 1.0) < 1e-3 for s in p["step_sizes"])  # each sampler run covers flow time [0, 1]
    now, sel = scenario.current_time_index, plan["selected_sample"]
    truth = scenario.tracks.xyz[0, now + 1: now + 81, :2]
    ade, fde = min_ade_fde(samples[sel:sel + 1], truth)
    assert it["metrics"]["ade"] == pytest.approx(ade, abs=1e-3) and it["metrics"]["fde"] == pytest.approx(fde, abs=1e-3)
    path = np.vstack([scenario.tracks.xyz[0, now, :2], samples[sel]])
    want = comfort_signals(path, heading0=float(scenario.tracks.heading[0, now]))["speed"]
    assert np.allclose(p["plots"]["plan"]["speed"], want, atol=1e-3) and p["plots"]["plan"]["t0"] == 1.0


def test_rollout_item():
    sc = make_scenario(seed=1)
    r = rollout(ReplaySim(sc), build_planner("constant-velocity"))
    it = rollout_item(r, name="synthetic-1 · constant-velocity", source="a.npz")
    assert it["kind"] == "rollout" and it["num_steps"] == r.num_steps == 81
    assert it["ego"]["x"][0] == 0.0 and len(it["ticks"]["plan"]) == 80
    assert np.allclose(np.asarray(it["ticks"]["plan"][3]).reshape(-1, 2), r.plan_xy[3] - r.ego_xy[0], atol=0.006)
    assert it["metrics"]["status"] == "ok" and 0.0 <= it["metrics"]["score"] <= 1.0
    json.loads(dumps(it))


@pytest.mark.parametrize("path,want", [
    ("data/training.tfrecord-00001-of-01000", "training"),
    ("x/validation_interactive.tfrecord-00000-of-00150", "validation_interactive"),
    ("womd/testing/part.tfrecord", "testing"), ("runs/val/s.tfrecord", "validation"),
    ("runs/demo/data/scenarios-0000.tfrecord", "-")])
def test_split_of(path, want):
    assert split_of(path) == want


@pytest.fixture
def inputs(tmp_path, tiny):
    """Two scenes in a TFRecord, a plan of the first as JSON, one rollout folder."""
    scenes = [make_scenario(seed=1), make_scenario(seed=2)]
    write_scenarios(tmp_path / "scenes.tfrecord", scenes)
    (tmp_path / "plan.json").write_text(json.dumps(_plan(tiny, scenes[0], k=2)))
    r = rollout(ReplaySim(scenes[1]), build_planner("constant-velocity"))
    r.save(tmp_path / "drive" / "rollouts" / "replay-log" / "synthetic-2" / "constant-velocity.npz")
    return tmp_path


def test_collect_matches_plans_and_finds_rollouts(inputs, capsys):
    entries = collect([inputs / "scenes.tfrecord", inputs / "plan.json", inputs / "drive"])
    kinds = [e.summary["kind"] for e in entries]
    assert kinds == ["scene", "scene", "rollout"]
    assert entries[0].item()["plan"] is not None and entries[1].item()["plan"] is None
    assert "ade" in entries[0].summary["metrics"] and "score" in entries[2].summary["metrics"]
    assert entries[2].summary["id"] == "synthetic-2 · constant-velocity"
    drive = entries[2].item()  # its scene is among the inputs: drawn on that map, signals per tick
    assert len(drive["map"]["lanes"]) == 2 and len(drive["signals"]) == drive["num_steps"]
    assert drive["signals"][0][0][2] == 6 and drive["signals"][40][0][2] == 4  # scene steps 10 and 50
    alone = collect([inputs / "drive"])[0].item()
    assert "map" not in alone and len(alone["lanes"]["points"]) > 0  # without it: the lane points
    assert len(collect([inputs / "scenes.tfrecord"], limit=1)) == 1
    assert "the first 1 scenes" in capsys.readouterr().out
    with pytest.raises(FlowplanError, match="need the scenes"):
        collect([inputs / "plan.json"])
    other = make_scenario(seed=7)
    write_scenarios(inputs / "other.tfrecord", [other])
    collect([inputs / "other.tfrecord"], plans=[inputs / "plan.json"])
    assert "match no scene" in capsys.readouterr().out


def test_read_plans_names_the_file(tmp_path):
    bad = tmp_path / "p.json"
    bad.write_text("{not json")
    with pytest.raises(FlowplanError, match="p.json: cannot read plans"):
        read_plans(bad)
    bad.write_text(json.dumps([{"scenario_id": "a"}]))
    with pytest.raises(FlowplanError, match="entry 0 is not a flowplan plan"):
        read_plans(bad)


def _embedded(html: str) -> dict:
    m = re.search(r'<script id="flowplan-data" type="application/json">(.*?)</script>', html, re.S)
    return json.loads(m.group(1))


def test_static_page_stores_a_replayed_scene_map_once(inputs):
    r = rollout(ReplaySim(make_scenario(seed=2)), build_planner("goal-spline"))
    r.save(inputs / "drive" / "rollouts" / "replay-log" / "synthetic-2" / "goal-spline.npz")
    doc = _embedded(static_html(collect([inputs / "scenes.tfrecord", inputs / "drive"])))
    drives = [i for i in doc["items"] if i["kind"] == "rollout"]
    assert len(drives) == 2 and len(doc["maps"]) == 1 and all("map" not in i for i in drives)
    assert {i["map_ref"] for i in drives} == set(doc["maps"]) and len(doc["maps"][drives[0]["map_ref"]]["lanes"]) == 2


def test_static_page_is_self_contained_and_script_safe(inputs):
    sc = make_scenario(seed=3)
    sc = type(sc)(**{**sc.__dict__, "scenario_id": "evil</script><script>alert(1)</script>"})
    write_scenarios(inputs / "evil.tfrecord", [sc])
    entries = collect([inputs / "evil.tfrecord", inputs / "drive"])
    html = static_html(entries)
    assert html.count("</script>") == 2  # the data and the viewer's code, nothing closed early
    doc = _embedded(html)
    assert doc["index"][0]["id"] == sc.scenario_id and len(doc["items"]) == 2
    assert not re.search(r'(src|href)="(https?:)?//', html)  # no network at all
    assert "<style>" in html and "flowplanViewer" in html


def test_server_routes(inputs):
    entries = collect([inputs / "scenes.tfrecord", inputs / "plan.json"])
    server = ViewerServer(entries, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        assert server.server_address[0] == "127.0.0.1"

        def get(path):
            with urllib.request.urlopen(server.url + path, timeout=10) as r:
                return r.headers["Content-Type"], r.read()

        kind, body = get("")
        assert kind.startswith("text/html") and b'src="viewer.js"' in body and b"flowplan-data" not in body
        assert get("viewer.js")[0].startswith("text/javascript") and get("viewer.css")[0].startswith("text/css")
        index = json.loads(get("api/index.json")[1])
        assert [e["id"] for e in index] == ["synthetic-1", "synthetic-2"]
        item = json.loads(get("api/item/0.json")[1])
        assert item["plan"] is not None and item["id"] == "synthetic-1"
        for missing in ("api/item/9.json", "etc/passwd", "../pyproject.toml"):
            with pytest.raises(urllib.error.HTTPError) as e:
                get(missing)
            assert e.value.code == 404
    finally:
        server.shutdown()
        server.server_close()


def test_cli_static_and_errors(inputs, tmp_path, capsys):
    out = tmp_path / "v.html"
    assert main(["view", str(inputs / "scenes.tfrecord"), str(inputs / "drive"), "--plans", str(inputs / "plan.json"),
                 "--static", str(out)]) == 0
    assert "2 scenes, 1 rollout" in capsys.readouterr().out and len(_embedded(out.read_text())["items"]) == 3
    assert main(["view", str(tmp_path / "nope.tfrecord"), "--static", str(out)]) == 2
    assert main(["view", str(inputs / "scenes.tfrecord"), "--limit", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("flowplan view: error:") for line in err)


def test_cli_plans_on_the_fly(inputs, tmp_path, tiny):
    out = tmp_path / "v.html"
    assert main(["view", str(inputs / "scenes.tfrecord"), "--checkpoint", str(tiny[0]), "--samples", "2",
                 "--static", str(out)]) == 0
    items = _embedded(out.read_text())["items"]
    assert all(len(i["plan"]["samples"]) == 2 for i in items)


def test_assets_ship_with_the_package():
    from flowplan.viz.web.page import ASSETS, asset

    root = Path(__file__).resolve().parents[2] / "pyproject.toml"
    assert '"flowplan.viz.web" = ["assets/*"]' in root.read_text()
    assert all(asset(a) for a in ASSETS)


def test_cli_serves_until_stopped(inputs):
    """`flowplan view` as a user runs it: it prints its address, serves the page and the data,
    and stops on Ctrl-C (SIGINT) with exit code 0."""
    import os
    import signal
    import subprocess
    import sys

    # Ctrl-C's default disposition in the child, as in a terminal: a test run started as a background
    # job inherits SIGINT ignored, and Python then never raises KeyboardInterrupt (the wait timed out)
    proc = subprocess.Popen([sys.executable, "-m", "flowplan.cli.main", "view", str(inputs / "scenes.tfrecord"),
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        url = None
        for line in proc.stdout:
            m = re.search(r"flowplan viewer at (http://127\.0\.0\.1:\d+/) \(2 scenes\)", line)
            if m:
                url = m.group(1)
                break
        assert url, "no address printed"
        with urllib.request.urlopen(url + "api/index.json", timeout=10) as r:
            assert [e["id"] for e in json.loads(r.read())] == ["synthetic-1", "synthetic-2"]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
