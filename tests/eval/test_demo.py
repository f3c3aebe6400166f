"""The README's main job, shrunk: flowplan demo writes the report with every table and picture."""

from flowplan.cli.main import main


def test_demo_end_to_end_small(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--scenes", "8", "--samples", "2", "--workers", "1"]) == 0
    report = (out / "report.md").read_text()
    for needle in ("Table I:", "Table III:", "Table V", "goal_change.png", "snapshots.png", "integration_time.png",
                   "collision_curve.png", "plan.gif"):
        assert needle in report
    for f in ("plan.png", "goal_change.png", "snapshots.png", "plan.gif", "integration_time.png",
              "collision_curve.png"):
        assert (out / "figures" / f).stat().st_size > 5_000
    # a second run resumes: nothing is regenerated or re-evaluated
    assert main(["demo", "--out", str(out), "--scenes", "8", "--samples", "2", "--workers", "1"]) == 0
