"""WOMD Scenario TFRecords without TensorFlow: framing, decoding, encoding, reading."""

from flowplan.data.womd.reader import ReadSummary, expand_paths, read_scenarios
from flowplan.data.womd.writer import encode_scenario, write_scenarios

__all__ = ["ReadSummary", "expand_paths", "read_scenarios", "encode_scenario", "write_scenarios"]
