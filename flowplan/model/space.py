"""The trajectory space the generators run in: how a joint future (B, S, Tf, 4) of the
ego and the N_o agents (S = 1 + N_o slots) maps to the flow variable z (B, S, L, 4) and back.

- ``states`` (the paper's layout): z is the future itself, normalised per step and channel
  with the training set's statistics (L = Tf). The per-step std grows from ~0.05 m at 0.1 s
  to ~36 m at 8 s, so a small residual of uncancelled noise becomes metres of jitter late in
  the horizon, and the loss nearly ignores the late steps in metres.
- ``residual-spline``: z holds the coefficients of a clamped cubic B-spline (L control points,
  :func:`~flowplan.paths.spline.bspline_basis`) of the *residual* of the future from a reference
  (:func:`~flowplan.paths.reference.reference_futures`: the ego's Hermite curve to its goal, each
  agent's constant velocity), each coefficient divided by its training-set std per slot group
  (ego, agents) and channel. Every sample is a smooth curve by construction; the network
  learns only what the scene changes about the reference, so an untrained model already plans
  the reference; and each slot's reference ties it to its own agent.

The residual's coefficients are a ridge-regularised least-squares fit over the valid steps of
each slot, so agents that leave the scene early still get coefficients (beyond their last
valid step the fit relaxes to the reference).
"""

from __future__ import annotations

import torch
from torch import nn

from flowplan.data.normalize import Normalizer
from flowplan.model.config import SpaceConfig
from flowplan.paths.reference import has_goal, reference_futures
from flowplan.paths.spline import bspline_basis

KINDS = ("states", "residual-spline")
REFERENCES = ("hermite", "route")
#: a slot's residual is fitted only when it has at least this many valid future steps
MIN_VALID_STEPS = 5


class TrajectorySpace(nn.Module):
    """encode (future -> z) and decode (z -> future) for one :class:`SpaceConfig`."""

    def __init__(self, cfg: SpaceConfig, num_agents: int, future: int, normalizer: Normalizer | None = None):
        super().__init__()
        if cfg.kind not in KINDS:
            raise ValueError(f"space kind {cfg.kind!r}: one of {', '.join(KINDS)}")
        if cfg.reference not in REFERENCES:
            raise ValueError(f"space reference {cfg.reference!r}: one of {', '.join(REFERENCES)}")
        self.cfg, self.slots, self.future = cfg, 1 + num_agents, future
        self.group = [0] + [1] * num_agents  # slot -> (ego, agents)
        if cfg.kind == "residual-spline":
            self.register_buffer("basis", bspline_basis(cfg.basis, future).float(), persistent=False)
            # per group: the ego, the agents (and with ``free_goal`` the ego planned without a goal)
            self.register_buffer("coef_scale", torch.ones(3 if cfg.free_goal else 2, cfg.basis, 4))
        norm = normalizer or Normalizer(torch.zeros(2, future, 4).numpy(), torch.ones(2, future, 4).numpy())
        # the per-step statistics of the states layout (the network's norm_mean / norm_std buffers)
        self._mean = torch.tensor(norm.mean[self.group], dtype=torch.float32)
        self._std = torch.tensor(norm.std[self.group], dtype=torch.float32)

    @property
    def length(self) -> int:
        """L: the time length of z."""
        return self.cfg.basis if self.cfg.kind == "residual-spline" else self.future

    # ------------------------------------------------------------------------ reference
    def reference(self, ego_now: torch.Tensor, goal: torch.Tensor, agents_now: torch.Tensor,
                  route: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor | None:
        """(B, S, Tf, 4) reference futures, or None for the ``states`` layout (which has none).
        ``route`` (points (B, R, 2), valid (B, R)) is read by the ``route`` reference."""
        if self.cfg.kind == "states":
            return None
        return reference_futures(ego_now, goal, agents_now, self.future,
                                 route=route if self.cfg.reference == "route" else None)

    def reference_of(self, batch, goal: torch.Tensor | None = None) -> torch.Tensor | None:
        """The references of a :class:`~flowplan.data.dataset.SceneBatch` (``goal`` replaces its goal)."""
        g = batch.goal if goal is None else goal
        return self.reference(batch.ego_history[:, -1], g, batch.agents_history[:, :, -1],
                              (batch.route, batch.route_valid))

    # ------------------------------------------------------------------------ maps
    def _scale(self, goal: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
        """The coefficient scales (S, L, 4), or (B, S, L, 4) where ``free_goal`` gives the ego slot of
        samples without a goal (an all-zero goal vector, ``goal`` (B, 6)) its own group's."""
        scale = self.coef_scale[self.group].to(like)
        if not self.cfg.free_goal or goal is None:
            return scale
        free = ~has_goal(goal)
        ego = torch.where(free[:, None, None], self.coef_scale[2].to(like), self.coef_scale[0].to(like))
        return torch.cat([ego[:, None], scale[1:].expand(len(goal), -1, -1, -1)], 1)

    def _fit(self, r: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        """Ridge least-squares B-spline coefficients (B, S, L, 4) of r (B, S, Tf, 4) with weights w (B, S, Tf)."""
        bm = self.basis.to(r.dtype)
        a = torch.einsum("tn,bst,tm->bsnm", bm, w, bm) + self.cfg.ridge * torch.eye(bm.shape[1], dtype=r.dtype,
                                                                                       device=r.device)
        rhs = torch.einsum("tn,bst,bstd->bsnd", bm, w, r)
        return torch.linalg.solve(a, rhs)

    def encode(self, x: torch.Tensor, valid: torch.Tensor, reference: torch.Tensor | None,
               goal: torch.Tensor | None = None):
        """(z (B, S, L, 4), z_valid (B, S, L)) of futures x (B, S, Tf, 4) valid where ``valid``
        (B, S, Tf); z is zero where not valid. ``goal`` (B, 6): which samples have none (``free_goal``)."""
        if self.cfg.kind == "states":
            z = (x - self._mean.to(x)) / self._std.to(x)
            return torch.where(valid[..., None], z, torch.zeros_like(z)), valid
        w = valid.to(x.dtype)
        r = torch.where(valid[..., None], x - reference, torch.zeros_like(x))
        zvalid = (valid.sum(-1) >= MIN_VALID_STEPS)[..., None].expand(*valid.shape[:2], self.length)
        z = self._fit(r, w) / self._scale(goal, x)
        return torch.where(zvalid[..., None], z, torch.zeros_like(z)), zvalid

    def decode(self, z: torch.Tensor, reference: torch.Tensor | None, goal: torch.Tensor | None = None) -> torch.Tensor:
        """Futures (B, S, Tf, 4) of z (B, S, L, 4): the exact inverse of :meth:`encode` on the fitted part."""
        if self.cfg.kind == "states":
            return z * self._std.to(z) + self._mean.to(z)
        coef = z * self._scale(goal, z)
        return reference + torch.einsum("tn,bsnd->bstd", self.basis.to(z), coef)

    @torch.no_grad()
    def fit_scale(self, batches) -> None:
        """Set ``coef_scale`` to the std of the residual coefficients over ``batches`` (SceneBatch
        iterable), per slot group, coefficient and channel (``residual-spline`` only)."""
        if self.cfg.kind == "states":
            return
        groups = self.coef_scale.shape[0]
        sums = torch.zeros(groups, self.length, 4, dtype=torch.float64)
        counts = torch.zeros(groups, 1, 1, dtype=torch.float64)
        for b in batches:
            valid = b.target_valid
            w = valid.to(torch.float64)
            ok = (valid.sum(-1) >= MIN_VALID_STEPS).double()  # (B, S)
            for g in range(groups):
                if g == 1:
                    continue
                ref = self.reference_of(b, None if g == 0 else torch.zeros_like(b.goal)).double()  # group 2: no goal
                r = torch.where(valid[..., None], b.target.double() - ref, torch.zeros_like(ref))
                c = self._fit(r, w) * ok[..., None, None]
                sums[g] += (c[:, 0] ** 2).sum(0)
                counts[g] += ok[:, 0].sum()
                if g == 0:
                    sums[1] += (c[:, 1:] ** 2).sum((0, 1))
                    counts[1] += ok[:, 1:].sum()
        std = (sums / counts.clamp_min(1)).sqrt()
        self.coef_scale.copy_(std.clamp_min(self.cfg.min_scale).float())
