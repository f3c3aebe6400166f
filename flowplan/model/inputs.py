"""What the scene encoder reads: the encoder's half of a :class:`~flowplan.data.dataset.SceneBatch`
as a typed container (shapes as there), so every backend (eager, ONNX) feeds the same tensors."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from flowplan.data.dataset import SceneBatch


@dataclass(frozen=True)
class EncoderInputs:
    """The part of a :class:`SceneBatch` the scene encoder reads (shapes and validity as there)."""

    ctx_history: torch.Tensor
    ctx_history_valid: torch.Tensor
    ctx_type: torch.Tensor
    ctx_valid: torch.Tensor
    map_points: torch.Tensor
    map_points_valid: torch.Tensor
    map_type: torch.Tensor
    map_light: torch.Tensor
    map_valid: torch.Tensor
    agents_ctx_index: torch.Tensor
    goal: torch.Tensor
    route: torch.Tensor
    route_valid: torch.Tensor

    map_point_features = SceneBatch.map_point_features
    map_type_onehot = SceneBatch.map_type_onehot

    @staticmethod
    def of(batch: SceneBatch) -> "EncoderInputs":
        return EncoderInputs(**{k: getattr(batch, k) for k in ENCODER_INPUTS})

    def to(self, device) -> "EncoderInputs":
        return EncoderInputs(**{k: getattr(self, k).to(device) for k in ENCODER_INPUTS})


#: the SceneBatch fields the encoder reads, in the order of the ONNX graph's inputs
ENCODER_INPUTS = tuple(f.name for f in fields(EncoderInputs))
