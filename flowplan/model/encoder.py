"""MTR-style scene encoder (paper section IV-A, DESIGN.md section 3).

PointNet-style polyline encoders embed each context agent (its history
steps) and each map polyline (its points) into one token; transformer layers
mix all tokens (full attention, or local attention over the k nearest tokens
as in MTR); the goal pose is embedded separately; the ego token, pooled
agent and map tokens and the goal embedding are projected to the context
vector ``c``. The tokens are returned too, for the dense future head and
the transformer baseline.
"""

from __future__ import annotations

import torch
from torch import nn

from flowplan.data.dataset import SceneBatch
from flowplan.data.features import AgentChannel, MapType
from flowplan.data.types import ObjectType
from flowplan.model.config import EncoderConfig

NUM_OBJECT_TYPES = len(ObjectType)
NUM_LIGHTS = 4


def mlp(dims: list[int], act=nn.ReLU, last_act: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2 or last_act:
            layers.append(act())
    return nn.Sequential(*layers)


class PointNet(nn.Module):
    """(N, P, F) points with (N, P) validity -> (N, H) by a shared MLP and masked max-pool."""

    def __init__(self, in_dim: int, hidden: int, layers: int):
        super().__init__()
        self.pre = mlp([in_dim] + [hidden] * layers, last_act=True)
        self.post = mlp([2 * hidden, hidden, hidden])

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        h = self.pre(x)
        neg = torch.finfo(h.dtype).min
        pooled = torch.where(valid[..., None], h, neg).amax(dim=-2)
        pooled = torch.where(valid.any(-1, keepdim=True), pooled, torch.zeros_like(pooled))
        # second pass with the pooled feature (PointNet++ style), then pool again
        h2 = self.post(torch.cat([h, pooled[..., None, :].expand_as(h)], dim=-1))
        out = torch.where(valid[..., None], h2, neg).amax(dim=-2)
        return torch.where(valid.any(-1, keepdim=True), out, torch.zeros_like(out))


class EncoderLayer(nn.Module):
    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        d = cfg.d_model
        self.attn = nn.MultiheadAttention(d, cfg.heads, dropout=cfg.dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.ffn = mlp([d, cfg.ffn_mult * d, d], act=nn.GELU)

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor) -> torch.Tensor:
        h = self.norm1(x)
        a, _ = self.attn(h, h, h, attn_mask=attn_mask, need_weights=False)
        x = x + a
        return x + self.ffn(self.norm2(x))


class SceneEncoder(nn.Module):
    """SceneBatch -> (c (B, context_dim), tokens (B, C + M, d), token_valid (B, C + M))."""

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        agent_in = len(AgentChannel) + NUM_OBJECT_TYPES + 1  # + validity flag
        map_in = 6 + len(MapType) + NUM_LIGHTS
        self.agent_net = PointNet(agent_in, d, cfg.pointnet_layers)
        self.map_net = PointNet(map_in, d, cfg.pointnet_layers)
        self.pos = mlp([2, d, d])
        self.layers = nn.ModuleList([EncoderLayer(cfg) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(d)
        self.goal = mlp([6, d, d])
        self.project = mlp([4 * d, 2 * d, cfg.context_dim])

    def tokens(self, b: SceneBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(tokens (B, N, d), valid (B, N), positions (B, N, 2)) before the transformer."""
        bsz, c, th, _ = b.ctx_history.shape
        ctype = nn.functional.one_hot(b.ctx_type.clamp(0, NUM_OBJECT_TYPES - 1), NUM_OBJECT_TYPES).float()
        hv = b.ctx_history_valid
        agent_x = torch.cat([b.ctx_history, ctype[:, :, None].expand(-1, -1, th, -1), hv[..., None].float()], -1)
        agent_x = agent_x * hv[..., None]
        agent_tok = self.agent_net(agent_x.flatten(0, 1), hv.flatten(0, 1)).view(bsz, c, -1)
        agent_valid = b.ctx_valid & hv.any(-1)
        agent_pos = b.ctx_history[:, :, -1, :2]
        m, p = b.map_points.shape[1:3]
        light = nn.functional.one_hot(b.map_light.clamp(0, NUM_LIGHTS - 1), NUM_LIGHTS).float()
        map_x = torch.cat([b.map_point_features(), b.map_type_onehot()[:, :, None].expand(-1, -1, p, -1),
                           light[:, :, None].expand(-1, -1, p, -1)], -1) * b.map_points_valid[..., None]
        map_tok = self.map_net(map_x.flatten(0, 1), b.map_points_valid.flatten(0, 1)).view(bsz, m, -1)
        map_valid = b.map_valid & b.map_points_valid.any(-1)
        pv = b.map_points_valid[..., None].float()
        map_pos = (b.map_points * pv).sum(2) / pv.sum(2).clamp_min(1)
        tok = torch.cat([agent_tok, map_tok], 1)
        pos = torch.cat([agent_pos, map_pos], 1)
        return tok + self.pos(pos), torch.cat([agent_valid, map_valid], 1), pos

    def attention_mask(self, valid: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """(B * heads, N, N) additive mask: padded keys excluded; with ``knn`` only the k nearest."""
        bsz, n = valid.shape
        allowed = valid[:, None, :].expand(bsz, n, n).clone()
        if self.cfg.attention == "knn":
            d = torch.cdist(pos, pos)
            d = d.masked_fill(~valid[:, None, :], float("inf"))
            k = min(self.cfg.k_nearest, n)
            idx = d.topk(k, dim=-1, largest=False).indices
            near = torch.zeros_like(allowed).scatter_(-1, idx, True)
            allowed &= near
        # a query with no allowed key (a padded token) attends to itself to avoid NaN
        eye = torch.eye(n, dtype=torch.bool, device=valid.device)[None]
        allowed |= eye & ~allowed.any(-1, keepdim=True)
        mask = torch.zeros(allowed.shape, dtype=torch.float32, device=valid.device)
        mask = mask.masked_fill(~allowed, float("-inf"))
        return mask.repeat_interleave(self.cfg.heads, dim=0)

    def forward(self, b: SceneBatch, goal: torch.Tensor | None = None):
        tok, valid, pos = self.tokens(b)
        mask = self.attention_mask(valid, pos)
        for layer in self.layers:
            tok = layer(tok, mask)
        tok = self.norm(tok) * valid[..., None]
        c_ctx = b.ctx_valid.shape[1]
        ego = tok[:, 0]
        av = valid[:, :c_ctx, None].float()
        agents_mean = (tok[:, :c_ctx] * av).sum(1) / av.sum(1).clamp_min(1)
        mv = valid[:, c_ctx:, None]
        map_max = torch.where(mv, tok[:, c_ctx:], torch.finfo(tok.dtype).min).amax(1)
        map_max = torch.where(mv.any(1), map_max, torch.zeros_like(map_max))
        g = self.goal(b.goal if goal is None else goal)
        c = self.project(torch.cat([ego, agents_mean, map_max, g], -1))
        return c, tok, valid
