"""The paper's baselines on the same scene encoder (paper section V-C).

- :class:`DiffusionNet` (DDPM-10/20, DDIM): the goal-conditioned U-Net trained to
  predict the clean sample x0 from x_tau. x0 rather than noise prediction because
  the baselines sample in 4-20 steps: an eps-predictor's x0 estimate divides by
  sqrt(abar), which is ~0 near tau = 1, so its first (and most decisive) steps
  are the least accurate; and an x0 target is defined for the zero-filled padded
  agent slots, which the loss masks out anyway.
- :class:`ConsistencyNet` (consistency-guided): consistency training (no teacher;
  the target is the same network under stop-gradient at a lower noise level),
  started from the diffusion baseline's weights with a pair gap that shrinks
  during training (easy consistency tuning), pseudo-Huber distance.
- :class:`TransformerNet` (MTR decoder): K learned motion queries cross-attend
  to the encoder tokens; each mode is a joint future of ego + N_o agents with a
  score; winner-takes-all regression plus a score loss. It does not see the goal.

All share the encoder's dense-future auxiliary loss (beta_1) with the flow model.
"""

from __future__ import annotations

import torch
from torch import nn

from flowplan.data.dataset import SceneBatch
from flowplan.data.normalize import Normalizer
from flowplan.model.config import ModelConfig
from flowplan.model.encoder import mlp
from flowplan.model.flow import FlowPlannerNet, LossTerms, SceneNet, count_parameters, masked_error
from flowplan.paths.spline import bspline_basis
from flowplan.paths.consistency import boundary_scales, flow_time as cm_time, pair_sigma
from flowplan.paths.diffusion import alpha_bar, flow_time as diffusion_time


class DiffusionNet(FlowPlannerNet):
    """Same U-Net as the flow model (its variance head unused), x0-prediction."""

    method = "diffusion"

    def denoise(self, x: torch.Tensor, tau: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x0_hat (normalised) from x_tau; tau (B,) diffusion time, 1 = noise."""
        x0, _ = self.unet(x, diffusion_time(tau).to(x.dtype), c)
        return x0

    def loss(self, batch: SceneBatch, generator: torch.Generator | None = None, step: int = 0) -> LossTerms:
        lc = self.cfg.loss
        c, tokens, _ = self.encode(batch)
        x0, valid = self.normalized_target(batch)
        b = x0.shape[0]
        tau = torch.rand(b, generator=generator, device=x0.device, dtype=x0.dtype)
        a = alpha_bar(tau, self.cfg.diffusion.schedule_s).to(x0.dtype).view(b, 1, 1, 1)
        eps = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        x = a.sqrt() * x0 + (1 - a).sqrt() * eps
        err = masked_error(x0, self.denoise(x, tau, c), valid)
        main = err.mean()
        le = self.encoder_loss(batch, tokens)
        return LossTerms(lc.beta_encoder * le + lc.beta_flow * main, main, le, err.detach(), torch.zeros_like(err))


class ConsistencyNet(FlowPlannerNet):
    """f(x, sigma) = c_skip x + c_out G(x / sqrt(1 + sigma^2), t(sigma), c), G the U-Net as an
    x0-predictor on the diffusion baseline's inputs (see :mod:`flowplan.paths.consistency`)."""

    method = "consistency"

    def consistency_fn(self, x: torch.Tensor, sigma: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        cc = self.cfg.consistency
        c_skip, c_out, c_in = (v.to(x.dtype).view(-1, 1, 1, 1) for v in
                               boundary_scales(sigma, cc.sigma_min, cc.sigma_skip, cc.sigma_data))
        t = cm_time(sigma, self.cfg.diffusion.schedule_s).to(x.dtype)
        g, _ = self.unet(c_in * x, t, c)
        return c_skip * x + c_out * g

    def stage(self, step: int) -> int:
        """The pair schedule's stage at optimiser step ``step``."""
        cc = self.cfg.consistency
        return cc.first_stage + step // cc.halve_every

    def loss(self, batch: SceneBatch, generator: torch.Generator | None = None, step: int = 0) -> LossTerms:
        """Pseudo-Huber distance between f at (x0 + sigma z, sigma) and the same network under
        stop-gradient at (x0 + r z, r), same z, r = pair_sigma(sigma, stage). Uniform weight over
        sigma: Adam is blind to a constant factor, and 1 / (sigma - r) on a fixed grid (tried
        first) put the batch loss on the tiny-sigma pairs, which the boundary makes trivial."""
        lc, cc = self.cfg.loss, self.cfg.consistency
        c, tokens, _ = self.encode(batch)
        x0, valid = self.normalized_target(batch)
        b = x0.shape[0]
        ln = torch.randn(b, generator=generator, device=x0.device, dtype=torch.float64)
        s_hi = (cc.p_mean + cc.p_std * ln).exp().clamp(2 * cc.sigma_min, cc.sigma_max)
        s_lo = pair_sigma(s_hi, self.stage(step), cc.sigma_min, cc.q, cc.ratio_k)
        z = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        x_hi = x0 + s_hi.to(x0.dtype).view(b, 1, 1, 1) * z
        x_lo = x0 + s_lo.to(x0.dtype).view(b, 1, 1, 1) * z
        pred = self.consistency_fn(x_hi, s_hi, c)
        with torch.no_grad():
            target = self.consistency_fn(x_lo, s_lo, c.detach())
        d2 = ((pred - target) ** 2).mean(-1)  # (B, S, Tf)
        w = valid.float()
        per = ((d2 + cc.huber_c**2).sqrt() - cc.huber_c)  # pseudo-Huber
        main = ((per * w).sum((1, 2)) / w.sum((1, 2)).clamp_min(1)).mean()
        err = masked_error(x0, pred, valid)
        le = self.encoder_loss(batch, tokens)
        return LossTerms(lc.beta_encoder * le + lc.beta_flow * main, main, le, err.detach(), torch.zeros_like(err))


def wta_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, scores: torch.Tensor,
             score_weight: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Winner-takes-all: pred (B, K, S, Tf, D), target (B, S, Tf, D), valid (B, S, Tf), scores (B, K).
    Returns (loss, best mode (B,), regression error of the best mode (B,))."""
    sq = (pred - target[:, None]).pow(2).mean(-1)  # (B, K, S, Tf)
    w = valid[:, None].float()
    err = (sq * w).sum((2, 3)) / w.sum((2, 3)).clamp_min(1)  # (B, K)
    best = err.argmin(1)
    reg = err.gather(1, best[:, None]).squeeze(1)
    cls = nn.functional.cross_entropy(scores, best)
    return reg.mean() + score_weight * cls, best, reg


class _DecoderLayer(nn.Module):
    def __init__(self, d: int, heads: int):
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d, heads, batch_first=True)
        self.cross = nn.MultiheadAttention(d, heads, batch_first=True)
        self.n1, self.n2, self.n3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.ffn = mlp([d, 2 * d, d], act=nn.GELU)

    def forward(self, q: torch.Tensor, mem: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        h = self.n1(q)
        q = q + self.self_attn(h, h, h, need_weights=False)[0]
        h = self.n2(q)
        q = q + self.cross(h, mem, mem, key_padding_mask=pad, need_weights=False)[0]
        return q + self.ffn(self.n3(q))


class TransformerNet(SceneNet):
    """K motion queries -> K joint futures (B, K, 1 + N_o, Tf, 4) (normalised) and scores,
    through a cubic B-spline (``TransformerConfig.basis``) or directly."""

    method = "transformer"

    def __init__(self, cfg: ModelConfig, normalizer: Normalizer | None = None):
        super().__init__(cfg, normalizer)
        if cfg.space.kind != "states":
            raise ValueError("the transformer baseline has its own spline head: use space kind 'states'")
        tc, d = cfg.transformer, cfg.encoder.d_model
        self.queries = nn.Parameter(torch.randn(tc.modes, d) * 0.02)
        self.layers = nn.ModuleList([_DecoderLayer(d, tc.heads) for _ in range(tc.layers)])
        self.slots = 1 + cfg.num_agents
        per_slot = tc.basis if tc.basis > 0 else cfg.future
        self.head = mlp([d, 2 * d, self.slots * per_slot * cfg.state_dim])
        self.score = nn.Linear(d, 1)
        if tc.basis > 0:
            self.register_buffer("basis", bspline_basis(tc.basis, cfg.future).float(), persistent=False)
        else:
            self.basis = None

    def decode(self, tokens: torch.Tensor, token_valid: torch.Tensor):
        b = tokens.shape[0]
        q = self.queries[None].expand(b, -1, -1)
        pad = ~token_valid
        for layer in self.layers:
            q = layer(q, tokens, pad)
        k = q.shape[1]
        if self.basis is None:
            traj = self.head(q).view(b, k, self.slots, self.cfg.future, self.cfg.state_dim)
        else:  # (Tf, n) x (B, K, S, n, D): the normalised future as a cubic spline
            ctrl = self.head(q).view(b, k, self.slots, self.basis.shape[1], self.cfg.state_dim)
            traj = torch.einsum("tn,bksnd->bkstd", self.basis.to(ctrl.dtype), ctrl)
        return traj, self.score(q).squeeze(-1)

    def wta(self, traj: torch.Tensor, scores: torch.Tensor, batch: SceneBatch):
        """:func:`wta_loss` of normalised modes ``traj`` (B, K, S, Tf, 4) against the batch's
        future, in the configured ``loss_space``: (loss, best mode (B,), best-mode error (B,))."""
        tc = self.cfg.transformer
        x1, valid = self.normalized_target(batch)
        if tc.loss_space == "metric":  # world units over one scale per slot for (x, y) and for (vx, vy)
            sd = self.norm_std.mean(-2, keepdim=True)  # (S, 1, 4) time-mean std
            scale = torch.cat([sd[..., :2].mean(-1, keepdim=True).expand_as(sd[..., :2]),
                               sd[..., 2:].mean(-1, keepdim=True).expand_as(sd[..., 2:])], -1)
            traj = self.space.decode(traj, None) / scale  # the transformer's space is always 'states'
            x1 = torch.where(valid[..., None], batch.target, torch.zeros_like(batch.target)) / scale
        elif tc.loss_space != "normalized":
            raise ValueError(f"transformer loss_space {tc.loss_space!r}: metric | normalized")
        return wta_loss(traj, x1, valid, scores, tc.score_weight)

    def loss(self, batch: SceneBatch, generator: torch.Generator | None = None, step: int = 0) -> LossTerms:
        lc = self.cfg.loss
        _, tokens, valid_tok = self.encode(batch)
        traj, scores = self.decode(tokens, valid_tok)
        main, _, reg = self.wta(traj, scores, batch)
        le = self.encoder_loss(batch, tokens)
        return LossTerms(lc.beta_encoder * le + lc.beta_flow * main, main, le, reg.detach(), torch.zeros_like(reg))


NETS = {"flow": FlowPlannerNet, "diffusion": DiffusionNet, "consistency": ConsistencyNet,
        "transformer": TransformerNet}


def build_net(method: str, cfg: ModelConfig, normalizer: Normalizer | None = None) -> SceneNet:
    """The network of a training method (``RunConfig.method``: flow, diffusion, consistency, transformer)."""
    if method not in NETS:
        raise ValueError(f"method {method!r}: one of {', '.join(NETS)}")
    return NETS[method](cfg, normalizer)


def parameter_counts(cfg: ModelConfig, method: str = "flow") -> dict[str, int]:
    """Parameters in total, in the encoder, the decoder (the U-Net with its variance head, or
    the transformer decoder) and the dense head."""
    net = build_net(method, cfg)
    total, enc, dense = count_parameters(net), count_parameters(net.encoder), count_parameters(net.dense)
    return {"total": total, "encoder": enc, "decoder": total - enc - dense, "dense_head": dense}
