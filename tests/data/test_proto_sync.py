from pathlib import Path

import pytest

from flowplan.data.womd import schema

PROTO = Path(schema.__file__).parent / "proto"


def test_committed_descriptor_matches_proto(tmp_path):
    pytest.importorskip("grpc_tools", reason="grpcio-tools (dev extra) not installed")
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location("gen_proto", Path(__file__).parents[2] / "scripts" / "gen_proto.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gen_proto"] = mod
    spec.loader.exec_module(mod)
    out = tmp_path / "womd.desc"
    mod.build(out)
    assert out.read_bytes() == (PROTO / "womd.desc").read_bytes(), "run: python scripts/gen_proto.py"


def test_views_are_wire_compatible_with_full_messages():
    """Every view field has the same number and wire type as the full message field."""
    pairs = [("ScenarioView", "Scenario"), ("TrackView", "Track"), ("MapFeatureView", "MapFeature"),
             ("LaneCenterView", "LaneCenter"), ("RoadLineView", "RoadLine"), ("RoadEdgeView", "RoadEdge"),
             ("PolygonView", "Crosswalk"), ("TrafficSignalLaneStateView", "TrafficSignalLaneState"),
             ("DynamicMapStateView", "DynamicMapState")]
    LEN_TYPES = {9, 11, 12}  # string, message, bytes: all length-delimited on the wire
    for view, full in pairs:
        v = schema.POOL.FindMessageTypeByName(f"flowplan.womd.{view}")
        f = schema.POOL.FindMessageTypeByName(f"flowplan.womd.{full}")
        for field in v.fields:
            other = f.fields_by_number[field.number]
            same = field.type == other.type or (field.type in LEN_TYPES and other.type in LEN_TYPES)
            assert same, f"{view}.{field.name}"
