"""Training-time augmentation of a :class:`~flowplan.data.dataset.SceneBatch` against a
planner's own drift (PlanTF's recipe), **state perturbation**: the ego's current pose is moved
(along, across, heading) and the whole sample is re-expressed in the frame of the moved pose;
the target keeps the logged future, reached from the moved state by a cubic Hermite correction
that decays to zero over ``recover_s`` seconds -- so the network learns to return to its lane,
comfortably. And **goal dropout**: the goal vector is zeroed (the "no goal" state: a real
goal's cos, sin have unit norm), so one network also plans from its route alone.

Each sample is drawn independently from the trainer's seeded generator (the same run gives
the same batches). Shapes as in the batch.
"""

from __future__ import annotations

from dataclasses import replace

import torch

from flowplan.core.constants import DT
from flowplan.data.dataset import SceneBatch
from flowplan.data.features import AgentChannel
from flowplan.model.config import AugmentConfig
from flowplan.paths.reference import hermite


def _rot(v: torch.Tensor, c: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Vectors v (B, ..., 2) rotated by the angle whose cos, sin are c, s (B,)."""
    shape = (-1,) + (1,) * (v.dim() - 2)
    c, s = c.view(shape), s.view(shape)
    return torch.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], -1)


def perturb(batch: SceneBatch, cfg: AugmentConfig, gen: torch.Generator) -> SceneBatch:
    """The batch with the ego's current state perturbed in a ``cfg.perturb`` fraction of its
    samples (uniform within +-``along`` / ``across`` metres and +-``heading`` rad) and every
    ego-frame field re-expressed in the perturbed frame; the ego's target future (and its dense
    target, context row 0) returns to the log over ``recover_s`` seconds."""
    b = batch.batch_size
    dev, f32 = batch.goal.device, batch.goal.dtype
    hit = (torch.rand(b, generator=gen, device=dev) < cfg.perturb).to(f32)
    u = torch.rand(b, 3, generator=gen, device=dev) * 2.0 - 1.0
    dx, dy = u[:, 0] * cfg.along * hit, u[:, 1] * cfg.across * hit
    dh = u[:, 2] * cfg.heading * hit
    if not bool(hit.any()):
        return batch
    e0 = torch.stack([dx, dy], -1)  # the moved pose, in the logged ego frame
    ch, sh = torch.cos(dh), torch.sin(dh)

    def to_new(p: torch.Tensor) -> torch.Tensor:  # logged-frame points (B, ..., 2) -> the perturbed frame
        shape = (-1,) + (1,) * (p.dim() - 2) + (2,)
        return _rot(p - e0.view(shape), ch, -sh)

    def states(x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:  # (B, ..., >= 4) states
        out = torch.cat([to_new(x[..., :2]), _rot(x[..., 2:4], ch, -sh), x[..., 4:]], -1)
        return out * valid[..., None].to(x.dtype)

    # the ego: its past moved with it (turned by dh), its future joined back to the log
    v0 = batch.ego_history[:, -1, 2:4]
    ev0 = _rot(v0, ch, sh) - v0
    steps = max(1, min(int(round(cfg.recover_s / DT)), batch.ego_future.shape[1]))
    corr = hermite(e0, ev0, torch.zeros_like(e0), torch.zeros_like(e0), steps, DT)  # (B, steps, 4)
    corr = torch.cat([corr, corr.new_zeros(b, batch.ego_future.shape[1] - steps, 4)], 1)

    def moved_past(x: torch.Tensor) -> torch.Tensor:  # (B, Th, >= 4) the ego's past, moved and turned
        return torch.cat([x[..., :2] + e0[:, None], _rot(x[..., 2:4], ch, sh), x[..., 4:]], -1)

    ego_h = states(moved_past(batch.ego_history), batch.ego_history_valid)
    ego_f = states(batch.ego_future + corr, batch.ego_future_valid)
    # the context agents turn with the frame; the ego (row 0) turned with it by dh, so its
    # headings relative to its own frame stay as logged
    heads = slice(AgentChannel.COS_H, AgentChannel.SIN_H + 1)
    others = batch.ctx_history[:, 1:]
    others = torch.cat([others[..., :heads.start], _rot(others[..., heads], ch, -sh), others[..., heads.stop:]], -1)
    ctx_h = states(torch.cat([moved_past(batch.ctx_history[:, 0])[:, None], others], 1), batch.ctx_history_valid)
    ctx_f = torch.cat([(batch.ctx_future[:, :1] + corr[:, None]), batch.ctx_future[:, 1:]], 1)
    ctx_f = states(ctx_f, batch.ctx_future_valid)

    g = batch.goal
    goal = torch.cat([to_new(g[:, 0:2]), _rot(g[:, 2:4], ch, -sh), _rot(g[:, 4:6], ch, -sh)], -1)
    o = batch.origin
    oc, os_ = torch.cos(o[:, 2]), torch.sin(o[:, 2])
    origin = torch.stack([o[:, 0] + (oc * dx - os_ * dy).to(o.dtype), o[:, 1] + (os_ * dx + oc * dy).to(o.dtype),
                          o[:, 2] + dh.to(o.dtype)], -1)
    return replace(
        batch, ego_history=ego_h, ego_future=ego_f,
        agents_history=states(batch.agents_history, batch.agents_history_valid),
        agents_future=states(batch.agents_future, batch.agents_future_valid),
        ctx_history=ctx_h, ctx_future=ctx_f,
        map_points=to_new(batch.map_points) * batch.map_points_valid[..., None].to(f32),
        route=to_new(batch.route) * batch.route_valid[..., None].to(f32),
        goal=goal, origin=origin)


def drop_goal(batch: SceneBatch, p: float, gen: torch.Generator | None) -> SceneBatch:
    """The batch with the goal vector zeroed (no goal) in a fraction ``p`` of its samples (all of
    them for ``p`` >= 1, drawing nothing from ``gen``)."""
    if p >= 1.0:
        return replace(batch, goal=torch.zeros_like(batch.goal))
    keep = torch.rand(batch.batch_size, generator=gen, device=batch.goal.device) >= p
    return replace(batch, goal=batch.goal * keep[:, None].to(batch.goal.dtype))


def augment(batch: SceneBatch, cfg: AugmentConfig, gen: torch.Generator) -> SceneBatch:
    """The batch as ``cfg`` augments it: :func:`perturb`, then :func:`drop_goal` (itself when both are off)."""
    if cfg.perturb > 0:
        batch = perturb(batch, cfg, gen)
    return drop_goal(batch, cfg.goal_dropout, gen) if cfg.goal_dropout > 0 else batch

