"""Planners of the paper's baselines: the same plan() as :class:`FlowPlanner` (same
features, encoder call, Plan, timings), with their own generator and refinement.

- :class:`DiffusionPlanner`: DDPM-10 / DDPM-20 (ancestral) or DDIM (deterministic,
  4 steps) on a :class:`~flowplan.model.baselines.DiffusionNet`; no QP.
- :class:`ConsistencyPlanner`: 4-step consistency sampling, then gradient-guided
  constraint enforcement with a capped iteration count (consistency-guided).
- :class:`TransformerPlanner`: one decoder pass, the K best-scored modes; it does
  not see the goal; NFE is reported as 0 (not applicable).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from flowplan.errors import FlowplanError
from flowplan.planner.backends import ENCODER_INPUTS, EncoderInputs, TorchBackend
from flowplan.planner.planner import FlowPlanner, read_checkpoint
from flowplan.refine.guidance import GuidanceConfig, guide
from flowplan.sampling import SampleResult
from flowplan.sampling.consistency import consistency_sample, sampling_sigmas
from flowplan.sampling.diffusion import ddim, ddpm


class DiffusionPlanner(FlowPlanner):
    def __init__(self, backend: TorchBackend, features, *, mode: str = "ddpm", steps: int = 10, **kw):
        if mode not in ("ddpm", "ddim"):
            raise FlowplanError(f"diffusion mode {mode!r}: ddpm | ddim")
        kw.setdefault("qp", None)
        super().__init__(backend, features, **kw)
        self.mode, self.steps = mode, steps

    def describe(self) -> dict:
        return {"method": self.mode, "steps": self.steps, "refine": "none"}

    def _sample(self, c: torch.Tensor, k: int, gen) -> SampleResult:
        ck = c.expand(k, -1).contiguous()
        net = self.backend.net

        @torch.no_grad()
        def denoise(x, tau, index):
            with self.backend._autocast():
                return net.denoise(x, tau, ck[index] if len(index) != k else ck).float()

        x_t = self._noise(k, gen, c.device)
        if self.mode == "ddpm":
            return ddpm(denoise, x_t, self.steps, generator=gen)
        return ddim(denoise, x_t, self.steps)


class ConsistencyPlanner(FlowPlanner):
    def __init__(self, backend: TorchBackend, features, *, steps: int = 4,
                 guidance: GuidanceConfig | None = GuidanceConfig(), **kw):
        kw.setdefault("qp", None)
        super().__init__(backend, features, **kw)
        cc = backend.net.cfg.consistency
        self.sigmas = sampling_sigmas(steps, cc.sigma_min, cc.sigma_max, cc.rho, cc.grid)
        self.sigma_min = cc.sigma_min
        self.guidance = guidance

    def describe(self) -> dict:
        g = self.guidance
        return {"method": "consistency", "steps": len(self.sigmas), "sigmas": [float(s) for s in self.sigmas],
                "refine": "none" if g is None else f"guidance ({g.optimizer}, {g.max_iters} iterations)"}

    def _sample(self, c: torch.Tensor, k: int, gen) -> SampleResult:
        ck = c.expand(k, -1).contiguous()
        net = self.backend.net

        @torch.no_grad()
        def f(x, sigma, index):
            with self.backend._autocast():
                return net.consistency_fn(x, sigma.double(), ck[index] if len(index) != k else ck).float()

        z = self._noise(k, gen, c.device)
        return consistency_sample(f, z, self.sigmas, self.sigma_min, generator=gen,
                                  schedule_s=self.backend.net.cfg.diffusion.schedule_s)

    def _refine(self, ego_xy: np.ndarray, goal_xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
        if self.guidance is None:
            return ego_xy.copy(), ["not_refined"] * len(ego_xy)
        out, status = ego_xy.copy(), []
        for i in range(len(ego_xy)):
            out[i], iters, _ = guide(ego_xy[i], np.zeros(2), goal_xy, self.guidance)
            status.append(f"guided: {iters} iterations")
        return out, status


class TransformerPlanner(FlowPlanner):
    def __init__(self, backend: TorchBackend, features, **kw):
        kw.setdefault("qp", None)
        super().__init__(backend, features, **kw)

    def describe(self) -> dict:
        return {"method": "transformer", "steps": 1, "refine": "none"}

    def _encode(self, inputs: EncoderInputs, goal: torch.Tensor):
        be = self.backend
        inputs = EncoderInputs(**{k: getattr(inputs, k).to(be.device) for k in ENCODER_INPUTS})
        with torch.no_grad(), be._autocast(encoder=True):
            _, tokens, valid = be.net.encoder(inputs, goal.to(be.device))  # the goal only reaches c: unused
        return tokens.float(), valid

    def _sample(self, ctx, k: int, gen) -> SampleResult:
        tokens, valid = ctx
        with torch.no_grad():
            traj, scores = self.backend.net.decode(tokens, valid)
        order = torch.argsort(scores[0], descending=True)
        pick = order[torch.arange(k) % len(order)]
        z = traj[0, pick].float()
        return SampleResult(z, torch.zeros(k, dtype=torch.int64), [torch.zeros(1, dtype=torch.float64)] * k)


def load_planner(path: str | Path, variant: str | None = None, **kw) -> FlowPlanner:
    """The planner of any checkpoint: flow -> :class:`FlowPlanner` (``kw`` as its
    ``from_checkpoint``); diffusion -> ``variant`` "ddpm-10" (default), "ddpm-20" or "ddim";
    consistency; transformer."""
    from flowplan.data.features import FEATURE_PRESETS, FeatureConfig
    from flowplan.train.trainer import load_model, run_config_from_dict

    path = Path(path)
    if path.is_dir():
        return FlowPlanner.from_checkpoint(path, **kw)
    if not path.exists():
        raise FlowplanError(f"{path}: no such checkpoint")
    ck = read_checkpoint(path)
    cfg = run_config_from_dict(ck["config"])
    if cfg.method == "flow":
        return FlowPlanner.from_checkpoint(path, **kw)
    if kw.get("backend", "torch") != "torch":
        raise FlowplanError(f"{path}: the {cfg.method} baseline runs on the torch backend only")
    be = TorchBackend(load_model(path), kw.get("threads"), precision=kw.get("precision", "fp32"),
                      device=kw.get("device", "cpu"))
    feats = ck.get("features")
    features = FeatureConfig(**feats) if feats else FEATURE_PRESETS[cfg.preset]
    common = dict(future=cfg.model.future, num_agents=cfg.model.num_agents)
    if cfg.method == "diffusion":
        v = variant or "ddpm-10"
        table = {"ddpm-10": ("ddpm", 10), "ddpm-20": ("ddpm", 20), "ddim": ("ddim", 4)}
        if v not in table:
            raise FlowplanError(f"diffusion variant {v!r}: one of {', '.join(table)}")
        mode, steps = table[v]
        return DiffusionPlanner(be, features, mode=mode, steps=steps, **common)
    if cfg.method == "consistency":
        return ConsistencyPlanner(be, features, steps=cfg.model.consistency.steps, **common)
    if cfg.method == "transformer":
        return TransformerPlanner(be, features, **common)
    raise FlowplanError(f"{path}: unknown method {cfg.method!r}")
