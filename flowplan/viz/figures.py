"""The paper's figures for any data: goal change (Fig. 3), cumulative collision
rate (Fig. 4), normalised integration time per step (Fig. 5), manoeuvre
snapshots with the speed profile (Fig. 6), and an animated GIF of a plan."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from flowplan.data.types import Scenario  # noqa: E402
from flowplan.viz.plan import draw_plan  # noqa: E402
from flowplan.viz.scene import SDC_COLOR, TYPE_COLOR, draw_map  # noqa: E402
from flowplan.core.constants import DT
from flowplan.core.geometry import box_corners
from flowplan.core.io import atomic_path



def _save(fig, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def goal_change_figure(scenario: Scenario, plans, labels, out, *, radius: float = 45.0) -> Path:
    """The same start planned towards different goals, one panel each (paper Fig. 3)."""
    fig, axes = plt.subplots(1, len(plans), figsize=(6 * len(plans), 6), squeeze=False)
    for ax, plan, label in zip(axes[0], plans, labels):
        draw_plan(ax, scenario, plan, radius=radius, ground_truth=False)
        end = np.linalg.norm(plan.ego_plan_world[-1] - plan.goal_world[:2])
        ax.set_title(f"{label}: end {end:.2f} m from the goal, NFE {np.mean(plan.nfe):.1f}", fontsize=9)
    return _save(fig, out)


def collision_curve_figure(curves: dict[str, list[float]], out, dt: float = DT) -> Path:
    """Cumulative % of scenes with a (centre) collision by each time of the horizon (Fig. 4)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, c in curves.items():
        t = (np.arange(len(c)) + 1) * dt
        ax.plot(t, c, label=name)
    ax.set_xlabel("time along the plan [s]")
    ax.set_ylabel("scenes with a collision so far [%]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("cumulative collision rate (ego centre within 2 m of a recorded agent)", fontsize=9)
    return _save(fig, out)


def integration_time_figure(times: list[np.ndarray], out, nfes=(4, 5, 6)) -> Path:
    """Mean normalised integration time t_k against step index k, for the samples that
    took exactly NFE steps, with fixed-step Euler for reference (Fig. 5)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for n in nfes:
        sel = [np.asarray(t) for t in times if len(t) == n + 1]
        k = np.arange(n + 1)
        ax.plot(k, k / n, ls=":", color="grey", lw=0.8)
        if not sel:
            continue
        m = np.mean(sel, axis=0)
        ax.plot(k, m, marker="o", label=f"adaptive, NFE {n} ({len(sel)} samples)")
    ax.plot([], [], ls=":", color="grey", label="uniform Euler")
    ax.set_xlabel("step index k")
    ax.set_ylabel("integration time t_k")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out)


def _agents_at(ax, scenario: Scenario, step: int, history: int = 10) -> None:
    tr = scenario.tracks
    for i in range(tr.num_agents):
        if i == scenario.sdc_index or not tr.valid[i, step]:
            continue
        color = TYPE_COLOR.get(int(tr.object_type[i]), "#7f7f7f")
        lo = max(0, step - history)
        v = tr.valid[i, lo:step + 1]
        xy = tr.xyz[i, lo:step + 1, :2][v]
        ax.plot(xy[:, 0], xy[:, 1], color=color, lw=0.8, alpha=0.8, zorder=5)
        c = box_corners(tr.xyz[i, step, :2], tr.heading[i, step], *tr.size[i, step, :2])
        ax.add_patch(MplPolygon(c, closed=True, facecolor=color, edgecolor="k", lw=0.4, alpha=0.7, zorder=6))


def _ego_pose(plan, k: int) -> tuple[np.ndarray, float]:
    path = np.vstack([plan.origin[None, :2], plan.ego_plan_world])
    k = min(k, len(path) - 1)
    d = path[min(k + 1, len(path) - 1)] - path[max(k - 1, 0)]
    h = float(np.arctan2(d[1], d[0])) if np.hypot(*d) > 0.05 else float(plan.origin[2])
    return path[k], h


def _view(plan, radius: float):
    """(path (T + 1, 2) from the current position, view centre, half-width) of a plan."""
    path = np.vstack([plan.origin[None, :2], plan.ego_plan_world])
    centre = (path.min(0) + path.max(0)) / 2
    return path, centre, max(radius, (path.max(0) - path.min(0)).max() / 2 + 10)


def _frame(ax, scenario: Scenario, plan, k: int, radius: float, *, predictions: bool = False) -> None:
    """One picture of the plan at step k: map and agents at that step, the ego's path
    (driven part solid, the rest dashed) and box, the goal."""
    cur = scenario.current_time_index
    path, centre, half = _view(plan, radius)
    step = min(cur + k, scenario.num_steps - 1)
    draw_map(ax, scenario, step=step)
    _agents_at(ax, scenario, step)
    if predictions:
        for a in np.flatnonzero(plan.agents_valid):
            ax.plot(*plan.agents_pred_world[plan.selected, a].T, color="#ff7f0e", lw=0.6, alpha=0.5, zorder=6)
    ax.plot(path[:k + 1, 0], path[:k + 1, 1], color=SDC_COLOR, lw=2, zorder=8)
    ax.plot(path[k:, 0], path[k:, 1], color=SDC_COLOR, lw=1, ls="--", alpha=0.6, zorder=8)
    xy, h = _ego_pose(plan, k)
    sz = scenario.tracks.size[scenario.sdc_index, cur]
    ax.add_patch(MplPolygon(box_corners(np.asarray(xy), h, sz[0], sz[1]), closed=True, facecolor=SDC_COLOR,
                            edgecolor="k", lw=0.6, zorder=9))
    g = plan.goal_world
    ax.plot(g[0], g[1], marker="*", ms=13, color="gold", mec="k", zorder=10)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def snapshots_figure(scenario: Scenario, plan, out, *, times=(0.0, 5.0, 8.0), radius: float = 40.0) -> Path:
    """Map snapshots at the given times along the plan (ego on its plan, agents on their
    recordings, 1 s of agent history, the ego's full path so far) over the ego speed
    profile, planned against recorded (paper Fig. 6)."""
    cur = scenario.current_time_index
    fig = plt.figure(figsize=(5 * len(times), 8))
    gs = fig.add_gridspec(2, len(times), height_ratios=[3, 1.2])
    path, _, _ = _view(plan, radius)
    for j, ts in enumerate(times):
        ax = fig.add_subplot(gs[0, j])
        _frame(ax, scenario, plan, int(round(ts / DT)), radius)
        ax.set_title(f"t = {ts:.0f} s", fontsize=10)
    ax = fig.add_subplot(gs[1, :])
    t = np.arange(1, len(plan.ego_plan_world) + 1) * DT
    sp = np.linalg.norm(np.diff(path, axis=0), axis=1) / DT
    ax.plot(t, sp, color=SDC_COLOR, label="plan")
    e = plan.ego_track
    tr = scenario.tracks
    steps = np.arange(cur + 1, min(cur + 1 + len(t), scenario.num_steps))
    ok = tr.valid[e, steps]
    rec = np.linalg.norm(tr.velocity[e, steps], axis=-1)
    ax.plot(t[:len(steps)][ok], rec[ok], color="k", ls=":", label="recorded")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("ego speed [m/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out)


def animate_plan(scenario: Scenario, plan, out, *, radius: float = 40.0, every: int = 2, fps: int = 10) -> Path:
    """An animated GIF: the ego driving its plan, the agents their recordings and (faint)
    their predicted futures, one frame per ``every`` steps."""

    fig, ax = plt.subplots(figsize=(6, 6))
    frames = list(range(0, len(plan.ego_plan_world) + 1, every))

    def draw(k):
        ax.clear()
        _frame(ax, scenario, plan, k, radius, predictions=True)
        ax.set_title(f"{plan.scenario_id}  t = {k * DT:.1f} s", fontsize=9)

    anim = FuncAnimation(fig, draw, frames=frames)
    out = Path(out)
    with atomic_path(out) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return out
