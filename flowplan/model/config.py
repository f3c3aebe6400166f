"""Model and run configuration: frozen dataclasses with named presets (docs/design.md section 3).

A :class:`RunConfig` (model + training settings + preset + method) is what a
YAML file configures, what a run saves, and what a checkpoint records, so the
network of any checkpoint can be rebuilt from plain data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from importlib import resources
from pathlib import Path

import yaml

from flowplan.core.constants import FUTURE, NUM_AGENTS, STATE_DIM
from flowplan.core.errors import FlowplanError
from flowplan.core.methods import FAMILIES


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
    #: route tokens: the sample's route in chunks of ``route_chunk`` points, through their own
    #: PointNet, attended as map tokens and max-pooled into c (False: the network sees no route)
    route: bool = False
    route_chunk: int = 16
    #: the ego's own past the encoder reads: "full" (Th steps) or "current" (its state now only:
    #: no history to extrapolate, PlanTF's finding)
    ego_history: str = "full"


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
    #: the error sigma is trained on: "joint" (ego and agents, the paper) or "ego" (what the
    #: planner's step size should follow; needs the "detached" coupling)
    variance_target: str = "joint"


@dataclass(frozen=True)
class SpaceConfig:
    """The trajectory space of the generator (:mod:`flowplan.model.space`): ``states`` (the
    paper's per-step normalised states; the default of files that do not name one) or
    ``residual-spline`` (B-spline coefficients of the residual from the reference futures)."""

    kind: str = "states"
    #: the ego's reference (residual-spline): "hermite" (the cubic to the goal pose) or "route"
    #: (along the route's centre line, :func:`~flowplan.paths.reference.route_following`)
    reference: str = "hermite"
    #: the ego of a sample without a goal (route-only conditioning: an all-zero goal vector, trained
    #: with ``train.augment.goal_dropout``) gets its own coefficient scales: its residual from the
    #: route at the current speed is several times the goal-conditioned one
    free_goal: bool = False
    basis: int = 16  # control points per slot and channel (residual-spline)
    ridge: float = 1e-3  # of the coefficient fit
    min_scale: float = 1e-3  # floor of a coefficient's std (metres or m/s)


@dataclass(frozen=True)
class DiffusionConfig:
    """DDPM / DDIM baseline: x0-prediction on the continuous cosine schedule."""

    schedule_s: float = 0.008


@dataclass(frozen=True)
class ConsistencyConfig:
    """Consistency-training baseline on a Karras schedule (sigma in normalised units).

    Training follows easy consistency tuning (Geng et al. 2024): start from the diffusion
    baseline's weights (``flowplan train --init-from DIFFUSION.pt --init-scope all``), draw
    sigma log-normally, and pair it with r = :func:`~flowplan.paths.consistency.pair_sigma`,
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


#: what ``flowplan train --method`` can train: the checkpoint families
METHODS = FAMILIES


@dataclass(frozen=True)
class ModelConfig:
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    unet: UNetConfig = field(default_factory=UNetConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    num_agents: int = NUM_AGENTS
    future: int = FUTURE
    state_dim: int = STATE_DIM
    space: SpaceConfig = field(default_factory=SpaceConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    consistency: ConsistencyConfig = field(default_factory=ConsistencyConfig)
    transformer: TransformerConfig = field(default_factory=TransformerConfig)


#: cpu-small: the residual B-spline space, a U-Net of base width 64 and sigma trained on the ego's
#: error (docs/training.md measures it against the paper's layout). The dataclass defaults stay
#: the older layout, so every checkpoint that does not name these keys loads as it was trained.
CPU_SMALL = ModelConfig(space=SpaceConfig(kind="residual-spline"),
                        unet=UNetConfig(base=64),
                        loss=LossConfig(variance_coupling="detached", variance_target="ego"))

MODEL_PRESETS = {
    "cpu-small": CPU_SMALL,
    # the paper's sizes and layout: per-step normalised states
    "paper": ModelConfig(
        # MTR's local attention over the 16 nearest tokens: at the paper's 896 tokens (128 agents +
        # 768 polylines) the gathered kNN layers cost 113 ms vs 142 ms (eager) and 137 vs 650 ms
        # (onnxruntime) for full attention at batch 1 on the 2-core machine
        encoder=EncoderConfig(d_model=256, layers=6, heads=8, context_dim=512, attention="knn", k_nearest=16),
        unet=UNetConfig(base=128, mults=(1, 2, 4), blocks_per_level=2, kernel=5, time_dim=128, variance_hidden=512),
    ),
}


# ------------------------------------------------------------------------------ runs
@dataclass(frozen=True)
class AugmentConfig:
    """Training augmentation (:mod:`flowplan.train.augment`); all off by default."""

    perturb: float = 0.0  # fraction of samples whose current ego state is perturbed
    along: float = 1.0  # metres, uniform +-
    across: float = 0.75  # metres, uniform +-
    heading: float = 0.25  # rad, uniform +-
    recover_s: float = 3.0  # the target's correction back to the log decays over this long
    #: fraction of samples trained without a goal (route-only conditioning; needs ``model.space.free_goal``)
    goal_dropout: float = 0.0

    @property
    def goal_free(self) -> bool:
        """Trained only without goals: such a model is calibrated, validated and planned from its route alone."""
        return self.goal_dropout >= 1.0


@dataclass(frozen=True)
class TrainConfig:
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    warmup_steps: int = 100
    max_steps: int = 2000
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    val_every: int = 200
    val_batches: int = 8
    val_fraction: float = 0.05  # held out from the training cache when no --val cache is given
    checkpoint_every: int = 200
    seed: int = 0
    amp: str = "auto"  # "auto": bf16/fp16 autocast on CUDA, off on CPU; "off"
    augment: AugmentConfig = field(default_factory=AugmentConfig)


@dataclass(frozen=True)
class RunConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    preset: str = "cpu-small"
    method: str = "flow"  # flow | diffusion | consistency | transformer (model.baselines)


def apply_overrides(obj, overrides: dict, where: str):
    """A copy of the frozen dataclass ``obj`` with (nested) ``overrides``; unknown keys are an error."""
    known = {f.name for f in fields(obj)}
    unknown = set(overrides) - known
    if unknown:
        raise FlowplanError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
    new = {}
    for k, v in overrides.items():
        cur = getattr(obj, k)
        if is_dataclass(cur):
            if not isinstance(v, dict):
                raise FlowplanError(f"{where}.{k}: expected a mapping")
            v = apply_overrides(cur, v, f"{where}.{k}")
        elif isinstance(cur, tuple):
            v = tuple(v)
        new[k] = v
    return replace(obj, **new)


def shipped_configs() -> dict[str, Path]:
    """The run configs shipped with the package (``flowplan/configs/*.yaml``): name -> file."""
    root = resources.files("flowplan") / "configs"
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir() if str(p).endswith(".yaml")}


def load_run_config(path: str | Path | None, preset: str | None = None) -> RunConfig:
    """YAML ``{preset, method, model: {...overrides of the preset}, train: {...}}`` -> RunConfig.
    ``path``: a file, or the name of a shipped config (``cpu-small``, ``paper``, ...)."""
    d = {}
    if path is not None and not Path(path).exists() and str(path) in shipped_configs():
        path = shipped_configs()[str(path)]
    if path is not None:
        try:
            d = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as e:
            raise FlowplanError(f"{path}: cannot read config ({e})") from None
    unknown = set(d) - {"preset", "model", "train", "method"}
    if unknown:
        raise FlowplanError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}")
    name = preset or d.get("preset", "cpu-small")
    if name not in MODEL_PRESETS:
        raise FlowplanError(f"preset {name!r}: choose from {', '.join(MODEL_PRESETS)}")
    model = apply_overrides(MODEL_PRESETS[name], d.get("model") or {}, f"{path}: model")
    train = apply_overrides(TrainConfig(), d.get("train") or {}, f"{path}: train")
    method = d.get("method", "flow")
    if method not in METHODS:
        raise FlowplanError(f"{path}: method {method!r}: choose from {', '.join(METHODS)}")
    return RunConfig(model=model, train=train, preset=name, method=method)


def dataclass_from_dict(cls, d: dict, where: str = "config"):
    """``cls`` (a frozen config dataclass) from plain data: the defaults with ``d`` applied by
    :func:`apply_overrides` (nested mappings, lists to tuples; an unknown key is an error naming
    where it was: a checkpoint's config from a newer flowplan, a typo)."""
    if not isinstance(d, dict):
        raise FlowplanError(f"{where}: expected a mapping, got {type(d).__name__}")
    return apply_overrides(cls(), d, where)


def run_config_from_dict(d: dict, where: str = "config") -> RunConfig:
    """Inverse of :func:`run_config_to_dict` (older layouts are migrated by :mod:`flowplan.checkpoint`)."""
    return dataclass_from_dict(RunConfig, d, where)


def for_method(cfg: RunConfig) -> RunConfig:
    """The run config a method actually trains: the transformer baseline has its own spline
    head over the paper's state layout, so its trajectory space is always ``states``."""
    if cfg.method == "transformer" and cfg.model.space.kind != "states":
        return replace(cfg, model=replace(cfg.model, space=SpaceConfig()))
    return cfg


def run_config_to_dict(cfg: RunConfig) -> dict:
    """Plain data (JSON-ready) of a run config; :func:`run_config_from_dict` inverts it."""
    return {"model": asdict(cfg.model), "train": asdict(cfg.train), "preset": cfg.preset, "method": cfg.method}
