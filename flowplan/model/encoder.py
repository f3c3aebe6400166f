"""MTR-style scene encoder (paper section IV-A, docs/design.md section 3).

PointNet-style polyline encoders embed each context agent (its history
steps) and each map polyline (its points) into one token; transformer layers
mix all tokens (full attention, or local attention over the k nearest tokens
as in MTR); the goal pose is embedded separately; the ego token, pooled
agent and map tokens and the goal embedding are projected to the context
vector ``c``. The tokens are returned too, for the dense future head and
the transformer baseline.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from flowplan.core.constants import NUM_AGENTS
from flowplan.core.jit import COMPILED, njit
from flowplan.data.dataset import SceneBatch, polyline_point_features
from flowplan.data.features import AgentChannel, MapType
from flowplan.data.types import ObjectType
from flowplan.model.config import EncoderConfig
from flowplan.model.precision import bf16_linear_copy, linear, row_bucket

NUM_OBJECT_TYPES = len(ObjectType)
NUM_LIGHTS = 4


def relu_(x: torch.Tensor) -> torch.Tensor:
    """In-place ReLU. A bf16 tensor on the CPU outside autograd goes through its int16 view: the
    sign bit alone says whether a bf16 number is negative, and PyTorch's int16 clamp is
    vectorised where its bf16 one is not -- 0.12 against 0.52 ms over the paper map PointNet's
    9280 x 256 activations, the same values (but a NaN with its sign bit set becomes 0)."""
    if (x.dtype == torch.bfloat16 and x.device.type == "cpu" and not torch.jit.is_tracing()
            and not (x.requires_grad and torch.is_grad_enabled())):
        x.view(torch.int16).clamp_min_(0)
        return x
    return torch.relu_(x)


class InplaceReLU(nn.Module):
    """:func:`relu_` as a layer (parameter-free: checkpoints of nn.ReLU layers load unchanged)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return relu_(x)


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
        # in-place ReLUs: over every point, a new tensor per activation cost as much as the ReLU
        self.pre = mlp([hidden] * layers, act=InplaceReLU, last_act=True) if layers > 1 else nn.Identity()
        self.post = mlp([2 * hidden, hidden, hidden], act=InplaceReLU)

    def _pool(self, h: torch.Tensor, owner: torch.Tensor, n: int, empty: torch.Tensor | None) -> torch.Tensor:
        """(n, H) the max over each polyline's rows of h (R, H) (owner (R,): their polylines), 0 for
        a polyline without any. ``empty`` (n,): which have none; None where h >= 0 (after a ReLU):
        a pool started at 0 then gives the same maxima (and 0 for an empty polyline) without the
        -inf start and the pass that clears it (~0.4 of 0.7 ms over the paper map's points)."""
        idx = owner[:, None].expand(-1, self.hidden)
        if empty is None:
            return h.new_zeros(n, self.hidden).scatter_reduce_(0, idx, h, reduce="amax", include_self=True)
        out = torch.full((n, self.hidden), float("-inf"), dtype=h.dtype, device=h.device)
        return out.scatter_reduce_(0, idx, h, reduce="amax", include_self=True).masked_fill(empty[:, None], 0.0)

    #: True: compute only the valid points (gather + scatter-max; fastest in eager PyTorch).
    #: False: compute every point slot and mask before the max -- the same values, but only
    #: dense ops, which onnxruntime runs much faster than its ScatterElements (set by the export)
    packed: bool = True

    def forward(self, x: torch.Tensor, valid: torch.Tensor, poly: torch.Tensor) -> torch.Tensor:
        """x (N, P, F) points, valid (N, P), poly (N, G) per-polyline features -> (N, H); zeros if empty."""
        if not self.packed:
            return self._dense(x, valid, poly)
        n, p, f = x.shape
        flat = valid.reshape(-1).nonzero().squeeze(1)
        bucket = row_bucket(x)
        pad = -flat.shape[0] % bucket if bucket > 1 else 0
        if pad and flat.shape[0]:  # repeats of the last valid point: the max-pools do not change
            flat = torch.cat([flat, flat[-1:].expand(pad)])
        owner = flat // p
        # index_select, not x[idx]: the row gathers of advanced indexing were the slower op inside ticks.
        # The per-polyline term (with the first layer's bias) enters each point's GEMM as its
        # addend (addmm): one kernel instead of a GEMM and a separate add over every point
        # (the add alone took ~2 ms of the paper-size map PointNet under bf16)
        per_poly = nn.functional.linear(poly, self.poly.weight, self.first.bias)
        h = relu_(torch.addmm(torch.index_select(per_poly, 0, owner),
                              torch.index_select(x.reshape(-1, f), 0, flat), self.first.weight.t()))
        h = self.pre(h)  # >= 0: it ends in a ReLU
        pooled = self._pool(h, owner, n, None)
        lin = self.post[0]
        h2 = torch.addmm(torch.index_select(self._pooled_term(pooled), 0, owner), h, lin.weight[:, :self.hidden].t())
        return self._pool(self.post[1:](h2), owner, n, ~valid.any(-1))

    # post(cat([h, pooled])) with the first layer split into its two halves: the pooled
    # half is computed once per polyline instead of once per point (same parameters)
    def _pooled_term(self, pooled: torch.Tensor) -> torch.Tensor:
        lin = self.post[0]
        return nn.functional.linear(pooled, lin.weight[:, self.hidden:], lin.bias)

    def _post(self, h: torch.Tensor, pooled_term: torch.Tensor) -> torch.Tensor:
        lin = self.post[0]
        return self.post[1:](nn.functional.linear(h, lin.weight[:, :self.hidden]) + pooled_term)


    def _dense(self, x: torch.Tensor, valid: torch.Tensor, poly: torch.Tensor) -> torch.Tensor:
        # masks as float arithmetic, not Where: onnxruntime's broadcasting Where was the slowest op.
        # h >= 0 (it ends in a ReLU), so zeroing invalid points leaves the max of the valid
        # ones, and an empty polyline pools to 0 as on the packed path
        m = valid[..., None].to(x.dtype)
        h = torch.relu(self.first(x) + self.poly(poly)[:, None])
        h = self.pre(h)
        pooled = (h * m).amax(1, keepdim=True)
        h2 = self._post(h, self._pooled_term(pooled))
        out = (h2 + (m - 1.0) * 1e30).amax(1)  # invalid points sink below every valid value
        return out * m.amax(1)


class FullAttention(NamedTuple):
    """Every query attends every key of ``keys`` (B, 1, 1, N) bool (None: every token); ``bias``
    the same mask as (B, 1, 1, N) additive, for the export's explicit path (None elsewhere)."""

    keys: torch.Tensor | None
    bias: torch.Tensor | None = None


class KnnAttention(NamedTuple):
    """Each query attends its k nearest valid tokens, gathered (O(N k)): ``idx`` (B, N, k), ``ok``
    (B, N, k) which of them count."""

    idx: torch.Tensor
    ok: torch.Tensor


class BlockAttention(NamedTuple):
    """One sample's local attention in spatial blocks (:func:`knn_blocks`): ``order`` (n,) the
    queries in block order, ``queries`` (nb, block), ``keys`` (nb, kmax), ``bias`` (nb, 1, block,
    kmax) additive."""

    order: torch.Tensor
    queries: torch.Tensor
    keys: torch.Tensor
    bias: torch.Tensor


class EncoderLayer(nn.Module):
    """Pre-norm transformer layer. Attention is either full (every valid token; an
    (B, N, N) mask) or local over each token's k nearest tokens, computed on the
    gathered neighbours -- O(N k) instead of O(N^2), which matters at the paper's
    896 tokens. Both use the parameters of one ``nn.MultiheadAttention``."""

    #: False: full attention through nn.MultiheadAttention (fused in eager PyTorch).
    #: True: the same attention written out with a masked softmax that never takes
    #: exp(-inf) -- onnxruntime's Softmax slows down ~4x on masked (-inf) inputs (set by the export)
    explicit: bool = False

    def __init__(self, cfg: EncoderConfig):
        super().__init__()
        d = cfg.d_model
        self.heads = cfg.heads
        self.attn = nn.MultiheadAttention(d, cfg.heads, dropout=cfg.dropout, batch_first=True)
        self.norm1 = nn.LayerNorm(d)
        self.norm2 = nn.LayerNorm(d)
        self.ffn = mlp([d, cfg.ffn_mult * d, d], act=nn.GELU)

    def _qkv(self, h: torch.Tensor):
        b, n, d = h.shape
        q, k, v = linear(h, self.attn.in_proj_weight, self.attn.in_proj_bias, self.attn).chunk(3, dim=-1)
        dh = d // self.heads
        return (q.view(b, n, self.heads, dh), k.view(b, n, self.heads, dh), v.view(b, n, self.heads, dh), dh)

    def _local(self, h: torch.Tensor, idx: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        """idx (B, N, k) neighbour indices, ok (B, N, k) which of them count."""
        b, n, d = h.shape
        q, k, v, dh = self._qkv(h)
        kk = idx.shape[-1]
        # row gather on (B * N, d) -- an index per neighbour, not per channel (GatherElements
        # with expanded indices took ~40 ms of the paper-size encoder in onnxruntime)
        flat = (idx + (torch.arange(b, device=idx.device) * n)[:, None, None]).reshape(-1)
        kg = torch.index_select(k.reshape(b * n, d), 0, flat).view(b, n, kk, self.heads, dh)
        vg = torch.index_select(v.reshape(b * n, d), 0, flat).view(b, n, kk, self.heads, dh)
        score = (q[:, :, None] * kg).sum(-1) / math.sqrt(dh)  # (B, N, k, H)
        w = _masked_softmax(score, ok[..., None], dim=2)
        out = (w[..., None] * vg).sum(2).reshape(b, n, d)
        return self.attn.out_proj(out)

    def _full(self, h: torch.Tensor, keys: torch.Tensor) -> torch.Tensor:
        """keys (B, 1, 1, N): which tokens every query may attend (a key-padding mask, broadcast
        over heads and queries: a (B * heads, N, N) mask for nn.MultiheadAttention cost more to
        build and copy than the attention itself at batch 1), or a (B, 1, N, N) mask (bool, or
        additive: -inf where not) of each query's own keys. The parameters of ``self.attn``."""
        b, n, d = h.shape
        q, k, v, _ = self._qkv(h)
        p = self.attn.dropout if self.training else 0.0
        out = nn.functional.scaled_dot_product_attention(q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2),
                                                         attn_mask=keys, dropout_p=p)
        return self.attn.out_proj(out.transpose(1, 2).reshape(b, n, d))

    def _full_explicit(self, h: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """bias (B, 1, 1, N): 0 where a query may attend a key, -1e30 where not."""
        b, n, d = h.shape
        q, k, v, dh = self._qkv(h)
        q, k, v = q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2)  # (B, H, N, dh)
        score = torch.matmul(q * (1.0 / math.sqrt(dh)), k.transpose(2, 3))  # (B, H, N, N)
        # additive mask, clipped so exp never sees the huge negatives onnxruntime handles slowly;
        # a masked key keeps a weight below exp(-80) ~ 2e-35, i.e. nothing in float32
        score = score + bias
        w = torch.exp(torch.clamp(score - score.amax(-1, keepdim=True), min=-80.0))
        out = torch.matmul(w / w.sum(-1, keepdim=True), v).transpose(1, 2).reshape(b, n, d)
        return self.attn.out_proj(out)

    def _blocked(self, h: torch.Tensor, order: torch.Tensor, queries: torch.Tensor, keys: torch.Tensor,
                 bias: torch.Tensor) -> torch.Tensor:
        """Local attention of one sample's tokens h (1, n, d) in blocks (:func:`knn_blocks`): each
        block of queries attends over the union of its queries' neighbours, masked to each query's
        own -- the same function as the (1, 1, n, n) mask, at a fraction of its work."""
        _, n, d = h.shape
        q, k, v, dh = self._qkv(h)
        nb, bq = queries.shape
        kmax = keys.shape[1]
        qg = torch.index_select(q[0], 0, queries.reshape(-1)).view(nb, bq, self.heads, dh).transpose(1, 2)
        kg = torch.index_select(k[0], 0, keys.reshape(-1)).view(nb, kmax, self.heads, dh).transpose(1, 2)
        vg = torch.index_select(v[0], 0, keys.reshape(-1)).view(nb, kmax, self.heads, dh).transpose(1, 2)
        o = nn.functional.scaled_dot_product_attention(qg, kg, vg, attn_mask=bias.to(qg.dtype))
        m = order.shape[0]  # the tokens that are queries; h may carry zero rows after them (row_bucket)
        o = o.transpose(1, 2).reshape(nb * bq, d)[:m]  # the queries in ``order``; the rest is padding
        out = o.new_empty(n, d) if m == n else o.new_zeros(n, d)
        return self.attn.out_proj(out.index_copy_(0, order, o)[None])

    def forward(self, x: torch.Tensor, attention: FullAttention | KnnAttention | BlockAttention) -> torch.Tensor:
        """``attention``: from :meth:`SceneEncoder.attention` (or :meth:`SceneEncoder._compact_layers`)."""
        h = self.norm1(x)
        if isinstance(attention, BlockAttention):
            a = self._blocked(h, *attention)
        elif isinstance(attention, KnnAttention):
            a = self._local(h, attention.idx, attention.ok)
        elif self.explicit:
            a = self._full_explicit(h, attention.bias)
        else:
            a = self._full(h, attention.keys)
        x = x + a
        return x + self.ffn(self.norm2(x))


@njit(cache=True)
def _nearest_exact(p: np.ndarray, k: int) -> np.ndarray:
    """(n, k) the k nearest of each of p's (n, 2) points by exact float64 squared distance,
    nearest first, ties to the lower index (k <= n). The points are binned into square cells
    (~2 each); a query visits rings of cells around its own until the k-th distance it holds is
    shorter than the way to any cell not visited yet. Equal to a scan of all pairs (tests)."""
    n = p.shape[0]
    x, y = p[:, 0].copy(), p[:, 1].copy()
    x0, y0 = x.min(), y.min()
    w, hgt = x.max() - x0, y.max() - y0
    h = max(np.sqrt(max(w * hgt, 1e-12) / max(n / 2.0, 1.0)), max(w, hgt) / 1024.0, 1e-6)
    nx, ny = int(w / h) + 1, int(hgt / h) + 1
    cx, cy = np.empty(n, np.int64), np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for i in range(n):
        cx[i] = min(int((x[i] - x0) / h), nx - 1)
        cy[i] = min(int((y[i] - y0) / h), ny - 1)
        start[cy[i] * nx + cx[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    pts = np.empty(n, np.int64)  # by cell, each cell's points in index order
    for i in range(n):
        c = cy[i] * nx + cx[i]
        pts[fill[c]] = i
        fill[c] += 1
    out = np.empty((n, k), np.int64)
    best = np.empty(k)
    slack = 1e-9 * (1.0 + abs(x0) + abs(y0) + w + hgt)  # the binning's rounding, on the safe side
    for i in range(n):
        xi, yi, ci, cj = x[i], y[i], cx[i], cy[i]
        held, r = 0, 0
        while True:
            for gy in range(max(cj - r, 0), min(cj + r, ny - 1) + 1):
                step = 1 if (gy == cj - r or gy == cj + r) else 2 * r  # ring r: its rim only
                gx = ci - r
                while gx <= ci + r:
                    if 0 <= gx < nx:
                        c = gy * nx + gx
                        for q in range(start[c], start[c + 1]):
                            j = pts[q]
                            dx, dy = x[j] - xi, y[j] - yi
                            d = dx * dx + dy * dy  # kept if before the k-th by (distance, index)
                            if held == k and (d > best[k - 1] or (d == best[k - 1] and j > out[i, k - 1])):
                                continue
                            at = held if held < k else k - 1
                            while at > 0 and (best[at - 1] > d or (best[at - 1] == d and out[i, at - 1] > j)):
                                if at < k:
                                    best[at] = best[at - 1]
                                    out[i, at] = out[i, at - 1]
                                at -= 1
                            best[at] = d
                            out[i, at] = j
                            if held < k:
                                held += 1
                    gx += step
            # every point not visited yet lies beyond a side of the square of rings 0..r
            m = np.inf
            if ci - r > 0:
                m = min(m, xi - (x0 + (ci - r) * h))
            if ci + r < nx - 1:
                m = min(m, x0 + (ci + r + 1) * h - xi)
            if cj - r > 0:
                m = min(m, yi - (y0 + (cj - r) * h))
            if cj + r < ny - 1:
                m = min(m, y0 + (cj + r + 1) * h - yi)
            if m == np.inf or (held == k and m - slack > 0 and (m - slack) ** 2 > best[k - 1]):
                break
            r += 1
    return out


def nearest(pos: torch.Tensor, k: int) -> torch.Tensor:
    """(n, k) indices of each of the n positions' (n, 2) k nearest (itself included; k <= n), in
    no particular order; of tokens tied at the k-th distance the lower indices. By exact float64
    distances on the CPU, whatever device ``pos`` is on: a compiled grid search (0.5 ms for the
    paper's ~700 tokens, against 1.5 ms for scipy's k-d tree query and 2.5 ms for a distance
    matrix and its top-k, docs/planner.md)."""
    n = pos.shape[0]
    if k > n:
        raise ValueError(f"nearest: k = {k} neighbours of {n} positions")
    p = np.ascontiguousarray(pos.detach().cpu().to(torch.float64).numpy())
    return torch.from_numpy(_nearest_exact(p, k)).to(pos.device)


@njit(cache=True)
def _block_keys(nbr: np.ndarray, queries: np.ndarray, n: int):
    """The keys of :func:`knn_blocks`' blocks: for block b of queries (nb, block) with neighbours
    nbr (n, k), keys[b] its queries' neighbours in order of first appearance (padded with its
    first), allowed[b, i, j] whether query i of b has key j among its own."""
    nb, block = queries.shape
    k = nbr.shape[1]
    stamp = np.full(n, -1, np.int64)
    col = np.zeros(n, np.int64)
    members = np.empty((nb, block * k), np.int64)
    count = np.zeros(nb, np.int64)
    for b in range(nb):
        c = 0
        for i in range(block):
            for j in range(k):
                t = nbr[queries[b, i], j]
                if stamp[t] != b:
                    stamp[t] = b
                    members[b, c] = t
                    c += 1
        count[b] = c
    kmax = count.max()
    keys = np.empty((nb, kmax), np.int64)
    allowed = np.zeros((nb, block, kmax), np.bool_)
    for b in range(nb):
        for c in range(kmax):
            t = members[b, c] if c < count[b] else members[b, 0]
            keys[b, c] = t
            if c < count[b]:
                col[t] = c
        for i in range(block):
            for j in range(k):
                allowed[b, i, col[nbr[queries[b, i], j]]] = True
    return keys, allowed


_WARMED = False  # whether this process has run the compiled neighbour kernels (warm_up)


def warm_up() -> None:
    """Run :func:`knn_blocks`' compiled kernels once per process: numba compiles them (~3 s on a
    fresh install) or loads them from its cache (~0.2 s) here rather than in a planner's first
    tick."""
    global _WARMED
    if not _WARMED and COMPILED:
        _WARMED = True
        knn_blocks(torch.arange(16.0).view(8, 2), 3, 4)


def knn_blocks(pos: torch.Tensor, k: int, block: int = 64):
    """Exact local attention of one sample's n tokens (every one valid), positions pos (n, 2),
    over each token's k nearest, laid out in blocks: the queries in Z-order (Morton code of their
    positions), ``block`` at a time; each block's keys are the union of its queries' neighbours
    (spatially close queries share most of them), and an additive mask keeps each query to its
    own. At the paper's ~700 valid tokens and k = 16 a block of 64 queries needs ~150 keys
    instead of all 700 (docs/planner.md). Returns (order (n,) the queries in block order,
    queries (nb, block) padded with the last, keys (nb, kmax), bias (nb, 1, block, kmax) 0 / -inf)."""
    n = pos.shape[0]
    k = min(k, n)
    idx = nearest(pos, k)
    lo = pos.amin(0)
    cell = ((pos - lo) / (pos.amax(0) - lo).clamp_min(1e-6) * 1023).long()  # 10 bits per axis
    code = torch.zeros(n, dtype=torch.long, device=pos.device)
    for bit in range(10):
        code |= (((cell[:, 0] >> bit) & 1) << (2 * bit)) | (((cell[:, 1] >> bit) & 1) << (2 * bit + 1))
    order = code.argsort()
    nb = -(-n // block)
    queries = torch.cat([order, order[-1:].expand(nb * block - n)]).view(nb, block)
    keys, allowed = (torch.from_numpy(a).to(pos.device)
                     for a in _block_keys(idx.cpu().numpy(), queries.cpu().numpy(), n))
    bias = torch.zeros(allowed.shape, dtype=pos.dtype, device=pos.device).masked_fill_(~allowed, float("-inf"))
    return order, queries, keys, bias[:, None]


def _masked_softmax(score: torch.Tensor, ok: torch.Tensor, dim: int) -> torch.Tensor:
    """Softmax over ``dim`` of the entries where ``ok``; zero elsewhere. Every row has at
    least one ok entry (the encoder guarantees it). Float arithmetic only: no exp(-inf)
    and no Where, both slow in onnxruntime."""
    okf = ok.to(score.dtype)
    m = (score + (okf - 1.0) * 1e30).amax(dim, keepdim=True)
    e = torch.exp((score - m) * okf) * okf
    return e / e.sum(dim, keepdim=True)


#: what :attr:`EncoderConfig.ego_history` can be
EGO_HISTORY = ("full", "current")


class SceneEncoder(nn.Module):
    """SceneBatch -> (c (B, context_dim), tokens (B, C + M, d), token_valid (B, C + M)).

    c is projected from the ego token, the tokens of the N_o predicted agents in slot order
    (zeros for an empty slot), the map max-pool and the goal, so the generator knows which agent
    sits in which predicted slot (the paper's layout). The map PointNet sees the polylines in the
    ego frame, as MTR."""

    def __init__(self, cfg: EncoderConfig, num_agents: int = NUM_AGENTS):
        super().__init__()
        self.cfg = cfg
        self.num_agents = num_agents
        d = cfg.d_model
        self.agent_net = PointNet(len(AgentChannel) + 1, NUM_OBJECT_TYPES, d, cfg.pointnet_layers)
        self.map_net = PointNet(6, len(MapType) + NUM_LIGHTS, d, cfg.pointnet_layers)
        self.pos = mlp([2, d, d])
        self.layers = nn.ModuleList([EncoderLayer(cfg) for _ in range(cfg.layers)])
        self.norm = nn.LayerNorm(d)
        self.goal = mlp([6, d, d])
        if cfg.ego_history not in EGO_HISTORY:
            raise ValueError(f"encoder ego_history {cfg.ego_history!r}: one of {', '.join(EGO_HISTORY)}")
        if cfg.route:
            self.route_net = PointNet(6, 1, d, cfg.pointnet_layers)
        self.project = mlp([(3 + num_agents + int(cfg.route)) * d, 2 * d, cfg.context_dim])

    @staticmethod
    def _map_poly(b: SceneBatch) -> torch.Tensor:
        """(B, M, G) per-polyline features: the type and signal-state one-hots."""
        light = nn.functional.one_hot(b.map_light.clamp(0, NUM_LIGHTS - 1), NUM_LIGHTS).float()
        return torch.cat([b.map_type_onehot(), light], -1)

    def map_tokens(self, b: SceneBatch) -> torch.Tensor:
        """(B, M, d) the map PointNet's tokens, before their positions are added."""
        valid = b.map_points_valid
        bsz, m = valid.shape[:2]
        return self.map_net(b.map_point_features().flatten(0, 1), valid.flatten(0, 1),
                            self._map_poly(b).flatten(0, 1)).view(bsz, m, -1)

    def route_tokens(self, b: SceneBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(tokens (B, Q, d), valid (B, Q), positions (B, Q, 2)) of the route in chunks of
        ``route_chunk`` points (Q = R / route_chunk, rounded up), before their positions are added."""
        bsz, r = b.route_valid.shape
        q = -(-r // self.cfg.route_chunk)
        pad = q * self.cfg.route_chunk - r
        pts = nn.functional.pad(b.route, (0, 0, 0, pad)).view(bsz, q, self.cfg.route_chunk, 2)
        pv = nn.functional.pad(b.route_valid, (0, pad)).view(bsz, q, self.cfg.route_chunk)
        feats = polyline_point_features(pts, pv)
        tok = self.route_net(feats.flatten(0, 1), pv.flatten(0, 1), pts.new_ones(bsz * q, 1)).view(bsz, q, -1)
        w = pv[..., None].to(pts.dtype)
        return tok, pv.any(-1), (pts * w).sum(2) / w.sum(2).clamp_min(1)

    def tokens(self, b: SceneBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(tokens (B, N, d), valid (B, N), positions (B, N, 2)) before the transformer: the C
        context agents, the M map polylines, then (with ``route``) the route's chunks."""
        bsz, c, th, _ = b.ctx_history.shape
        ctype = nn.functional.one_hot(b.ctx_type.clamp(0, NUM_OBJECT_TYPES - 1), NUM_OBJECT_TYPES).float()
        hv = b.ctx_history_valid
        if self.cfg.ego_history == "current":  # the ego's row keeps its current step only
            now = torch.arange(th, device=hv.device) == th - 1
            hv = torch.cat([hv[:, :1] & now, hv[:, 1:]], 1)
        # per step: the state channels and the step's age (so the pooled token knows which step is "now")
        age = torch.linspace(-1.0, 0.0, th, device=hv.device).expand(bsz, c, th)
        agent_x = torch.cat([b.ctx_history, age[..., None]], -1)
        agent_tok = self.agent_net(agent_x.flatten(0, 1), hv.flatten(0, 1), ctype.flatten(0, 1)).view(bsz, c, -1)
        agent_valid = b.ctx_valid & hv.any(-1)
        agent_pos = b.ctx_history[:, :, -1, :2]
        map_valid = b.map_valid & b.map_points_valid.any(-1)
        map_tok = self.map_tokens(b)
        pv = b.map_points_valid[..., None].float()
        map_pos = (b.map_points * pv).sum(2) / pv.sum(2).clamp_min(1)
        toks, valids, poss = [agent_tok, map_tok], [agent_valid, map_valid], [agent_pos, map_pos]
        if self.cfg.route:
            for acc, x in zip((toks, valids, poss), self.route_tokens(b)):
                acc.append(x)
        pos = torch.cat(poss, 1)
        return torch.cat(toks, 1) + self.pos(pos), torch.cat(valids, 1), pos

    def attention(self, valid: torch.Tensor, pos: torch.Tensor) -> FullAttention | KnnAttention:
        """What the padded layers attend over (training, batches, the export; a planner's batch of
        one runs :meth:`_compact_layers`): :class:`FullAttention` over the valid tokens, or
        :class:`KnnAttention` over the k nearest valid ones (a query with no valid key attends to
        itself)."""
        bsz, n = valid.shape
        if self.cfg.attention == "knn":
            d = torch.cdist(pos, pos)
            d = d.masked_fill(~valid[:, None, :], float("inf"))
            k = min(self.cfg.k_nearest, n)
            idx = d.topk(k, dim=-1, largest=False).indices  # (B, N, k)
            ok = torch.gather(valid[:, None, :].expand(bsz, n, n), 2, idx)
            none = ~ok.any(-1, keepdim=True)
            ar = torch.arange(n, device=valid.device)[None, :, None].expand(bsz, n, 1)
            first = torch.arange(k, device=valid.device) == 0
            idx = torch.where(none & first, ar, idx)
            ok = ok | (none & first)
            return KnnAttention(idx, ok)
        # every query attends every valid token (key padding); a sample without any valid token
        # lets its first token be a key, so no softmax row is empty (its outputs are zeroed later)
        first = torch.arange(n, device=valid.device) == 0
        keys = (valid | (first & ~valid.any(-1, keepdim=True)))[:, None, None, :]  # (B, 1, 1, N)
        if self.layers and self.layers[0].explicit:
            return FullAttention(keys, (keys.to(pos.dtype) - 1.0) * 1e30)
        return FullAttention(keys)

    #: queries per block of the compacted local attention (:func:`knn_blocks`)
    knn_block: int = 64

    def _compacts(self, valid: torch.Tensor) -> bool:
        """Whether the layers run on the sample's key tokens alone: inference on one sample (a
        planner's batch) outside the export's explicit path and, for local attention, outside
        tracing (its blocks have data-dependent shapes)."""
        if self.training or valid.shape[0] != 1 or not self.layers or self.layers[0].explicit:
            return False
        return self.cfg.attention == "full" or not torch.jit.is_tracing()

    def _compact_layers(self, tok: torch.Tensor, valid: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:
        """The layers on one sample's key tokens only (its valid tokens, or its first when none
        is): no other token is ever a key, so the keys' outputs are those of the padded layers,
        and every other token is zeroed after them anyway. Full attention then needs no mask;
        local attention runs in blocks (:func:`knn_blocks`)."""
        first = torch.arange(valid.shape[1], device=valid.device) == 0
        sel = (valid[0] | (first & ~valid[0].any())).nonzero().squeeze(1)
        t = torch.index_select(tok, 1, sel)
        n, bucket = t.shape[1], row_bucket(tok)
        pad = -n % bucket if bucket > 1 else 0  # zero rows that are never keys (bf16 GEMMs: row_bucket)
        if pad:
            t = torch.cat([t, t.new_zeros(1, pad, t.shape[2])], 1)
        if self.cfg.attention == "knn":
            att = BlockAttention(*knn_blocks(torch.index_select(pos[0], 0, sel), self.cfg.k_nearest, self.knn_block))
        else:
            keys = (torch.arange(n + pad, device=tok.device) < n).view(1, 1, 1, -1) if pad else None
            att = FullAttention(keys)
        for layer in self.layers:
            t = layer(t, att)
        return torch.zeros_like(tok).index_copy(1, sel, t[:, :n] if pad else t)

    def forward(self, b: SceneBatch, goal: torch.Tensor | None = None):
        tok, valid, pos = self.tokens(b)
        if self._compacts(valid):
            tok = self._compact_layers(tok, valid, pos)
        else:
            att = self.attention(valid, pos)
            for layer in self.layers:
                tok = layer(tok, att)
        tok = self.norm(tok) * valid[..., None]
        c_ctx = b.ctx_valid.shape[1]
        ego = tok[:, 0]
        idx = b.agents_ctx_index.long()  # (B, A), -1: empty slot
        slot = torch.gather(tok[:, :c_ctx], 1, idx.clamp_min(0)[..., None].expand(-1, -1, tok.shape[-1]))
        agents = (slot * (idx >= 0)[..., None].to(slot.dtype)).flatten(1)
        m = b.map_valid.shape[1]
        pooled = [self._max(tok[:, c_ctx:c_ctx + m], valid[:, c_ctx:c_ctx + m, None])]
        if self.cfg.route:
            pooled.append(self._max(tok[:, c_ctx + m:], valid[:, c_ctx + m:, None]))
        g = self.goal(b.goal if goal is None else goal)
        c = self.project(torch.cat([ego, agents, pooled[0], g] + pooled[1:], -1))
        return c, tok, valid

    @staticmethod
    def _max(tok: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """(B, d) max over the valid tokens (B, N, d) (valid (B, N, 1)); zeros where none is."""
        out = torch.where(valid, tok, torch.finfo(tok.dtype).min).amax(1)
        return torch.where(valid.any(1), out, torch.zeros_like(out))


def bf16_linear_weights(encoder: SceneEncoder) -> SceneEncoder:
    """A copy of ``encoder`` for bf16 autocast on the CPU (:func:`~flowplan.model.precision.bf16_linear_copy`):
    its linear layers and attention projections hold bfloat16 weights, cast once -- autocast
    casts each fp32 weight on every call, which took ~1.5 ms of the paper encoder's tick -- and
    run as oneDNN GEMMs on weights reordered once per row count with the ReLU / GELU after them
    fused (docs/planner.md); the layer norms keep their fp32 parameters. The original is not
    changed."""
    # a PointNet's ``post`` runs its first layer by halves, outside the Sequential: its ReLU stays
    return bf16_linear_copy(encoder, extra=("in_proj_weight", "in_proj_bias"), unfused=("post",))
