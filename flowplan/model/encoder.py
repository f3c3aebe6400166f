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
    """Polylines -> one vector each: a shared MLP over points, masked max-pool, a
    second MLP on [point, pooled], max-pool again (PointNet, as in MTR).

    Only valid points are computed (they are packed first: in our data about a
    third of the map point slots and a tenth of the agent slots are padding).
    Per-polyline features (type, signal state) enter the first layer as a bias
    per polyline, which equals concatenating them to every point but costs a
    fraction.
    """

    def __init__(self, point_dim: int, poly_dim: int, hidden: int, layers: int):
        super().__init__()
        self.hidden = hidden
        self.first = nn.Linear(point_dim, hidden)
        self.poly = nn.Linear(poly_dim, hidden, bias=False)
        self.pre = mlp([hidden] * layers, last_act=True) if layers > 1 else nn.Identity()
        self.post = mlp([2 * hidden, hidden, hidden])

    def _pool(self, h: torch.Tensor, owner: torch.Tensor, n: int) -> torch.Tensor:
        out = torch.full((n, self.hidden), float("-inf"), dtype=h.dtype, device=h.device)
        out = out.scatter_reduce(0, owner[:, None].expand(-1, self.hidden), h, reduce="amax", include_self=True)
        return torch.where(torch.isfinite(out), out, torch.zeros_like(out))

    def forward(self, x: torch.Tensor, valid: torch.Tensor, poly: torch.Tensor) -> torch.Tensor:
        """x (N, P, F) points, valid (N, P), poly (N, G) per-polyline features -> (N, H); zeros if empty."""
        n, p, f = x.shape
        flat = valid.reshape(-1).nonzero().squeeze(1)
        owner = flat // p
        h = torch.relu(self.first(x.reshape(-1, f)[flat]) + self.poly(poly)[owner])
        h = self.pre(h)
        pooled = self._pool(h, owner, n)
        h2 = self.post(torch.cat([h, pooled[owner]], dim=-1))
        return self._pool(h2, owner, n)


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
        self.agent_net = PointNet(len(AgentChannel) + 1, NUM_OBJECT_TYPES, d, cfg.pointnet_layers)
        self.map_net = PointNet(6, len(MapType) + NUM_LIGHTS, d, cfg.pointnet_layers)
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
        # per step: the state channels and the step's age (so the pooled token knows which step is "now")
        age = torch.linspace(-1.0, 0.0, th, device=hv.device).expand(bsz, c, th)
        agent_x = torch.cat([b.ctx_history, age[..., None]], -1)
        agent_tok = self.agent_net(agent_x.flatten(0, 1), hv.flatten(0, 1), ctype.flatten(0, 1)).view(bsz, c, -1)
        agent_valid = b.ctx_valid & hv.any(-1)
        agent_pos = b.ctx_history[:, :, -1, :2]
        m = b.map_points.shape[1]
        light = nn.functional.one_hot(b.map_light.clamp(0, NUM_LIGHTS - 1), NUM_LIGHTS).float()
        poly = torch.cat([b.map_type_onehot(), light], -1)
        map_tok = self.map_net(b.map_point_features().flatten(0, 1), b.map_points_valid.flatten(0, 1),
                               poly.flatten(0, 1)).view(bsz, m, -1)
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
            allowed = allowed & near
        # a query with no allowed key (a padded token) attends to itself to avoid NaN
        ar = torch.arange(n, device=valid.device)
        eye = (ar[:, None] == ar[None, :])[None]  # not torch.eye: onnxruntime has no bool EyeLike
        allowed = allowed | (eye & ~allowed.any(-1, keepdim=True))  # out of place: exportable to ONNX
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
