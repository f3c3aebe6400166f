"""The flow planner: scene -> encoder (once) -> K samples of the joint future
(ego plan + N_o agent predictions) with the chosen sampler -> QP refinement of
the ego plans -> world frame (paper Fig. 2, DESIGN.md section 4).

Shapes: K samples, N_o predicted agents, Tf future steps (dt = 0.1 s).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from flowplan.data.dataset import collate
from flowplan.data.features import FEATURE_PRESETS, FeatureConfig, GoalChannel, Sample, State, SkipCounter, \
    from_ego_frame, make_sample, to_ego_frame
from flowplan.data.types import Scenario
from flowplan.errors import FlowplanError
from flowplan.planner.backends import EncoderInputs, OnnxBackend, TorchBackend
from flowplan.refine import QPConfig, QPRefiner
from flowplan.sampling import SampleResult, adaptive_euler, euler, heun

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


@dataclass(frozen=True)
class Goal:
    """A goal in the world frame; heading None: from the ego's position now towards
    the goal; speed None: the ego's speed now (the goal channels hold a velocity)."""

    x: float
    y: float
    heading: float | None = None
    speed: float | None = None


@dataclass(frozen=True)
class Plan:
    """One plan. World-frame arrays use the scenario's coordinates; ego-frame ones the
    frame of ``origin`` (x, y, heading of the ego now).

    ego_plan_world / _ego (Tf, 2): the selected sample after QP refinement
    (the selected sample is the one whose refined end is nearest the goal);
    ego_plan_unrefined_world / _ego (Tf, 2): the same sample before refinement;
    ego_samples_world (K, Tf, 2) refined, ego_samples_unrefined_world (K, Tf, 2),
    ego_samples_ego (K, Tf, 2) refined in the ego frame;
    ego_states_ego (K, Tf, 4) the sampled ego states (x, y, vx, vy) in the ego frame;
    agents_pred_world (K, N_o, Tf, 2), agents_pred_ego (K, N_o, Tf, 4);
    agents_valid (N_o,) the slot holds an agent (the 5 nearest within 10 m now);
    nfe (K,), step_times: per sample the visited flow times (nfe + 1,);
    qp_status (K,) strings; timings_ms: features, encode, sample, qp, total.
    """

    scenario_id: str
    ego_track: int
    origin: np.ndarray
    goal_world: np.ndarray
    goal_ego: np.ndarray
    selected: int
    ego_plan_world: np.ndarray
    ego_plan_ego: np.ndarray
    ego_plan_unrefined_world: np.ndarray
    ego_plan_unrefined_ego: np.ndarray
    ego_samples_world: np.ndarray
    ego_samples_unrefined_world: np.ndarray
    ego_samples_ego: np.ndarray
    ego_states_ego: np.ndarray
    agents_pred_world: np.ndarray
    agents_pred_ego: np.ndarray
    agents_valid: np.ndarray
    nfe: np.ndarray
    step_times: list[np.ndarray]
    qp_status: list[str]
    timings_ms: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        """A JSON-ready dict (lists of floats; world frame first)."""
        r = lambda a: np.round(np.asarray(a, dtype=np.float64), 4).tolist()  # noqa: E731
        return {
            "scenario_id": self.scenario_id, "ego_track": self.ego_track, "origin": r(self.origin),
            "goal_world": r(self.goal_world), "selected_sample": self.selected,
            "ego_plan_world": r(self.ego_plan_world), "ego_plan_unrefined_world": r(self.ego_plan_unrefined_world),
            "ego_samples_world": r(self.ego_samples_world),
            "ego_samples_unrefined_world": r(self.ego_samples_unrefined_world),
            "agents_pred_world": r(self.agents_pred_world), "agents_valid": self.agents_valid.tolist(),
            "nfe": self.nfe.tolist(),
            "step_sizes": [r(np.diff(t)) for t in self.step_times], "qp_status": list(self.qp_status),
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
        }


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's dict, or a one-line error naming the file."""
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except (OSError, RuntimeError) as e:
        raise FlowplanError(f"{path}: cannot read checkpoint ({e})") from None


class FlowPlanner:
    """Plans with a trained flow model. Build with :meth:`from_checkpoint`."""

    def __init__(self, backend, features: FeatureConfig, *, sampler: SamplerConfig = SamplerConfig(),
                 qp: QPConfig | None = QPConfig(), future: int = 80, num_agents: int = 5):
        self.backend = backend
        self.features = features
        self.sampler = sampler
        self.future = future
        self.num_agents = num_agents
        self.qp = qp
        self.refiner = QPRefiner(qp, future) if qp is not None else None
        self.norm_mean = torch.from_numpy(np.asarray(backend.norm_mean, np.float32))
        self.norm_std = torch.from_numpy(np.asarray(backend.norm_std, np.float32))

    @staticmethod
    def from_checkpoint(path: str | Path, backend: str = "torch", *, sampler: SamplerConfig | None = None,
                        qp: QPConfig | None = QPConfig(), threads: int | None = None,
                        onnx_dir: str | Path | None = None, precision: str = "fp32",
                        device: str = "cpu") -> "FlowPlanner":
        """``path``: a training or slim checkpoint (.pt), or a ``flowplan export`` directory
        (then ``backend`` must be "onnx"). ``sampler`` None: the checkpoint's calibrated
        sampler if it has one, else the defaults. ``qp`` None: no refinement.
        ``precision`` / ``device``: of the torch backend (see :class:`TorchBackend`)."""
        from flowplan.train.trainer import load_model, run_config_from_dict

        path = Path(path)
        if not path.exists():
            raise FlowplanError(f"{path}: no such checkpoint")
        if path.is_dir():
            if backend != "onnx":
                raise FlowplanError(f"{path}: an export directory needs backend='onnx'")
            be = OnnxBackend(path, threads)
            meta = be.meta
            cfg = run_config_from_dict(meta["config"])
            cal = meta.get("sampler")
            feats = meta.get("features")
        else:
            ck = read_checkpoint(path)
            cfg = run_config_from_dict(ck["config"])
            cal = ck.get("sampler")
            feats = ck.get("features")
            if backend == "torch":
                be = TorchBackend(load_model(path), threads, precision=precision, device=device)
            elif backend == "onnx":
                from flowplan.export.onnx import export_onnx

                out = Path(onnx_dir) if onnx_dir else path.with_suffix(".onnx.d")
                if not (out / "meta.json").exists():
                    export_onnx(path, out)
                be = OnnxBackend(out, threads)
            else:
                raise FlowplanError(f"backend {backend!r}: torch | onnx")
        if sampler is None:
            sampler = SamplerConfig(**cal) if cal else SamplerConfig()
        # the sample layout of the training cache (older checkpoints: the preset's)
        features = FeatureConfig(**feats) if feats else FEATURE_PRESETS[cfg.preset]
        return FlowPlanner(be, features, sampler=sampler, qp=qp, future=cfg.model.future,
                           num_agents=cfg.model.num_agents)

    # ------------------------------------------------------------------ inputs
    def sample_of(self, scenario: Scenario, ego: int | None = None) -> Sample:
        """The model input for ``ego`` (default: the SDC) of a scenario."""
        ego = scenario.sdc_index if ego is None else ego
        skips = SkipCounter()
        s = make_sample(scenario, ego, self.features, skips)
        if s is None:
            reason = ", ".join(skips.counts) or "unknown"
            raise FlowplanError(f"scenario {scenario.scenario_id}: cannot plan for track {ego} ({reason})")
        return s

    @staticmethod
    def goal_vector(sample: Sample, goal: Goal) -> np.ndarray:
        """(6,) ego-frame :class:`GoalChannel` vector of a world-frame :class:`Goal`."""
        origin = sample.origin
        xy = to_ego_frame(np.array([goal.x, goal.y], np.float64), origin)
        heading = np.arctan2(xy[1], xy[0]) if goal.heading is None else goal.heading - origin[2]
        now = sample.ego_history[-1]
        speed = float(np.hypot(now[State.VX], now[State.VY])) if goal.speed is None else goal.speed
        g = np.zeros(len(GoalChannel), np.float32)
        g[GoalChannel.X], g[GoalChannel.Y] = xy
        g[GoalChannel.COS_H], g[GoalChannel.SIN_H] = np.cos(heading), np.sin(heading)
        g[GoalChannel.VX], g[GoalChannel.VY] = speed * np.cos(heading), speed * np.sin(heading)
        return g

    # ------------------------------------------------------- method-specific steps
    def _encode(self, inputs: EncoderInputs, goal: torch.Tensor):
        """What the generator needs of the scene: here the context vector c (1, C)."""
        return self.backend.encode(inputs, goal)

    def _noise(self, k: int, gen, device) -> torch.Tensor:
        shape = (k, 1 + self.num_agents, self.future, 4)
        return torch.randn(shape, generator=gen).to(device)  # drawn on the CPU: the same noise on every device

    def _sample(self, c: torch.Tensor, k: int, gen) -> SampleResult:
        """K samples of the normalised joint future with the configured flow sampler."""
        ck = c.expand(k, -1).contiguous()
        z0 = self._noise(k, gen, c.device)

        def field_(z, t, index):
            return self.backend.velocity(z, t, ck[index] if len(index) != k else ck)

        sc = self.sampler
        if sc.method == "adaptive":
            return adaptive_euler(field_, z0, eta=sc.eta, eps_min=sc.eps_min, max_nfe=sc.max_nfe)
        if sc.method == "euler":
            return euler(field_, z0, sc.steps)
        return heun(field_, z0, sc.steps)

    def _refine(self, ego_xy: np.ndarray, goal_xy: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """(refined (K, Tf, 2), status per sample): the QP, or nothing."""
        refined = ego_xy.copy()
        status = ["not_refined"] * len(ego_xy)
        if self.refiner is not None:
            for i in range(len(ego_xy)):
                r = self.refiner.refine(ego_xy[i], np.zeros(2), goal=goal_xy, heading=0.0)  # ego frame: faces +x
                refined[i] = r.positions
                status[i] = r.status
        return refined, status

    def describe(self) -> dict:
        """The generator and refinement in plain values (for benchmark and evaluation records)."""
        return {**asdict(self.sampler), "refine": "qp" if self.refiner is not None else "none"}

    # -------------------------------------------------------------------- plan
    def plan(self, scenario_or_sample: Scenario | Sample, goal: Goal | None = None, num_samples: int = 1,
             seed: int | None = None) -> Plan:
        """Plan for the SDC of a scenario (or a prepared sample). ``goal`` replaces the
        sample's goal (paper Fig. 3); ``seed`` fixes the sampler noise (bit-identical plans)."""
        if num_samples < 1:
            raise FlowplanError("num_samples must be >= 1")
        t_start = time.perf_counter()
        sample = scenario_or_sample if isinstance(scenario_or_sample, Sample) else self.sample_of(scenario_or_sample)
        g = sample.goal if goal is None else self.goal_vector(sample, goal)
        batch = collate([{k: getattr(sample, k) for k in Sample.array_fields()}])
        t_feat = time.perf_counter()
        ctx = self._encode(EncoderInputs.of(batch), torch.from_numpy(np.asarray(g, np.float32))[None])
        t_enc = time.perf_counter()
        k = num_samples
        gen = torch.Generator().manual_seed(int(seed)) if seed is not None else None
        res = self._sample(ctx, k, gen)
        states = (res.z.cpu() * self.norm_std + self.norm_mean).numpy().astype(np.float64)  # (K, 1 + N_o, Tf, 4)
        t_samp = time.perf_counter()
        ego = states[:, 0]
        refined, status = self._refine(ego[..., :2], np.asarray(g[:2], np.float64))
        t_qp = time.perf_counter()
        goal_err = np.linalg.norm(refined[:, -1] - np.asarray(g[:2], np.float64), axis=1)
        sel = int(np.argmin(goal_err))
        origin = sample.origin
        agents = states[:, 1:]
        agents_world = from_ego_frame(agents[..., :2], origin)
        timings = {"features": (t_feat - t_start) * 1e3, "encode": (t_enc - t_feat) * 1e3,
                   "sample": (t_samp - t_enc) * 1e3, "qp": (t_qp - t_samp) * 1e3,
                   "total": (time.perf_counter() - t_start) * 1e3}
        goal_world = np.array([*from_ego_frame(np.asarray(g[:2], np.float64), origin),
                               np.arctan2(g[GoalChannel.SIN_H], g[GoalChannel.COS_H]) + origin[2]])
        return Plan(
            scenario_id=sample.scenario_id, ego_track=int(sample.ego_track), origin=origin.copy(),
            goal_world=goal_world, goal_ego=np.asarray(g, np.float64), selected=sel,
            ego_plan_world=from_ego_frame(refined[sel], origin), ego_plan_ego=refined[sel],
            ego_plan_unrefined_world=from_ego_frame(ego[sel, :, :2], origin), ego_plan_unrefined_ego=ego[sel, :, :2],
            ego_samples_world=from_ego_frame(refined, origin),
            ego_samples_unrefined_world=from_ego_frame(ego[..., :2], origin), ego_samples_ego=refined,
            ego_states_ego=ego,
            agents_pred_world=agents_world, agents_pred_ego=agents, agents_valid=sample.agents_valid.astype(bool),
            nfe=res.nfe.numpy(),
            step_times=[t.numpy() for t in res.times], qp_status=status, timings_ms=timings)


__all__ = ["FlowPlanner", "Goal", "Plan", "SamplerConfig", "SAMPLERS"]
