"""Protobuf message classes for WOMD records, built from flowplan's own schema.

The classes come from the committed descriptor set ``proto/womd.desc``
(compiled from ``proto/womd.proto``) loaded into a *private* descriptor pool,
so flowplan needs only the ``protobuf`` runtime (no protoc, no TensorFlow, no
waymo-open-dataset) and never clashes with another package that registers
Waymo's own protos in the default pool.
"""

from __future__ import annotations

from importlib import resources

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_PACKAGE = "flowplan.womd"


def _load_pool() -> descriptor_pool.DescriptorPool:
    data = resources.files("flowplan.data.womd").joinpath("proto/womd.desc").read_bytes()
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return pool


POOL = _load_pool()


def message_class(name: str):
    """The generated message class for ``flowplan.womd.<name>``."""
    return message_factory.GetMessageClass(POOL.FindMessageTypeByName(f"{_PACKAGE}.{name}"))


Scenario = message_class("Scenario")
ScenarioView = message_class("ScenarioView")
Track = message_class("Track")
TrackView = message_class("TrackView")
ObjectState = message_class("ObjectState")
MapFeature = message_class("MapFeature")
MapFeatureView = message_class("MapFeatureView")
MapPoint = message_class("MapPoint")
DynamicMapState = message_class("DynamicMapState")
TrafficSignalLaneState = message_class("TrafficSignalLaneState")
RequiredPrediction = message_class("RequiredPrediction")
LaneCenterView = message_class("LaneCenterView")
RoadLineView = message_class("RoadLineView")
RoadEdgeView = message_class("RoadEdgeView")
PolygonView = message_class("PolygonView")
ScenarioBulk = message_class("ScenarioBulk")
LaneStatesBulk = message_class("LaneStatesBulk")
