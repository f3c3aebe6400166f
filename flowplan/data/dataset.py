"""PyTorch access to a preprocessed cache: a memory-mapped Dataset and a
collate that builds a typed, masked :class:`SceneBatch`.

Splits follow docs/design.md section 5: ``interactive`` = samples whose ego is in
the scenario's objects_of_interest, ``non_interactive`` = the rest.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch

from flowplan.data.features import CACHE_FORMAT, MapType, sample_spec
from flowplan.core.errors import FlowplanError
from flowplan.data.features import FeatureConfig
from flowplan.data.features import Sample

#: the evaluation splits (paper Tables I-IV), in table order
SPLITS = ("interactive", "non_interactive", "all")


class CacheDataset(torch.utils.data.Dataset):
    """Samples of a cache made by ``flowplan preprocess``; arrays are memory-mapped."""

    def __init__(self, cache: str | Path, split: str = "all"):
        self.root = Path(cache)
        if split not in SPLITS:
            raise FlowplanError(f"split {split!r}: choose from {', '.join(SPLITS)}")
        meta_path = self.root / "meta.json"
        if not meta_path.exists():
            raise FlowplanError(f"{self.root}: not a flowplan cache (no meta.json); run flowplan preprocess")
        self.meta = json.loads(meta_path.read_text())
        if self.meta.get("format") != CACHE_FORMAT:
            raise FlowplanError(f"{meta_path}: cache format {self.meta.get('format')!r}, this flowplan reads "
                                f"{CACHE_FORMAT!r} (samples gained the route); rebuild it with flowplan preprocess")

        self.features = FeatureConfig(**self.meta["features"])
        self.fields = list(sample_spec(self.features))
        self.shards = sorted(d for d in (self.root / "shards").iterdir() if not d.name.startswith("."))
        self._maps: dict[int, dict[str, np.ndarray]] = {}
        self._meta: dict[int, tuple] = {}
        index = []
        for s, d in enumerate(self.shards):
            inter = np.load(d / "interactive.npy")
            keep = {"all": np.ones_like(inter), "interactive": inter, "non_interactive": ~inter}[split]
            local = np.nonzero(keep)[0]
            index.append(np.stack([np.full(len(local), s), local], axis=1))
        self.index = np.concatenate(index) if index else np.zeros((0, 2), np.int64)

    def _shard(self, s: int) -> dict[str, np.ndarray]:
        m = self._maps.get(s)
        if m is None:  # opened lazily, per process (DataLoader workers get their own maps)
            m = {name: np.load(self.shards[s] / f"{name}.npy", mmap_mode="r") for name in self.fields}
            self._maps[s] = m
        return m

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        s, j = self.index[i]
        return {name: np.array(arr[j]) for name, arr in self._shard(int(s)).items()}

    def _shard_meta(self, s: int):
        """(interactive (N,), scenario ids, ego track per sample or None) of shard ``s``, cached."""
        meta = self._meta.get(s)
        if meta is None:
            d = self.shards[s]
            ids = json.loads((d / "index.json").read_text()).get("scenario_ids", [])
            tracks = np.load(d / "ego_track.npy") if (d / "ego_track.npy").exists() else None
            meta = self._meta[s] = (np.load(d / "interactive.npy"), ids, tracks)
        return meta

    def sample(self, i: int):
        """Item ``i`` as a :class:`~flowplan.data.features.Sample` with its scenario id, ego track
        and interactive flag from the shard (id ``<cache>[i]`` and track -1 where not recorded)."""
        s, j = (int(v) for v in self.index[i])
        inter, ids, tracks = self._shard_meta(s)
        item = self[i]
        return Sample(scenario_id=ids[j] if j < len(ids) else f"{self.root.name}[{i}]",
                      ego_track=int(tracks[j]) if tracks is not None else -1, interactive=bool(inter[j]),
                      **{k: item[k] for k in Sample.array_fields()})


def polyline_point_features(p: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """(..., P, 6) of polyline points p (..., P, 2) valid where v (..., P): x, y, unit direction
    to the next point (last point: from the previous), previous point x, y (first point:
    itself); zeros where invalid."""
    nxt = torch.cat([p[..., 1:, :], p[..., -1:, :]], dim=-2)
    nxt_valid = torch.cat([v[..., 1:], torch.zeros_like(v[..., :1])], dim=-1)
    prev = torch.cat([p[..., :1, :], p[..., :-1, :]], dim=-2)
    prev_valid = torch.cat([torch.zeros_like(v[..., :1]), v[..., :-1]], dim=-1)
    prev = torch.where(prev_valid[..., None], prev, p)
    d = torch.where(nxt_valid[..., None], nxt - p, p - prev)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    out = torch.cat([p, d, prev], dim=-1)
    return out * v[..., None]


@dataclass(frozen=True)
class SceneBatch:
    """A batch of B samples as torch tensors (shapes as in :class:`~flowplan.data.features.Sample`
    with a leading B). Masks are bool, True = valid.

    Derived views (computed, not stored): :attr:`target` / :attr:`target_valid`
    the joint future (B, 1 + A, Tf, 4) of ego + predicted agents, and
    :meth:`map_point_features` (B, M, P, 6) x, y, dx, dy, previous x, y.
    """

    ego_history: torch.Tensor
    ego_history_valid: torch.Tensor
    ego_future: torch.Tensor
    ego_future_valid: torch.Tensor
    agents_history: torch.Tensor
    agents_history_valid: torch.Tensor
    agents_future: torch.Tensor
    agents_future_valid: torch.Tensor
    agents_valid: torch.Tensor
    agents_type: torch.Tensor
    agents_ctx_index: torch.Tensor
    ctx_history: torch.Tensor
    ctx_history_valid: torch.Tensor
    ctx_future: torch.Tensor
    ctx_future_valid: torch.Tensor
    ctx_type: torch.Tensor
    ctx_valid: torch.Tensor
    map_points: torch.Tensor
    map_points_valid: torch.Tensor
    map_type: torch.Tensor
    map_light: torch.Tensor
    map_valid: torch.Tensor
    goal: torch.Tensor
    route: torch.Tensor
    route_valid: torch.Tensor
    origin: torch.Tensor

    @property
    def batch_size(self) -> int:
        return int(self.goal.shape[0])

    @property
    def target(self) -> torch.Tensor:
        """(B, 1 + A, Tf, 4) joint future: ego first, then the predicted agents."""
        return torch.cat([self.ego_future[:, None], self.agents_future], dim=1)

    @property
    def target_valid(self) -> torch.Tensor:
        """(B, 1 + A, Tf) validity of :attr:`target` (empty agent slots are all False)."""
        agents = self.agents_future_valid & self.agents_valid[..., None]
        return torch.cat([self.ego_future_valid[:, None], agents], dim=1)

    def map_point_features(self) -> torch.Tensor:
        """(B, M, P, 6): :func:`polyline_point_features` of the map polylines."""
        return polyline_point_features(self.map_points, self.map_points_valid)

    def map_type_onehot(self) -> torch.Tensor:
        """(B, M, len(MapType)) float one-hot of :attr:`map_type` (zeros where invalid)."""
        oh = torch.nn.functional.one_hot(self.map_type.long(), len(MapType)).float()
        return oh * self.map_valid[..., None]

    def to(self, device) -> "SceneBatch":
        return SceneBatch(**{f.name: getattr(self, f.name).to(device, non_blocking=True) for f in fields(self)})


def collate(items: list[dict[str, np.ndarray]]) -> SceneBatch:
    """Stack samples into a :class:`SceneBatch` (int8 types become int64 for embeddings)."""
    out = {}
    one = len(items) == 1
    for f in fields(SceneBatch):
        a = items[0][f.name]
        # one writable sample (a planner's tick): a view with a batch axis, no copy
        arr = a[None] if one and a.flags.writeable and a.flags.c_contiguous else np.stack([it[f.name] for it in items])
        t = torch.from_numpy(arr)
        if t.dtype in (torch.int8, torch.int16):
            t = t.long()
        out[f.name] = t
    return SceneBatch(**out)
