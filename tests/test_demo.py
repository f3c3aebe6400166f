"""The README's main job, shrunk: flowplan demo writes the report with every table and picture,
and a rerun keeps every finished stage's files as they were."""

from flowplan.cli.main import main
from flowplan.core.methods import SAMPLE_METHODS


def _stamps(out):
    """mtime (ns) of every file the generation, preprocessing and evaluation stages wrote."""
    files = [*(out / "data").rglob("*"), *(out / "cache").rglob("*"), *(out / "eval" / "methods").glob("*.json"),
             *(out / "drive" / "rollouts").rglob("*.npz")]
    return {str(f.relative_to(out)): f.stat().st_mtime_ns for f in files if f.is_file()}


def test_demo_end_to_end_small_and_resumes(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--scenes", "8", "--samples", "2", "--workers", "1", "--drive-scenes", "1"]
    assert main(args) == 0
    report = (out / "report.md").read_text()
    for needle in ("Table I:", "Table III:", "Table V", "goal_change.png", "snapshots.png", "integration_time.png",
                   "collision_curve.png", "plan.gif", "SUMO closed loop", "drive.gif", "view.html"):
        assert needle in report
    page = (out / "view.html").read_text()
    assert page.count('"kind":"scene"') >= 8 and page.count('"kind":"rollout"') >= 4  # planned scenes, the drives
    for method in ("flow-adaptive", "flow-euler-5", "flow-euler-50", "flow-adaptive-noqp", "transformer", "ddpm-10",
                   "ddpm-20", "ddim", "consistency-guided", "goal-spline", "constant-velocity"):
        assert f"| {method} |" in report
    for method in ("log", "idm", "flow-adaptive-guarded"):  # the closed-loop table
        assert report.count(f"| {method} |") >= 1
    for f in ("plan.png", "goal_change.png", "snapshots.png", "plan.gif", "integration_time.png",
              "collision_curve.png", "drive.gif"):
        assert (out / "figures" / f).stat().st_size > 5_000
    before = _stamps(out)
    assert len(before) > 10
    capsys.readouterr()
    # a second run resumes: nothing is regenerated, re-preprocessed or re-evaluated
    assert main(args) == 0
    assert _stamps(out) == before
    said = capsys.readouterr().out
    assert "already generated" in said and said.count("already evaluated (resumed)") == len(SAMPLE_METHODS)
