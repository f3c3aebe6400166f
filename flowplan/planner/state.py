"""What one plan hands to the next on the same drive, as data.

A planner's ``plan(scene, goal, num_samples, seed, state)`` reads everything it carries across
calls from ``state`` (a :class:`PlanState`) and keeps nothing itself; the
:class:`~flowplan.planner.online.OnlinePlanner` is the object a drive keeps, and builds each
tick's state from the last tick's plan. Two kinds of content:

- the previous plan and the steps since it, for the QP working sets it ended with (which change
  the solver's rounds, not its optimum);
- memo caches (:class:`PlanCaches`) whose contents never change a plan: the map's
  ego-independent features and the lane index.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from flowplan.data.features import MapCache
from flowplan.data.lanes import LaneIndex, RoadEdges
from flowplan.data.types import Scenario


class LaneIndexCache:
    """The :class:`~flowplan.data.lanes.LaneIndex` and :class:`~flowplan.data.lanes.RoadEdges`
    of the last map seen (a drive sees one)."""

    def __init__(self):
        self._map: object | None = None
        self._index: LaneIndex | None = None
        self._edges: RoadEdges | None = None

    def get(self, scenario: Scenario) -> LaneIndex:
        if self._index is None or self._map is not scenario.map:
            self._map, self._index, self._edges = scenario.map, LaneIndex(scenario.map), None
        return self._index

    def edges(self, scenario: Scenario) -> RoadEdges:
        index = self.get(scenario)
        if self._edges is None:
            self._edges = RoadEdges.of(scenario.map, index)
        return self._edges


@dataclass(frozen=True)
class PlanCaches:
    """The memo caches of one drive (their contents never change a plan): ``map_features`` the
    map's ego-independent features per map object; ``lanes`` the lane index (the guarded
    corridor's safety envelope, the IDM planner)."""

    map_features: MapCache = field(default_factory=MapCache)
    lanes: LaneIndexCache = field(default_factory=LaneIndexCache)


@dataclass(frozen=True)
class PlanState:
    """The input a plan takes from the drive it belongs to. ``previous``: the last plan of this
    drive's ego and ``steps`` the 0.1-s steps since it (None: there is none -- the first tick, a
    new scene, a jump back in time); ``carry_qp_rows``: each sample's QP
    starts its first working set with the rows ``previous`` ended with, moved on by ``steps``;
    ``caches``: the drive's :class:`PlanCaches`."""

    previous: object | None = None  # a Plan
    steps: int | None = None
    carry_qp_rows: bool = True
    caches: PlanCaches = field(default_factory=PlanCaches)

    @property
    def continues(self) -> bool:
        """Whether ``previous`` is this drive's plan of ``steps`` steps ago."""
        return self.previous is not None and self.steps is not None


__all__ = ["LaneIndexCache", "PlanCaches", "PlanState"]
