"""Inference backends: the two networks the planner calls, behind one interface.

``encode(inputs, goal) -> c`` runs once per plan; ``velocity(z, t, c) ->
(v, log_sigma)`` is called by the sampler once per step. Both take and return
torch tensors (the samplers are written in torch), whatever runs underneath.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from flowplan.data.dataset import SceneBatch
from flowplan.errors import FlowplanError

#: "bf16-encoder": bf16 autocast for the encoder only (the U-Net at batch 1 was slower in bf16)
PRECISIONS = ("fp32", "bf16", "bf16-encoder")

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


#: the SceneBatch fields the encoder reads, in the order of the ONNX graph's inputs
ENCODER_INPUTS = tuple(f.name for f in fields(EncoderInputs))


class TorchBackend:
    """Eager PyTorch on a :class:`~flowplan.model.flow.FlowPlannerNet`.

    ``precision="bf16"`` runs both networks under bfloat16 autocast (CPUs with
    AVX512-BF16/AMX, or GPUs): on the 2-core Xeon here the paper-size encoder went
    from 134 to 59 ms at a relative error of ~7e-3 in c; the U-Net at batch 1 gained
    nothing (it did at batch 6: 58 -> 33 ms). ``device``: where the networks run
    (the sampler follows; the QP stays on the CPU).
    """

    name = "torch"

    def __init__(self, net, threads: int | None = None, *, precision: str = "fp32", device: str = "cpu"):
        if precision not in PRECISIONS:
            raise FlowplanError(f"precision {precision!r}: one of {', '.join(PRECISIONS)}")
        if threads:
            torch.set_num_threads(threads)
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.precision = precision
        self.norm_mean = net.norm_mean.detach().cpu().numpy()
        self.norm_std = net.norm_std.detach().cpu().numpy()

    def _autocast(self, encoder: bool = False):
        on = self.precision == "bf16" or (encoder and self.precision == "bf16-encoder")
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=on)

    @torch.no_grad()
    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        inputs = EncoderInputs(**{k: getattr(inputs, k).to(self.device) for k in ENCODER_INPUTS})
        with self._autocast(encoder=True):
            c, _, _ = self.net.encoder(inputs, goal.to(self.device))
        return c.float()

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        with self._autocast():
            v, log_sigma = self.net.velocity(z.to(self.device), t.to(self.device), c)
        return v.float(), log_sigma.float()


class OnnxBackend:
    """onnxruntime on the graphs written by :func:`flowplan.export.onnx.export_onnx`.

    One session per graph, with ``threads`` intra-op threads (default 1: at the
    planner's batch sizes a second thread bought less than its wake-ups cost for
    cpu-small; use 2 for the paper preset), no inter-op pool, and no spinning
    (idle ORT threads that spin slowed the QP that runs between network calls).
    Creating it sets torch to one thread: one inference runtime per process --
    torch's OpenMP pool, spinning after the sampler's small tensor ops, fought
    onnxruntime's threads and cost ~2x per velocity call.
    """

    name = "onnx"

    def __init__(self, directory: str | Path, threads: int | None = None):
        import onnxruntime as ort

        d = Path(directory)
        meta_path = d / "meta.json"
        if not meta_path.exists():
            raise FlowplanError(f"{d}: not an export directory (no meta.json); run `flowplan export`")
        self.meta = json.loads(meta_path.read_text())
        torch.set_num_threads(1)
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads or 1
        so.inter_op_num_threads = 1
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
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
