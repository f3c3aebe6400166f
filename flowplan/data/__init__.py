"""Data: the typed scenario model and its readers/writers. Knows nothing of models."""

from flowplan.data.types import (
    LaneType,
    Lanes,
    MapFeatures,
    MapKind,
    ObjectType,
    Polylines,
    Ragged,
    RoadEdgeType,
    RoadLineType,
    Scenario,
    SignalState,
    SignalStates,
    StopSigns,
    Tracks,
)

__all__ = [
    "LaneType", "Lanes", "MapFeatures", "MapKind", "ObjectType", "Polylines", "Ragged",
    "RoadEdgeType", "RoadLineType", "Scenario", "SignalState", "SignalStates", "StopSigns", "Tracks",
]
