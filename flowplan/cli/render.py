"""``flowplan render``: one scenario to a PNG."""

from __future__ import annotations

from flowplan.data.sources import iter_scenario_records
from flowplan.core.errors import FlowplanError
from flowplan.viz.scene import render_scenario


def find_scenario(path, *, index: int | None = None, scenario_id: str | None = None):
    """The scenario at 0-based ``index`` across the inputs, or with ``scenario_id``."""
    n = 0
    for rec in iter_scenario_records([path]):
        if scenario_id is not None:
            if rec.scenario.scenario_id == scenario_id:
                return rec.scenario
        elif n == (index or 0):
            return rec.scenario
        n += 1
    if scenario_id is not None:
        raise FlowplanError(f"{path}: no scenario with id {scenario_id!r}")
    raise FlowplanError(f"{path}: index {index} out of range ({n} scenarios)")


def run_render(path, *, out: str, index: int | None = None, scenario_id: str | None = None,
               radius: float | None = 60.0) -> int:

    if index is not None and index < 0:
        raise FlowplanError(f"--index must be >= 0, got {index}")
    scenario = find_scenario(path, index=index, scenario_id=scenario_id)
    render_scenario(scenario, out, radius=radius)
    print(f"wrote {out}")
    return 0
