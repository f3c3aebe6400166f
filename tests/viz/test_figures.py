"""The paper's figures are drawn from real plans (tiny model) and written as files."""

import numpy as np

from conftest import make_scenario
from flowplan.planner import Goal, load_planner
from flowplan.viz.figures import (animate_plan, collision_curve_figure, goal_change_figure, integration_time_figure,
                                  snapshots_figure)
from flowplan.viz.plan import render_plan


def test_every_figure_is_written(tiny, tmp_path):
    sc = make_scenario(seed=2)
    p = load_planner(tiny[0])
    plan = p.plan(sc, num_samples=3, seed=0)
    other = p.plan(sc, goal=Goal(float(plan.goal_world[0]), float(plan.goal_world[1]) + 3.5), seed=0)
    outs = [render_plan(sc, plan, tmp_path / "plan.png"),
            goal_change_figure(sc, [plan, other], ["recorded", "left"], tmp_path / "goal.png"),
            snapshots_figure(sc, plan, tmp_path / "snap.png"),
            integration_time_figure([np.linspace(0, 1, 5), np.array([0, 0.1, 0.3, 0.6, 1.0]), np.linspace(0, 1, 6)],
                                    tmp_path / "int.png"),
            collision_curve_figure({"a": [0.0] * 40 + [5.0] * 40}, tmp_path / "col.png"),
            animate_plan(sc, plan, tmp_path / "plan.gif", every=20)]
    for f in outs:
        assert f.exists() and f.stat().st_size > 5_000
    assert outs[-1].read_bytes()[:6] in (b"GIF89a", b"GIF87a")
