"""The eager PyTorch backend: every network call a planner makes, as public methods.

``encode(inputs, goal) -> c`` runs once per plan; the generators call
``velocity`` (flow), ``denoise`` (diffusion), ``consistency`` or ``decode``
(transformer) once per step. All take and return torch tensors (the samplers
are written in torch), under ``no_grad`` and the configured precision. The
onnxruntime backend (:class:`flowplan.export.runtime.OnnxBackend`) offers
``encode`` and ``velocity``, which is all the flow methods need.
"""

from __future__ import annotations

import torch

from flowplan.core.errors import FlowplanError
from flowplan.model.flow import SceneNet
from flowplan.model.inputs import EncoderInputs

#: "bf16-encoder": bf16 autocast for the encoder only (the U-Net at batch 1 was slower in bf16)
PRECISIONS = ("fp32", "bf16", "bf16-encoder")


class TorchBackend:
    """Eager PyTorch on any :class:`~flowplan.model.flow.SceneNet`.

    ``precision="bf16"`` runs the networks under bfloat16 autocast (CPUs with
    AVX512-BF16/AMX, or GPUs); ``"bf16-encoder"`` the encoder only. Measured
    speed-ups are in docs/planner.md. ``device``: where the networks run (the
    sampler follows; the QP stays on the CPU).
    """

    name = "torch"

    def __init__(self, net: SceneNet, threads: int | None = None, *, precision: str = "fp32", device: str = "cpu"):
        if precision not in PRECISIONS:
            raise FlowplanError(f"precision {precision!r}: one of {', '.join(PRECISIONS)}")
        if threads:
            torch.set_num_threads(threads)
        self.device = torch.device(device)
        self.net = net.to(self.device).eval()
        self.family = net.method
        self.precision = precision

    def autocast(self, encoder: bool = False):
        """The precision context of a network call (``encoder``: of the scene encoder)."""
        on = self.precision == "bf16" or (encoder and self.precision == "bf16-encoder")
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=on)

    def _need(self, what: str):
        fn = getattr(self.net, what, None)
        if fn is None:
            raise FlowplanError(f"a {self.family} network has no {what}()")
        return fn

    @torch.no_grad()
    def encode(self, inputs: EncoderInputs, goal: torch.Tensor) -> torch.Tensor:
        """c (B, C): the context vector of the scene and goal."""
        with self.autocast(encoder=True):
            c, _, _ = self.net.encoder(inputs.to(self.device), goal.to(self.device))
        return c.float()

    @torch.no_grad()
    def encode_tokens(self, inputs: EncoderInputs, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(tokens (B, N, d), valid (B, N)) after the encoder's transformer layers."""
        with self.autocast(encoder=True):
            _, tokens, valid = self.net.encoder(inputs.to(self.device), goal.to(self.device))
        return tokens.float(), valid

    @torch.no_grad()
    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        """(v like z, log_sigma (B,)) of the flow network, normalised units, flow time t (B,)."""
        fn = self._need("velocity")
        with self.autocast():
            v, log_sigma = fn(z.to(self.device), t.to(self.device), c)
        return v.float(), log_sigma.float()

    @torch.no_grad()
    def denoise(self, x: torch.Tensor, tau: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x0_hat of the diffusion network at diffusion time tau (B,)."""
        fn = self._need("denoise")
        with self.autocast():
            return fn(x, tau, c).float()

    @torch.no_grad()
    def consistency(self, x: torch.Tensor, sigma: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x0_hat of the consistency function at noise level sigma (B,)."""
        fn = self._need("consistency_fn")
        with self.autocast():
            return fn(x, sigma.double(), c).float()

    @torch.no_grad()
    def decode(self, tokens: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(modes (B, K, 1 + N_o, Tf, 4) normalised, scores (B, K)) of the transformer decoder."""
        fn = self._need("decode")
        with self.autocast():
            traj, scores = fn(tokens, valid)
        return traj.float(), scores.float()
