"""Per-polyline encoder tokens reused across the ticks of a drive (issue 18, docs/planner.md).

With ``EncoderConfig.map_frame="local"`` the map PointNet sees each polyline in its own frame,
so its token depends on the polyline (its points, type and signal state) and not on where the
ego is. Consecutive ticks of a drive see mostly the same polylines: a planner that keeps their
tokens computes the PointNet only for the polylines new to this tick (or whose light changed),
and the rest of the encoder -- the poses, the transformer -- runs as before on the same tokens.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from flowplan.model.encoder import NUM_LIGHTS


class MapTokenCache:
    """The map tokens of one map's polylines, keyed by (chunk of the map's
    :class:`~flowplan.data.features.StaticMap`, signal state). A different map object (a new
    scene) empties it; so does growing past ``max_rows`` polylines (a very long drive)."""

    def __init__(self, dim: int, max_rows: int = 1 << 15):
        self.dim = dim
        self.max_rows = max_rows
        self._map: object | None = None
        self._rows: dict[int, int] = {}
        self._table: torch.Tensor | None = None  # (capacity, d)
        self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._rows)

    def tokens(self, map_obj: object, ids: np.ndarray, lights: np.ndarray,
               compute: Callable[[np.ndarray], torch.Tensor]) -> torch.Tensor:
        """(M, d) tokens of the M map slots: ``ids`` (M,) each slot's chunk (-1: empty, a zero
        token, as the PointNet gives an empty polyline), ``lights`` (M,) their signal states;
        ``compute(slots)`` -> (len(slots), d) the tokens of the slots not cached yet."""
        if map_obj is not self._map or len(self._rows) > self.max_rows:
            self._map, self._rows, self._table = map_obj, {}, None
        ids = np.asarray(ids, np.int64)
        keys = ids * NUM_LIGHTS + np.clip(np.asarray(lights, np.int64), 0, NUM_LIGHTS - 1)
        filled = np.nonzero(ids >= 0)[0]
        rows = np.array([self._rows.get(k, -1) for k in keys[filled].tolist()], np.int64)
        new = filled[rows < 0]
        self.hits += len(filled) - len(new)
        self.misses += len(new)
        if len(new):
            fresh = compute(new).detach().float()
            base = len(self._rows)
            if fresh.shape != (len(new), self.dim):
                raise ValueError(f"map tokens of shape {tuple(fresh.shape)}, expected {(len(new), self.dim)}")
            if self._table is None:
                self._table = torch.zeros((max(256, 2 * len(new)), self.dim))
            if base + len(new) > len(self._table):
                grown = torch.zeros((2 * (base + len(new)), self.dim))
                grown[:base] = self._table[:base]
                self._table = grown
            self._table[base:base + len(new)] = fresh
            for j, k in enumerate(keys[new].tolist()):
                self._rows[k] = base + j
            rows[rows < 0] = base + np.arange(len(new))
        out = torch.zeros((len(ids), self.dim))
        if len(filled):
            out[torch.from_numpy(filled)] = self._table[torch.from_numpy(rows)]
        return out


__all__ = ["MapTokenCache"]
