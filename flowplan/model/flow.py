"""The flow planner network: scene encoder + U-Net velocity field + variance
head + MTR-style dense future head, and the training losses (paper eq. 1,
eq. total_loss; docs/design.md section 3).

Flow time convention: t = 0 is noise, t = 1 is data; z_t = (1 - t) z_0 + t z_1;
target velocity z_1 - z_0; t has shape (B,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from flowplan.data.dataset import SceneBatch
from flowplan.data.normalize import Normalizer
from flowplan.model.config import LossConfig, ModelConfig
from flowplan.model.encoder import SceneEncoder, mlp
from flowplan.model.space import TrajectorySpace
from flowplan.model.unet import VelocityUNet
from flowplan.paths.flow import interpolate, target_velocity


@dataclass(frozen=True)
class LossTerms:
    total: torch.Tensor
    flow: torch.Tensor
    encoder: torch.Tensor
    error: torch.Tensor  # (B,) per-sample mean squared velocity error e
    log_sigma: torch.Tensor  # (B,)


def flow_loss(error: torch.Tensor, log_sigma: torch.Tensor, cfg: LossConfig,
              sigma_error: torch.Tensor | None = None) -> torch.Tensor:
    """Paper eq. 1: mean over the batch of e / (2 sigma) + log sigma.

    ``variance_coupling="coupled"``: exactly eq. 1 (the velocity gradient is
    weighted by 1 / sigma, as in AdaFlow). ``"detached"``: the velocity is
    trained on e itself and the variance term sees e without gradient, so a
    large predicted sigma cannot switch off learning in hard scenes. ``sigma_error``: the
    error sigma models when it is not e (``LossConfig.variance_target="ego"``; detached only).
    """
    log_sigma = log_sigma.clamp(cfg.min_log_sigma, cfg.max_log_sigma)
    inv = torch.exp(-log_sigma)
    if cfg.variance_coupling == "coupled":
        per = error * inv / 2 + log_sigma
    elif cfg.variance_coupling == "detached":
        target = error if sigma_error is None else sigma_error
        per = error + target.detach() * inv / 2 + log_sigma
    else:
        raise ValueError(f"variance_coupling {cfg.variance_coupling!r}: coupled | detached")
    if sigma_error is not None and cfg.variance_coupling == "coupled":
        raise ValueError("variance_target 'ego' needs variance_coupling 'detached'")
    return per.mean()


def masked_error(target_velocity: torch.Tensor, v: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B,) per-dimension mean of (target - v)^2 over valid (slot, step) entries."""
    sq = (target_velocity - v).pow(2).mean(-1)  # (B, S, Tf) mean over the state channels
    w = valid.float()
    return (sq * w).sum((1, 2)) / w.sum((1, 2)).clamp_min(1)


class SceneNet(nn.Module):
    """What every method shares: the scene encoder, the MTR-style dense future head
    (auxiliary loss) and the trajectory normalisation (buffers)."""

    method = "base"

    def __init__(self, cfg: ModelConfig, normalizer: Normalizer | None = None):
        super().__init__()
        self.cfg = cfg
        self.encoder = SceneEncoder(cfg.encoder, cfg.num_agents)
        d = cfg.encoder.d_model
        self.dense = mlp([d, 2 * d, cfg.future * 5])
        norm = normalizer or Normalizer(np.zeros((2, cfg.future, 4)), np.ones((2, cfg.future, 4)))
        idx = [0] + [1] * cfg.num_agents
        self.register_buffer("norm_mean", torch.tensor(norm.mean[idx], dtype=torch.float32))
        self.register_buffer("norm_std", torch.tensor(norm.std[idx], dtype=torch.float32))
        #: the generator's trajectory space (the network's input and output layout)
        self.space = TrajectorySpace(cfg.space, cfg.num_agents, cfg.future, norm)

    # ---------------------------------------------------------------- pieces
    def encode(self, batch: SceneBatch, goal: torch.Tensor | None = None):
        """(c (B, C), tokens, token_valid); ``goal`` (B, 6) replaces the batch's goal."""
        return self.encoder(batch, goal)

    def normalized_target(self, batch: SceneBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(x1 (B, 1 + N_o, L, 4) the joint future in the trajectory space, zero where invalid;
        valid (B, 1 + N_o, L)); L = Tf in the paper's ``states`` layout."""
        return self.space.encode(batch.target, batch.target_valid, self.space.reference_of(batch), batch.goal)

    def dense_future(self, tokens: torch.Tensor, num_ctx: int) -> torch.Tensor:
        """(B, C, Tf, 5): dx, dy (from the current position), log std, vx, vy."""
        b = tokens.shape[0]
        return self.dense(tokens[:, :num_ctx]).view(b, num_ctx, self.cfg.future, 5)

    # ------------------------------------------------------------------ loss
    def encoder_loss(self, batch: SceneBatch, tokens: torch.Tensor) -> torch.Tensor:
        """MTR-style dense future loss: Gaussian NLL on positions + L1 on velocities,
        for every valid context agent, in units of ``loss.dense_scale`` metres."""
        c = batch.ctx_valid.shape[1]
        pred = self.dense_future(tokens, c)
        scale = self.cfg.loss.dense_scale
        now = batch.ctx_history[:, :, -1, None, :2]
        target_xy = (batch.ctx_future[..., :2] - now) / scale
        valid = (batch.ctx_future_valid & batch.ctx_valid[..., None] & batch.ctx_history_valid[:, :, -1, None]).float()
        log_std = pred[..., 2].clamp(-3.0, 5.0)
        nll = (0.5 * ((target_xy - pred[..., :2]) / log_std.exp()[..., None]).pow(2) + log_std[..., None]).sum(-1)
        l1 = (batch.ctx_future[..., 2:] / scale - pred[..., 3:]).abs().sum(-1)
        return ((nll + l1) * valid).sum() / valid.sum().clamp_min(1)

    def forward(self, batch: SceneBatch, generator: torch.Generator | None = None, step: int = 0) -> LossTerms:
        """Training forward pass = :meth:`loss` (so DistributedDataParallel can wrap it). ``step``:
        the optimiser step, for losses with a schedule over training (consistency training's pair
        gap); passed in, never stored, so the model holds no loop state."""
        return self.loss(batch, generator, step)

    def loss(self, batch: SceneBatch, generator: torch.Generator | None = None,
             step: int = 0) -> LossTerms:  # pragma: no cover
        raise NotImplementedError


class FlowPlannerNet(SceneNet):
    """Encoder + velocity/variance U-Net + dense future head; normalisation stats as buffers."""

    method = "flow"

    def __init__(self, cfg: ModelConfig, normalizer: Normalizer | None = None):
        super().__init__(cfg, normalizer)
        slots = 1 + cfg.num_agents
        self.unet = VelocityUNet(cfg.unet, slots, cfg.state_dim, cfg.encoder.context_dim, self.space.length)

    def velocity(self, z: torch.Tensor, t: torch.Tensor, c: torch.Tensor):
        """(v (B, 1 + N_o, Tf, 4), log_sigma (B,)) in normalised units."""
        return self.unet(z, t, c)

    def loss(self, batch: SceneBatch, generator: torch.Generator | None = None, step: int = 0) -> LossTerms:
        """Total loss beta_1 * L_encoder + beta_2 * L_flow on one batch."""
        lc = self.cfg.loss
        c, tokens, _ = self.encode(batch)
        z1, valid = self.normalized_target(batch)
        b = z1.shape[0]
        z0 = torch.randn(z1.shape, generator=generator, device=z1.device, dtype=z1.dtype)
        t = torch.rand(b, generator=generator, device=z1.device, dtype=z1.dtype)
        zt = interpolate(z0, z1, t)
        v, log_sigma = self.velocity(zt, t, c)
        err = masked_error(target_velocity(z0, z1), v, valid)
        if lc.variance_target == "ego":  # sigma follows the ego's error; the velocity is trained on the joint one
            ego = masked_error(target_velocity(z0, z1)[:, :1], v[:, :1], valid[:, :1])
            lf = flow_loss(err, log_sigma, lc, sigma_error=ego)
        else:
            lf = flow_loss(err, log_sigma, lc)
        le = self.encoder_loss(batch, tokens)
        return LossTerms(lc.beta_encoder * le + lc.beta_flow * lf, lf, le, err.detach(), log_sigma.detach())


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
