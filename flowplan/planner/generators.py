"""How each method draws K samples of the normalised joint future (ego + N_o agents)
from the encoded scene. A generator asks the backend for its context once
(:meth:`context`), then integrates or decodes with the backend's public calls
(:meth:`generate`); the samplers it drives know nothing of the model.

Shapes: K samples, S = 1 + N_o slots, Tf future steps, D = 4 state channels.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from flowplan.core.errors import FlowplanError
from flowplan.model.inputs import EncoderInputs
from flowplan.paths.consistency import sampling_sigmas
from flowplan.sampling import SampleResult, adaptive_euler, euler, heun
from flowplan.sampling.consistency import consistency_sample
from flowplan.sampling.diffusion import ddim, ddpm

SAMPLERS = ("adaptive", "euler", "heun")


@dataclass(frozen=True)
class SamplerConfig:
    """``adaptive``: the paper's variance-adaptive Euler (eta, eps_min, max_nfe);
    ``euler`` / ``heun``: ``steps`` equal steps."""

    method: str = "adaptive"
    steps: int = 5
    eta: float = 0.1
    eps_min: float = 0.01
    max_nfe: int = 100

    def __post_init__(self):
        if self.method not in SAMPLERS:
            raise FlowplanError(f"sampler {self.method!r}: one of {', '.join(SAMPLERS)}")
        if self.steps < 1 or self.max_nfe < 1:
            raise FlowplanError("sampler steps and max_nfe must be >= 1")


def _per_sample(ctx: torch.Tensor, k: int):
    """The context rows of the samples still integrating (``index`` into the K samples)."""
    ck = ctx.expand(k, -1).contiguous()
    return lambda index: ck if len(index) == k else ck[index]


class FlowGenerator:
    """The flow ODE from noise (t = 0) to data (t = 1) with :class:`SamplerConfig`'s sampler."""

    def __init__(self, sampler: SamplerConfig = SamplerConfig()):
        self.sampler = sampler

    def describe(self) -> dict:
        return asdict(self.sampler)

    def context(self, backend, inputs: EncoderInputs, goal: torch.Tensor):
        return backend.encode(inputs, goal)

    def generate(self, backend, ctx, z0: torch.Tensor, gen) -> SampleResult:
        c = _per_sample(ctx, len(z0))

        def field(z, t, index):
            return backend.velocity(z, t, c(index))

        sc = self.sampler
        if sc.method == "adaptive":
            return adaptive_euler(field, z0, eta=sc.eta, eps_min=sc.eps_min, max_nfe=sc.max_nfe)
        if sc.method == "euler":
            return euler(field, z0, sc.steps)
        return heun(field, z0, sc.steps)


class DiffusionGenerator:
    """DDPM (ancestral, ``steps`` steps) or DDIM (deterministic) on the x0-predicting U-Net."""

    def __init__(self, mode: str = "ddpm", steps: int = 10):
        if mode not in ("ddpm", "ddim"):
            raise FlowplanError(f"diffusion mode {mode!r}: ddpm | ddim")
        self.mode, self.steps = mode, steps

    def describe(self) -> dict:
        return {"method": self.mode, "steps": self.steps}

    def context(self, backend, inputs, goal):
        return backend.encode(inputs, goal)

    def generate(self, backend, ctx, z0, gen) -> SampleResult:
        c = _per_sample(ctx, len(z0))

        def denoise(x, tau, index):
            return backend.denoise(x, tau, c(index))

        if self.mode == "ddpm":
            return ddpm(denoise, z0, self.steps, generator=gen)
        return ddim(denoise, z0, self.steps)


class ConsistencyGenerator:
    """Multistep consistency sampling at ``steps`` Karras levels (the checkpoint's schedule)."""

    def __init__(self, steps: int, sigma_min: float, sigma_max: float, rho: float, grid: int, schedule_s: float):
        self.sigmas = sampling_sigmas(steps, sigma_min, sigma_max, rho, grid)
        self.sigma_min, self.schedule_s = sigma_min, schedule_s

    @staticmethod
    def of(model_cfg) -> "ConsistencyGenerator":
        """The generator of a :class:`~flowplan.model.config.ModelConfig`'s consistency settings."""
        cc = model_cfg.consistency
        return ConsistencyGenerator(cc.steps, cc.sigma_min, cc.sigma_max, cc.rho, cc.grid, model_cfg.diffusion.schedule_s)

    def describe(self) -> dict:
        return {"method": "consistency", "steps": len(self.sigmas), "sigmas": [float(s) for s in self.sigmas]}

    def context(self, backend, inputs, goal):
        return backend.encode(inputs, goal)

    def generate(self, backend, ctx, z0, gen) -> SampleResult:
        c = _per_sample(ctx, len(z0))

        def f(x, sigma, index):
            return backend.consistency(x, sigma, c(index))

        return consistency_sample(f, z0, self.sigmas, self.sigma_min, generator=gen, schedule_s=self.schedule_s)


class TransformerGenerator:
    """One decoder pass; the K best-scored modes (repeated in score order when K > modes).
    It does not see the goal, and makes no function evaluations of an ODE: NFE 0."""

    def describe(self) -> dict:
        return {"method": "transformer", "steps": 1}

    def context(self, backend, inputs, goal):
        # the goal only reaches c, which the decoder does not read
        return backend.encode_tokens(inputs, goal)

    def generate(self, backend, ctx, z0, gen) -> SampleResult:
        tokens, valid = ctx
        traj, scores = backend.decode(tokens, valid)
        k = len(z0)
        order = torch.argsort(scores[0], descending=True)
        pick = order[torch.arange(k) % len(order)]
        return SampleResult(traj[0, pick], torch.zeros(k, dtype=torch.int64),
                            [torch.zeros(1, dtype=torch.float64)] * k)
