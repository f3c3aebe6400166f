"""A regular (non-editable) install works outside the repository: the wheel carries the
shipped models and configs, and ``flowplan plan --checkpoint cpu-small`` runs in another folder."""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from conftest import REPO, make_scenario
from flowplan.data.womd import write_scenarios


def run(cmd, **kw):
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kw)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    return r


@pytest.mark.skipif(not (REPO / "pyproject.toml").exists(), reason="needs the source tree")
def test_wheel_in_a_fresh_venv_plans_with_a_shipped_model_by_name(tmp_path):
    wheels = tmp_path / "wheels"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--quiet", "-w", str(wheels),
         str(REPO)])
    (wheel,) = wheels.glob("flowplan-*.whl")
    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    py = venv / "bin" / "python"
    run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "--quiet",
         str(wheel)])
    # the dependencies (torch, ...) from this environment, without its editable flowplan: a plain path
    # entry in a .pth file is added to sys.path, but the .pth files inside it are not run
    site = run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    Path(site, "_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = run([str(py), "-c", "import flowplan; print(flowplan.__file__)"], cwd=elsewhere, env=env).stdout
    assert where.startswith(str(venv)), where  # the installed copy, not the source tree
    run([str(py), "-c", "from flowplan.model.config import load_run_config; "
                        "assert load_run_config('consistency-cpu-small').method == 'consistency'"], cwd=elsewhere, env=env)
    write_scenarios(elsewhere / "scene.tfrecord", [make_scenario(seed=1)])
    flowplan = venv / "bin" / "flowplan"
    listing = run([str(flowplan), "checkpoint", "list"], cwd=elsewhere, env=env).stdout
    for name in ("cpu-small", "diffusion-cpu-small", "consistency-cpu-small", "transformer-cpu-small"):
        assert name in listing and str(venv) in listing
    run([str(flowplan), "plan", "scene.tfrecord", "--checkpoint", "cpu-small", "--samples", "2", "--out",
         "plan.json"], cwd=elsewhere, env=env)
    plan = json.loads((elsewhere / "plan.json").read_text())
    assert len(plan["ego_plan_world"]) == 80 and len(plan["nfe"]) == 2
    run([str(flowplan), "plan", "scene.tfrecord", "--method", "ddim", "--out", "ddim.json"], cwd=elsewhere, env=env)
    assert json.loads((elsewhere / "ddim.json").read_text())["nfe"] == [4]
