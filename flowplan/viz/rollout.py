"""Pictures of closed-loop rollouts: one frame per step (lanes, route, the expert's path,
objects as boxes, the ego in red with the plan it tracked and its predictions), as an
animated GIF or a single PNG."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from flowplan.core.constants import DT  # noqa: E402
from flowplan.core.geometry import box_corners  # noqa: E402
from flowplan.core.io import atomic_path  # noqa: E402
from flowplan.sim.metrics import overlaps  # noqa: E402
from flowplan.sim.rollout import Rollout  # noqa: E402
from flowplan.viz.scene import SDC_COLOR, TYPE_COLOR  # noqa: E402


def draw_rollout_step(ax, r: Rollout, k: int, *, radius: float = 40.0, hits: np.ndarray | None = None,
                      short_title: bool = False) -> None:
    """Step ``k`` of a rollout on ``ax``; objects overlapping the ego are outlined in black.
    ``short_title``: time and speed only (the panels of a strip, whose figure names the rollout)."""
    c = r.ego_xy[k]
    if len(r.lane_xy):
        near = np.abs(r.lane_xy - c).max(axis=1) < radius * 1.5
        ax.scatter(r.lane_xy[near, 0], r.lane_xy[near, 1], s=0.6, c="#b8b8b8", zorder=1)
    ax.plot(r.route_xy[:, 0], r.route_xy[:, 1], "--", color="#9ecae1", lw=1.0, zorder=2, label="route")
    ev = r.expert_valid
    if ev.any():
        ax.plot(r.expert_xy[ev, 0], r.expert_xy[ev, 1], ":", color="#2ca02c", lw=1.2, zorder=2, label="expert")
    ax.plot(r.ego_xy[: k + 1, 0], r.ego_xy[: k + 1, 1], "-", color=SDC_COLOR, lw=1.0, alpha=0.6, zorder=3)
    for a in np.nonzero(r.agent_valid[:, k])[0]:
        box = box_corners(r.agent_xy[a, k], r.agent_heading[a, k], r.agent_size[a, 0], r.agent_size[a, 1])
        hit = hits is not None and hits[a, k]
        ax.add_patch(MplPolygon(box, closed=True, facecolor=TYPE_COLOR.get(int(r.agent_type[a]), "#7f7f7f"),
                                edgecolor="black" if hit else "none", lw=1.5 if hit else 0, alpha=0.8, zorder=4))
    ego = box_corners(r.ego_xy[k], r.ego_heading[k], r.ego_size[0], r.ego_size[1])
    ax.add_patch(MplPolygon(ego, closed=True, facecolor=SDC_COLOR, edgecolor="black", lw=0.6, zorder=5))
    tick = min(k, len(r.plan_xy) - 1)
    if tick >= 0 and len(r.plan_xy):
        j = tick
        while j > 0 and not r.plan_valid[j]:
            j -= 1  # the plan being tracked (replanning every few steps)
        if r.plan_valid[j]:
            p = r.plan_xy[j]
            ax.plot(p[:, 0], p[:, 1], "-", color=SDC_COLOR, lw=1.6, zorder=6, label="plan")
            for a in np.nonzero(r.pred_valid[j])[0]:
                q = r.pred_xy[j, a]
                ax.plot(q[:, 0], q[:, 1], "-", color="#ff7f0e", lw=0.8, alpha=0.7, zorder=6)
    ax.set_xlim(c[0] - radius, c[0] + radius)
    ax.set_ylim(c[1] - radius, c[1] + radius)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    meta = r.meta
    when = f"t = {k * DT:.1f} s  v = {r.ego_speed[k]:.1f} m/s"
    ax.set_title(when if short_title else f"{meta.get('scenario', '')}  {meta.get('method', '')}  {when}", fontsize=8)


def render_rollout(r: Rollout, out: str | Path, *, radius: float = 40.0, every: int = 2, fps: int = 10) -> Path:
    """An animated GIF of a rollout, one frame per ``every`` steps (written atomically)."""
    hits = overlaps(r)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    frames = list(range(0, r.num_steps, every))

    def draw(k):
        ax.clear()
        draw_rollout_step(ax, r, k, radius=radius, hits=hits)

    anim = FuncAnimation(fig, draw, frames=frames)
    out = Path(out)
    with atomic_path(out) as tmp:
        anim.save(tmp, writer=PillowWriter(fps=max(1, fps // every)))
    plt.close(fig)
    return out


def rollout_strip(r: Rollout, out: str | Path, *, steps=(0, 20, 40, 60, 80), radius: float = 40.0) -> Path:
    """A PNG of a few steps side by side (for reports and for looking at a rollout quickly)."""
    steps = [k for k in steps if k < r.num_steps] or [0]
    hits = overlaps(r)
    fig, axes = plt.subplots(1, len(steps), figsize=(3.2 * len(steps), 3.4))
    for ax, k in zip(np.atleast_1d(axes), steps):
        draw_rollout_step(ax, r, k, radius=radius, hits=hits, short_title=True)
    fig.suptitle(f"{r.meta.get('scenario', '')}  {r.meta.get('method', '')}", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return out


__all__ = ["draw_rollout_step", "render_rollout", "rollout_strip"]
