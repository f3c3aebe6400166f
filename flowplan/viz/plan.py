"""Pictures of plans: the scene at the current step with the ego plan (refined and
unrefined), all K samples, the agent predictions and the goal."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowplan.data.types import Scenario  # noqa: E402
from flowplan.viz.scene import SDC_COLOR, draw_map, draw_tracks  # noqa: E402


def draw_plan(ax, scenario: Scenario, plan, *, radius: float | None = 50.0, ground_truth: bool = True) -> None:
    """Draw ``plan`` (a :class:`~flowplan.planner.Plan`) over its scenario on ``ax``."""
    cur = scenario.current_time_index
    draw_map(ax, scenario, step=cur)
    draw_tracks(ax, scenario, step=cur, future=False)
    if ground_truth:
        e = plan.ego_track
        tr = scenario.tracks
        fut = np.arange(cur, scenario.num_steps)
        ok = tr.valid[e, fut]
        ax.plot(tr.xyz[e, fut[ok], 0], tr.xyz[e, fut[ok], 1], color="k", lw=1.0, ls=":", label="ego ground truth",
                zorder=6)
    for k in range(len(plan.ego_samples_world)):
        ax.plot(*plan.ego_samples_world[k].T, color=SDC_COLOR, lw=0.8, alpha=0.35, zorder=7,
                label="ego samples (refined)" if k == 0 else None)
    for k in range(len(plan.agents_pred_world)):
        for a in np.flatnonzero(plan.agents_valid):
            ax.plot(*plan.agents_pred_world[k, a].T, color="#ff7f0e", lw=0.8, alpha=0.6, zorder=7,
                    label="agent predictions" if (k == 0 and a == np.flatnonzero(plan.agents_valid)[0]) else None)
    ax.plot(*plan.ego_plan_unrefined_world.T, color="#555555", lw=1.2, ls="--", zorder=8, label="plan before QP")
    ax.plot(*plan.ego_plan_world.T, color=SDC_COLOR, lw=2.0, zorder=9, label="plan")
    g = plan.goal_world
    ax.plot(g[0], g[1], marker="*", ms=14, color="gold", mec="k", zorder=10, label="goal")
    ax.arrow(g[0], g[1], 3 * np.cos(g[2]), 3 * np.sin(g[2]), width=0.3, color="k", zorder=10)
    if radius is not None:
        pts = np.vstack([plan.ego_plan_world, plan.origin[None, :2], g[None, :2]])
        c = (pts.min(0) + pts.max(0)) / 2
        half = max(radius, (pts.max(0) - pts.min(0)).max() / 2 + 10)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    ax.legend(loc="lower left", fontsize=6, framealpha=0.85)


def render_plan(scenario: Scenario, plan, out: str | Path, *, radius: float | None = 50.0, dpi: int = 120) -> Path:
    """Save a picture of ``plan``; the title carries NFE, QP status and timings."""
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_plan(ax, scenario, plan, radius=radius)
    t = plan.timings_ms
    ax.set_title(f"{plan.scenario_id}  K={len(plan.nfe)}  NFE {np.mean(plan.nfe):.1f}  "
                 f"QP {plan.qp_status[plan.selected]}  {t.get('total', float('nan')):.0f} ms", fontsize=9)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
