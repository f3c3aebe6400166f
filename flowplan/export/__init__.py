"""Deployment: ONNX graphs of the encoder and of one velocity+variance step."""

from flowplan.export.onnx import export_onnx

__all__ = ["export_onnx"]
