"""Inference backends: the two networks the planner calls, behind one interface.

``encode(inputs, goal) -> c`` runs once per plan; ``velocity(z, t, c) ->
(v, log_sigma)`` is called by the sampler once per step. Both take and return
torch tensors (the samplers are written in torch), whatever runs underneath.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flowplan.data.dataset import SceneBatch
from flowplan.errors import FlowplanError

#: the SceneBatch fields the encoder reads, in the order of the ONNX graph's inputs
ENCODER_INPUTS = ("ctx_history", "ctx_history_valid", "ctx_type", "ctx_valid", "map_points", "map_points_valid",
                  "map_type", "map_light", "map_valid", "goal")


@dataclass(frozen=True)
class EncoderInputs:
    """The part of a :class:`SceneBatch` the scene encoder reads (shapes as there)."""

    ctx_history: torch.Tensor
    ctx_history_valid: torch.Tensor
    ctx_type: torch.Tensor
    ctx_valid: torch.Tensor
    map_points: torch.Tensor
    map_points_valid: torch.Tensor
    map_type: torch.Tensor
    map_light: torch.Tensor
    map_valid: torch.Tensor
    goal: torch.Tensor

    map_point_features = SceneBatch.map_point_features
    map_type_onehot = SceneBatch.map_type_onehot

    @staticmethod
    def of(batch: SceneBatch) -> "EncoderInputs":
        return EncoderInputs(**{k: getattr(batch, k) for k in ENCODER_INPUTS})


class TorchBackend:
    """Eager PyTorch on a :class:`~flowplan.model.flow.FlowPlannerNet`."""

    name = "torch"

    def __init__(self, net, threads: int | None = None):
        if threads:
            torch.set_num_threads(threads)
        self.net = net.eval()
        self.norm_mean = net.norm_mean.detach().cpu().numpy()
        self.norm_std = net.norm_std.detach().cpu().numpy()

    @torch.no_grad()
    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        c, _, _ = self.net.encoder(inputs, goal)
        return c

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        return self.net.velocity(z, t, c)


class OnnxBackend:
    """onnxruntime on the graphs written by :func:`flowplan.export.onnx.export_onnx`.

    One session per graph, with ``threads`` intra-op threads and no inter-op pool
    (one inference runtime per process: torch's and onnxruntime's pools fight).
    """

    name = "onnx"

    def __init__(self, directory: str | Path, threads: int | None = None):
        import onnxruntime as ort

        d = Path(directory)
        meta_path = d / "meta.json"
        if not meta_path.exists():
            raise FlowplanError(f"{d}: not an export directory (no meta.json); run `flowplan export`")
        self.meta = json.loads(meta_path.read_text())
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads or max(1, min(torch.get_num_threads(), 8))
        so.inter_op_num_threads = 1
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.log_severity_level = 3  # errors only (the exporter leaves loose shape hints ORT warns about)
        providers = ["CPUExecutionProvider"]
        try:
            self.encoder = ort.InferenceSession(str(d / self.meta["encoder"]), so, providers=providers)
            self.unet = ort.InferenceSession(str(d / self.meta["velocity"]), so, providers=providers)
        except Exception as e:  # onnxruntime raises its own exception types
            raise FlowplanError(f"{d}: cannot load the ONNX graphs ({e})") from None
        self.norm_mean = np.asarray(self.meta["norm_mean"], np.float32)
        self.norm_std = np.asarray(self.meta["norm_std"], np.float32)

    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        feed = {}
        for k in ENCODER_INPUTS:
            v = goal if k == "goal" else getattr(inputs, k)
            feed[k] = v.cpu().numpy()
        (c,) = self.encoder.run(["c"], feed)
        return torch.from_numpy(c)

    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        v, log_sigma = self.unet.run(["v", "log_sigma"], {"z": z.contiguous().numpy(), "t": t.contiguous().numpy(),
                                                         "c": c.contiguous().numpy()})
        return torch.from_numpy(v), torch.from_numpy(log_sigma)
