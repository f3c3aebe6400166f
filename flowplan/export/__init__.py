"""Deployment: ONNX graphs of the encoder and of one velocity+variance step, and the
onnxruntime backend that runs them."""

from flowplan.export.onnx import export_onnx
from flowplan.export.runtime import OnnxBackend, OnnxOptions

__all__ = ["OnnxBackend", "OnnxOptions", "export_onnx"]
