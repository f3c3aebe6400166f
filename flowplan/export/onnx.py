"""ONNX export of the flow planner's two networks (docs/design.md section 4).

``encoder.onnx``: the scene encoder, inputs :data:`ENCODER_INPUTS` (batch B
dynamic), output ``c`` (B, C). ``velocity.onnx``: one velocity + variance
evaluation, inputs ``z`` (B, 1 + N_o, Tf, 4), ``t`` (B,), ``c`` (B, C), outputs
``v`` (like z) and ``log_sigma`` (B,). ``meta.json`` holds the resolved config,
the normalisation statistics (the sampler works in normalised units), the
sampler calibration of the checkpoint and the parity measured at export.

Exported with the TorchScript-based exporter (``dynamo=False``), which needs
no extra packages; opset 18 (ScatterElements with max reduction, used by the
PointNet pooling).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import torch
from torch import nn

from flowplan.checkpoint import build_net, load_checkpoint
from flowplan.checkpoint.io import ONNX_FORMAT, VERSION
from flowplan.core.errors import FlowplanError
from flowplan.core.io import atomic_path
from flowplan.data.dataset import collate
from flowplan.data.features import FeatureConfig, sample_spec
from flowplan.export.runtime import OnnxBackend
from flowplan.model.inputs import ENCODER_INPUTS, EncoderInputs

OPSET = 18


class EncoderGraph(nn.Module):
    """The encoder with flat tensor inputs (ONNX has no dataclasses)."""

    def __init__(self, net):
        super().__init__()
        self.encoder = net.encoder
        for pn in (self.encoder.agent_net, self.encoder.map_net):
            pn.packed = False  # dense pooling: the same values, much faster in onnxruntime
        for layer in self.encoder.layers:
            layer.explicit = True  # masked softmax without exp(-inf): onnxruntime's slow path

    def forward(self, *tensors):
        """The :data:`ENCODER_INPUTS` in order (an encoder that ignores one, such as the slot
        index of a pooled context, leaves it out of the graph)."""
        inp = EncoderInputs(*tensors)
        c, _, _ = self.encoder(inp, inp.goal)
        return c


class VelocityGraph(nn.Module):
    def __init__(self, net):
        super().__init__()
        self.unet = net.unet

    def forward(self, z, t, c):
        return self.unet(z, t, c)


def example_inputs(features: FeatureConfig, batch: int = 2, seed: int = 0) -> EncoderInputs:
    """Random but plausible encoder inputs of a feature layout, some padding."""
    rng = np.random.default_rng(seed)
    spec = sample_spec(features)
    items = []
    for _ in range(batch):
        it = {}
        for name, (shape, dtype) in spec.items():
            if dtype == np.bool_:
                it[name] = rng.random(shape) < 0.7
            elif np.issubdtype(dtype, np.integer):
                it[name] = rng.integers(0, 4, shape).astype(dtype)
            else:
                it[name] = (rng.normal(0, 10, shape)).astype(dtype)
        it["ctx_valid"][0] = True
        it["ctx_history_valid"][0] = True
        items.append(it)
    return EncoderInputs.of(collate(items))


def export_onnx(checkpoint: str | Path, out: str | Path, *, check: bool = True) -> Path:
    """Write encoder.onnx, velocity.onnx and meta.json to ``out`` (atomically: a
    temporary folder renamed at the end). Returns ``out``."""
    out = Path(out)
    ck = load_checkpoint(checkpoint)
    if ck.kind == "onnx":
        raise FlowplanError(f"{checkpoint}: already an ONNX export")
    if ck.method != "flow":
        raise FlowplanError(f"{checkpoint}: a {ck.method} baseline; only the flow planner is exported")
    net = build_net(ck)
    with atomic_path(out) as tmp:
        tmp.mkdir()
        _write(net, ck, tmp, check)
    return out


def _write(net, ck, tmp: Path, check: bool) -> None:
    features = ck.features
    enc, vel = EncoderGraph(net).eval(), VelocityGraph(net).eval()
    inp = example_inputs(features)
    args = tuple(getattr(inp, k) for k in ENCODER_INPUTS)
    batch_axis = {k: {0: "batch"} for k in ENCODER_INPUTS}
    with torch.no_grad(), warnings.catch_warnings():
        # the tracer warns about shape checks (GroupNorm's, the U-Net's skip lengths): shapes other
        # than the batch are fixed by the feature layout, so freezing them is correct
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", DeprecationWarning)  # dynamo=False is chosen: see the module docstring
        torch.onnx.export(enc, args, tmp / "encoder.onnx", input_names=list(ENCODER_INPUTS), output_names=["c"],
                          dynamic_axes={**batch_axis, "c": {0: "batch"}}, opset_version=OPSET, dynamo=False)
        c = enc(*args)
        slots = 1 + net.cfg.num_agents
        z = torch.randn(2, slots, net.space.length, net.cfg.state_dim)
        t = torch.rand(2)
        torch.onnx.export(vel, (z, t, c), tmp / "velocity.onnx", input_names=["z", "t", "c"],
                          output_names=["v", "log_sigma"],
                          dynamic_axes={"z": {0: "batch"}, "t": {0: "batch"}, "c": {0: "batch"},
                                        "v": {0: "batch"}, "log_sigma": {0: "batch"}},
                          opset_version=OPSET, dynamo=False)
    for name in ("encoder.onnx", "velocity.onnx"):
        onnx.checker.check_model(str(tmp / name))
    meta = {"format": ONNX_FORMAT, "version": VERSION, "encoder": "encoder.onnx", "velocity": "velocity.onnx",
            "checkpoint": ck.source, "norm_mean": net.norm_mean.tolist(), "norm_std": net.norm_std.tolist(),
            "opset": OPSET, "torch": torch.__version__, "checkpoint_meta": ck.meta,
            # the trajectory space's fitted scales: the planner decodes the velocity graph's samples with them
            "space": {k: v.tolist() for k, v in net.space.state_dict().items()}}
    (tmp / "meta.json").write_text(json.dumps(meta))
    if check:
        meta["parity"] = parity(net, tmp, features)
        (tmp / "meta.json").write_text(json.dumps(meta))


@torch.no_grad()
def parity(net, directory: str | Path, features: FeatureConfig, batch: int = 3, seed: int = 1) -> dict[str, float]:
    """Largest |onnxruntime - eager| of c, v and log_sigma on random inputs of batch ``batch``
    (a batch size the export never saw, so the dynamic axis is exercised)."""
    threads = torch.get_num_threads()
    ob = OnnxBackend(directory, threads=1)  # sets torch to one thread (one runtime per process)
    torch.set_num_threads(threads)
    net = net.eval()
    inp = example_inputs(features, batch=batch, seed=seed)
    c_t = net.encoder(inp, inp.goal)[0]
    c_o = ob.encode(inp, inp.goal)
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(batch, 1 + net.cfg.num_agents, net.space.length, net.cfg.state_dim, generator=g)
    t = torch.rand(batch, generator=g)
    v_t, s_t = net.velocity(z, t, c_t)
    v_o, s_o = ob.velocity(z, t, c_t)
    return {"c": float((c_t - c_o).abs().max()), "v": float((v_t - v_o).abs().max()),
            "log_sigma": float((s_t - s_o).abs().max()), "c_scale": float(c_t.abs().max()),
            "v_scale": float(v_t.abs().max())}
