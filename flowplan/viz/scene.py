"""Top-down pictures of scenarios (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from flowplan.core.geometry import box_corners  # noqa: E402
from flowplan.data.types import ObjectType, RoadLineType, Scenario, SignalState  # noqa: E402

TYPE_COLOR = {
    ObjectType.VEHICLE: "#1f77b4",
    ObjectType.PEDESTRIAN: "#2ca02c",
    ObjectType.CYCLIST: "#9467bd",
    ObjectType.OTHER: "#8c564b",
    ObjectType.UNSET: "#7f7f7f",
}
SDC_COLOR = "#d62728"
_YELLOW = {RoadLineType.BROKEN_SINGLE_YELLOW, RoadLineType.BROKEN_DOUBLE_YELLOW, RoadLineType.SOLID_SINGLE_YELLOW,
           RoadLineType.SOLID_DOUBLE_YELLOW, RoadLineType.PASSING_DOUBLE_YELLOW}
_BROKEN = {RoadLineType.BROKEN_SINGLE_WHITE, RoadLineType.BROKEN_SINGLE_YELLOW, RoadLineType.BROKEN_DOUBLE_YELLOW}
_SIGNAL_COLOR = {
    SignalState.STOP: "red", SignalState.ARROW_STOP: "red", SignalState.FLASHING_STOP: "red",
    SignalState.CAUTION: "orange", SignalState.ARROW_CAUTION: "orange", SignalState.FLASHING_CAUTION: "orange",
    SignalState.GO: "limegreen", SignalState.ARROW_GO: "limegreen",
}


def draw_map(ax, scenario: Scenario, step: int | None = None) -> None:
    """Map features; lane signal states at ``step`` (default: current step)."""
    m = scenario.map
    for kind, style in (
        (m.crosswalks, dict(facecolor="#e6e6e6", edgecolor="#b0b0b0", hatch="///")),
        (m.speed_bumps, dict(facecolor="#f5deb3", edgecolor="#d2b48c")),
        (m.driveways, dict(facecolor="#f0f0f0", edgecolor="#cccccc")),
    ):
        for i in range(len(kind)):
            pts = kind.polyline(i)[:, :2]
            if len(pts) >= 3:
                ax.add_patch(MplPolygon(pts, closed=True, lw=0.5, zorder=1, **style))
    for i in range(len(m.lanes)):
        pts = m.lanes.polyline(i)
        ax.plot(pts[:, 0], pts[:, 1], color="#c8c8c8", lw=0.6, zorder=2)
    for i in range(len(m.road_lines)):
        pts = m.road_lines.polyline(i)
        t = RoadLineType(int(m.road_lines.type[i])) if int(m.road_lines.type[i]) in RoadLineType._value2member_map_ else RoadLineType.UNKNOWN
        ax.plot(pts[:, 0], pts[:, 1], color="#e0b000" if t in _YELLOW else "#909090",
                lw=0.9, ls=(0, (4, 4)) if t in _BROKEN else "-", zorder=3)
    for i in range(len(m.road_edges)):
        pts = m.road_edges.polyline(i)
        ax.plot(pts[:, 0], pts[:, 1], color="#303030", lw=1.2, zorder=3)
    if len(m.stop_signs):
        ax.scatter(m.stop_signs.position[:, 0], m.stop_signs.position[:, 1], marker="8", s=40, c="red",
                   edgecolors="white", zorder=6, label="stop sign")
    step = scenario.current_time_index if step is None else step
    sel = scenario.signals.step == step
    for state, pt in zip(scenario.signals.state[sel], scenario.signals.stop_point[sel]):
        color = _SIGNAL_COLOR.get(SignalState(int(state)), "#bbbbbb")
        ax.scatter([pt[0]], [pt[1]], s=18, c=color, edgecolors="black", linewidths=0.4, zorder=6)


def draw_tracks(ax, scenario: Scenario, step: int | None = None, *, future: bool = True) -> None:
    """Past (solid) and future (dashed) tracks, boxes at ``step``; SDC in red."""
    tr = scenario.tracks
    now = scenario.current_time_index if step is None else step
    for i in range(tr.num_agents):
        sdc = i == scenario.sdc_index
        color = SDC_COLOR if sdc else TYPE_COLOR.get(ObjectType(int(tr.object_type[i])), "#7f7f7f")
        v = tr.valid[i]
        past = np.arange(tr.num_steps) <= now
        xy = np.where(v[:, None], tr.xyz[i, :, :2], np.nan)
        ax.plot(xy[past, 0], xy[past, 1], color=color, lw=2.0 if sdc else 1.0, zorder=8 if sdc else 5)
        if future:
            ax.plot(xy[~past, 0], xy[~past, 1], color=color, lw=1.6 if sdc else 0.8, ls="--",
                    zorder=8 if sdc else 5, alpha=0.9)
        if v[now]:
            corners = box_corners(tr.xyz[i, now, :2], tr.heading[i, now], *tr.size[i, now, :2])
            ax.add_patch(MplPolygon(corners, closed=True, facecolor=color, edgecolor="black", lw=0.5,
                                    alpha=0.9 if sdc else 0.7, zorder=9 if sdc else 7))


def view_window(scenario: Scenario, radius: float | None) -> tuple[float, float, float, float] | None:
    """(xmin, xmax, ymin, ymax) around the SDC at the current step, or None for all."""
    if radius is None:
        return None
    c = scenario.tracks.xyz[scenario.sdc_index, scenario.current_time_index, :2]
    return c[0] - radius, c[0] + radius, c[1] - radius, c[1] + radius


def render_scenario(scenario: Scenario, out: str | Path | None = None, *, radius: float | None = 60.0,
                    ax=None, title: str | None = None, dpi: int = 120):
    """Draw map, all tracks and the highlighted SDC; save to ``out`` if given.

    ``radius``: half-width of the view around the SDC in metres (None: whole scene).
    Returns the matplotlib figure.
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(7, 7))
    else:
        fig = ax.figure
    draw_map(ax, scenario)
    draw_tracks(ax, scenario)
    win = view_window(scenario, radius)
    if win is not None:
        ax.set_xlim(win[0], win[1])
        ax.set_ylim(win[2], win[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{scenario.scenario_id}  ({scenario.tracks.num_agents} tracks, "
                          f"{scenario.duration_s:.1f} s)", fontsize=9)
    ax.tick_params(labelsize=7)
    if own and out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        fig.tight_layout()
        fig.savefig(out, dpi=dpi)
        plt.close(fig)
    return fig


def montage(scenarios, out: str | Path, *, cols: int = 3, radius: float | None = 50.0, titles=None,
            dpi: int = 110) -> None:
    """Several scenarios side by side (e.g. a visual check of generated data)."""
    n = len(scenarios)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 5 * rows), squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k < n:
            render_scenario(scenarios[k], ax=ax, radius=radius, title=titles[k] if titles else None)
        else:
            ax.axis("off")
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
