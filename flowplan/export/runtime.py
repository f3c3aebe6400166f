"""onnxruntime on the graphs of :func:`flowplan.export.onnx.export_onnx`: the same
``encode`` / ``velocity`` interface as the eager backend, in torch tensors."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import onnxruntime as ort
import torch

from flowplan.core.errors import FlowplanError
from flowplan.model.inputs import EncoderInputs


@dataclass(frozen=True)
class OnnxOptions:
    """How the onnx backend runs: ``directory`` the export folder (None: the user cache, keyed
    by the checkpoint's content, exported there first if missing), ``providers`` onnxruntime's
    execution providers (None: the CPU; CUDA / TensorRT with onnxruntime-gpu)."""

    directory: str | Path | None = None
    providers: tuple[str, ...] | None = None


class OnnxBackend:
    """onnxruntime on the graphs written by :func:`flowplan.export.onnx.export_onnx`.

    One session per graph on ``providers`` (default the CPU), with ``threads`` intra-op threads (default 1: at the
    planner's batch sizes a second thread bought less than its wake-ups cost for
    cpu-small; use 2 for the paper preset), no inter-op pool, and no spinning
    (idle ORT threads that spin slowed the QP that runs between network calls).
    Creating it sets torch to one thread: one inference runtime per process --
    torch's OpenMP pool, spinning after the sampler's small tensor ops, fought
    onnxruntime's threads and cost ~2x per velocity call.
    """

    name = "onnx"
    device = torch.device("cpu")  # the sampler's tensors; onnxruntime's providers place the graphs
    needs_warm_up = False

    def precompile(self, shape: tuple[int, ...]) -> None:
        """Nothing to compile: the sessions are built with the backend."""

    def __init__(self, directory: str | Path, threads: int | None = None, providers: list[str] | None = None):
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
        # e.g. ["TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"] with onnxruntime-gpu
        providers = list(providers) if providers else ["CPUExecutionProvider"]
        missing = [p for p in providers if p not in ort.get_available_providers()]
        if missing:
            raise FlowplanError(f"onnxruntime {ort.__version__} here has no {', '.join(missing)} (available: "
                                f"{', '.join(ort.get_available_providers())}; the GPU ones need onnxruntime-gpu)")
        self.providers = providers
        try:
            self.encoder = ort.InferenceSession(str(d / self.meta["encoder"]), so, providers=providers)
            self.unet = ort.InferenceSession(str(d / self.meta["velocity"]), so, providers=providers)
            # the inputs the exporter kept (one the encoder never reads is dropped from the graph)
            self._encoder_inputs = [i.name for i in self.encoder.get_inputs()]
        except Exception as e:  # onnxruntime raises its own exception types
            raise FlowplanError(f"{d}: cannot load the ONNX graphs ({e})") from None

    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        """c (B, C) of the encoder graph (ONNX exports only c, not the tokens)."""
        feed = {}
        for k in self._encoder_inputs:
            v = goal if k == "goal" else getattr(inputs, k)
            feed[k] = v.cpu().numpy()
        (c,) = self.encoder.run(["c"], feed)
        return torch.from_numpy(c)

    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        v, log_sigma = self.unet.run(["v", "log_sigma"], {"z": z.contiguous().numpy(), "t": t.contiguous().numpy(),
                                                         "c": c.contiguous().numpy()})
        return torch.from_numpy(v), torch.from_numpy(log_sigma)
