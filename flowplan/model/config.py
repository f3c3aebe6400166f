"""Model configuration: frozen dataclasses with named presets (DESIGN.md section 3)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class EncoderConfig:
    d_model: int = 64
    layers: int = 2
    heads: int = 4
    ffn_mult: int = 2
    pointnet_layers: int = 2
    attention: str = "full"  # "full" | "knn" (local attention over the k nearest tokens, MTR)
    k_nearest: int = 16
    context_dim: int = 128  # size of the context vector c
    dropout: float = 0.0


@dataclass(frozen=True)
class UNetConfig:
    base: int = 32
    mults: tuple[int, ...] = (1, 2, 4)
    blocks_per_level: int = 1
    kernel: int = 5
    time_dim: int = 32
    groups: int = 8
    variance_hidden: int = 256
    variance_layers: int = 4


@dataclass(frozen=True)
class LossConfig:
    beta_encoder: float = 1.0  # beta_1
    beta_flow: float = 1.0  # beta_2
    #: "coupled": the velocity gradient goes through the 1/sigma weight (paper, AdaFlow);
    #: "detached": the velocity is trained on the plain error and the variance term sees a detached error
    variance_coupling: str = "coupled"
    min_log_sigma: float = -7.0
    max_log_sigma: float = 5.0
    dense_scale: float = 10.0  # metres (and m/s) per unit in the dense future loss


@dataclass(frozen=True)
class DiffusionConfig:
    """DDPM / DDIM baseline: x0-prediction on the continuous cosine schedule."""

    schedule_s: float = 0.008


@dataclass(frozen=True)
class ConsistencyConfig:
    """Consistency-training baseline on a Karras schedule (sigma in normalised units).

    Training follows easy consistency tuning (Geng et al. 2024): start from the diffusion
    baseline's weights (``flowplan train --init-from DIFFUSION.pt --init-scope all``), draw
    sigma log-normally, and pair it with r = :func:`~flowplan.sampling.consistency.pair_sigma`,
    whose gap halves every ``halve_every`` steps from stage ``first_stage``."""

    sigma_min: float = 0.002
    sigma_max: float = 80.0
    rho: float = 7.0
    sigma_data: float = 1.0  # the normalised trajectories have unit std
    grid: int = 40  # the Karras grid whose evenly spaced points are the sampling levels
    huber_c: float = 0.03  # pseudo-Huber constant (0.00054 sqrt(dim) for dim = 6 x 80 x 4)
    steps: int = 4  # sampling steps
    sigma_skip: float = 0.02  # width of the boundary condition's identity region
    p_mean: float = -1.1  # log sigma ~ N(p_mean, p_std^2) in training (EDM's)
    p_std: float = 2.0
    halve_every: int = 250  # training steps per stage of the pair schedule
    first_stage: int = 1  # 0 would start with plain denoising (the diffusion init already is one)
    q: float = 2.0
    ratio_k: float = 8.0


@dataclass(frozen=True)
class TransformerConfig:
    """MTR-style decoder baseline: K motion queries, joint modes of ego + N_o agents.

    ``basis`` > 0: each mode is ``basis`` control points per slot and channel of a clamped cubic
    B-spline over the horizon (smooth by construction; 1500 steps of direct regression of
    80 x 4 numbers per slot left 0.2-0.5 m jitter per step); 0: direct regression (MTR's head)."""

    modes: int = 6
    layers: int = 2
    heads: int = 4
    score_weight: float = 0.1
    basis: int = 16  # 16 control points fit the validation ego futures to 7 mm mean, 8 cm p99
    #: "metric": WTA error in world units over one scale per slot for positions and one for
    #: velocities (time- and axis-mean std), so every step counts by its metres, as minADE does; "normalized": in the per-step normalised
    #: units, where the first steps (std ~0.05 m) outweigh the last (~20 m) -- a 3000-step run that
    #: way lowered its loss but not its minFDE (docs/baselines.md)
    loss_space: str = "metric"


#: what ``flowplan train --method`` can train
METHODS = ("flow", "diffusion", "consistency", "transformer")


@dataclass(frozen=True)
class ModelConfig:
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    unet: UNetConfig = field(default_factory=UNetConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    num_agents: int = 5
    future: int = 80
    state_dim: int = 4
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)


MODEL_PRESETS = {
    "cpu-small": ModelConfig(),
    "paper": ModelConfig(
        # MTR's local attention over the 16 nearest tokens: at the paper's 896 tokens (128 agents +
        # 768 polylines) the gathered kNN layers cost 113 ms vs 142 ms (eager) and 137 vs 650 ms
        # (onnxruntime) for full attention at batch 1 on the 2-core machine
        encoder=EncoderConfig(d_model=256, layers=6, heads=8, context_dim=512, attention="knn", k_nearest=16),
        unet=UNetConfig(base=128, mults=(1, 2, 4), blocks_per_level=2, kernel=5, time_dim=128, variance_hidden=512),
    ),
}
