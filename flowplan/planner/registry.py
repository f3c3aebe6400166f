"""Building a planner from a registered method (:mod:`flowplan.core.methods`) and a
checkpoint: the backend, the generator and the refinement the method names."""

from __future__ import annotations

from pathlib import Path

import torch

from flowplan.checkpoint import Checkpoint, build_net, load_checkpoint, shipped
from flowplan.core.errors import FlowplanError
from flowplan.core.io import cache_dir, content_digest
from flowplan.core.machine import auto_precision
from flowplan.core.methods import BACKENDS, DEFAULT_METHOD, METHODS, REFERENCE, Method, method
from flowplan.data.features import FEATURE_PRESETS
from flowplan.export import OnnxBackend, OnnxOptions, export_onnx
from flowplan.model.space import TrajectorySpace
from flowplan.planner.backends import TorchBackend, TorchCompileBackend, TorchGraphBackend
from flowplan.planner.generators import (ConsistencyGenerator, DiffusionGenerator, FlowGenerator, SamplerConfig,
                                         TransformerGenerator)
from flowplan.planner.planner import ScenePlanner
from flowplan.planner.idm import IdmPlanner, safety_envelope
from flowplan.planner.reference import LogPlanner, ReferencePlanner
from flowplan.planner.refiners import GuidanceRefinement, NoRefinement, QPRefinement, RouteRefinement
from flowplan.planner.select import SampleSelector
from flowplan.refine import QPConfig
from flowplan.refine.qp import ROUTE_TRACK_WEIGHT

#: the value of ``qp`` that keeps the method's own refinement
METHOD_QP = "method"


def make_generator(spec: Method, ck: Checkpoint, sampler: SamplerConfig | None = None):
    """The generator of a method on a checkpoint; ``sampler`` overrides a flow method's."""
    if sampler is not None:
        if spec.family != "flow":
            raise FlowplanError(f"method {spec.name}: a sampler override applies to the flow methods only")
        return FlowGenerator(sampler)
    g = spec.generator
    if g == "flow-calibrated":
        return FlowGenerator(SamplerConfig(**ck.sampler) if ck.sampler else SamplerConfig())
    if g == "euler":
        return FlowGenerator(SamplerConfig(method="euler", steps=spec.steps))
    if g in ("ddpm", "ddim"):
        return DiffusionGenerator(g, spec.steps)
    if g == "consistency":
        return ConsistencyGenerator.of(ck.run.model)
    return TransformerGenerator()


def space_of(ck: Checkpoint) -> TrajectorySpace:
    """The trajectory space of a checkpoint, with its fitted scales (from the weights, or from
    an export's meta.json)."""
    run = ck.run
    space = TrajectorySpace(run.model.space, run.model.num_agents, run.model.future, ck.normalizer)
    state = {k.removeprefix("space."): v for k, v in ck.weights.items() if k.startswith("space.")}
    if ck.kind == "onnx":
        state = {k: torch.tensor(v) for k, v in ck.meta["onnx"].get("space", {}).items()}
    space.load_state_dict(state)
    return space


def _onnx_dir(ck: Checkpoint) -> Path:
    """Where a checkpoint's ONNX export is kept: the user cache, keyed by the file's content
    (a shipped model may live in a read-only site-packages)."""
    return cache_dir() / "onnx" / f"{Path(ck.source).stem}-{content_digest(ck.source)}"


#: the methods' QP keeps its plan this many metres behind the agents it predicts on the ego's way
#: (:class:`~flowplan.refine.qp.QPConfig` ``clearance``; docs/closed_loop.md)
METHOD_CLEARANCE = 1.0


def build_planner(name: str, checkpoint: str | Path | Checkpoint | None = None, *, backend: str = "torch",
                  sampler: SamplerConfig | None = None, qp: QPConfig | None | str = METHOD_QP,
                  threads: int | None = None, precision: str = "auto", device: str = "cpu",
                  onnx: OnnxOptions = OnnxOptions(), first_sample: str = "mode") -> ScenePlanner | ReferencePlanner:
    """The planner of method ``name`` on ``checkpoint`` (a path, an export folder, a shipped
    model's name, a loaded :class:`Checkpoint`; default: the method's shipped model).
    ``sampler`` overrides a flow method's sampler; ``qp`` a QPConfig, None (no refinement) or
    "method" (the method's own). ``backend`` (:func:`make_backend`): "torch", or for the flow
    methods "torch-graph", "torch-compile", "onnx" (run as ``onnx`` says). ``precision`` "auto"
    (the default): what :func:`~flowplan.core.machine.auto_precision` picks for this network on
    this CPU -- bf16-gemm for paper-size networks on CPUs with native bf16, else fp32.
    ``first_sample``: "mode" (the first sample starts at zero noise) or "random". The planner
    comes ready: its refinement's compiled kernels loaded (:meth:`ScenePlanner.warm_up` pays the
    rest of the one-time costs: compiles, traces)."""
    spec = method(name)
    if spec.family == REFERENCE:  # no network: a checkpoint, if given, only fixes the sample layout
        ck = checkpoint if isinstance(checkpoint, Checkpoint) or checkpoint is None else load_checkpoint(checkpoint)
        features = ck.features if ck is not None else FEATURE_PRESETS["cpu-small"]
        if spec.generator == "idm":
            return IdmPlanner(features, name=name)
        if spec.generator == "log":
            return LogPlanner(name)
        return ReferencePlanner(spec.generator, features, name)
    ck = checkpoint if isinstance(checkpoint, Checkpoint) else load_checkpoint(checkpoint or spec.checkpoint)
    if ck.method != spec.family:
        raise FlowplanError(f"{ck.source}: a {ck.method} checkpoint; method {name} needs a {spec.family} one")
    be = make_backend(name, ck, backend, threads, precision, device, onnx)
    run = ck.run
    if qp == METHOD_QP:
        track = ROUTE_TRACK_WEIGHT if run.model.space.reference == "route" else QPConfig.w_track
        # a plan from the route alone has no goal to be pulled to (with the goal box: SUMO 49.8 ->
        # 66.9 without, first 19 catalogue scenes, docs/closed_loop.md)
        nogoal = dict(w_terminal=0.0, w_goal=0.0) if spec.conditioning == "route" else {}
        refiner = {"qp": lambda: QPRefinement(QPConfig(w_track=track, clearance=METHOD_CLEARANCE, **nogoal),
                                              run.model.future),
                   # the corridor without the QP after it: the QP pulled SUMO drives 1-1.5 m off the centre line
                   "guarded-route": lambda: RouteRefinement(NoRefinement(), envelope=safety_envelope),
                   "guidance": GuidanceRefinement, "none": NoRefinement}[spec.refine]()
    else:
        refiner = NoRefinement() if qp is None else QPRefinement(qp, run.model.future)
    if spec.conditioning == "route" and not (run.model.encoder.route and run.train.augment.goal_dropout > 0):
        raise FlowplanError(f"{ck.source}: method {name} plans from the route alone, and this checkpoint "
                            + ("was not trained without goals (train.augment.goal_dropout)" if run.model.encoder.route
                               else "does not see the route"))
    if spec.family == "flow" and spec.conditioning == "goal" and run.train.augment.goal_free:
        raise FlowplanError(f"{ck.source}: trained without goals (train.augment.goal_dropout 1); method {name} "
                            "plans towards a goal pose: use flow-adaptive-route-only")
    generator = make_generator(spec, ck, sampler)
    # the QP's compiled kernels load (or compile, after a fresh install) here, not inside the first
    # timed plan; after the first planner of a process this is one ~1 ms refinement
    refiner.warm_up()
    return ScenePlanner(be, ck.features, space_of(ck), generator, refiner, name=name, first_sample=first_sample,
                        selector=SampleSelector() if spec.select == "cost" else None,
                        conditioning=spec.conditioning)


def make_backend(name: str, ck: Checkpoint, backend: str, threads: int | None, precision: str, device: str,
                 onnx: OnnxOptions):
    """The backend that runs method ``name``'s networks of ``ck``, with every rule of which
    backend runs what in one place: "torch" (eager; every family), "torch-graph" (the flow
    methods: the encoder and the velocity step as frozen TorchScript graphs), "torch-compile"
    (the flow methods: the bf16 U-Net's velocity step compiled by torch.compile, precision
    bf16-gemm, also where the caller asked for fp32), "onnx" (the flow methods; an export folder
    as ``ck`` always runs on it)."""
    family = method(name).family
    if backend not in BACKENDS:
        raise FlowplanError(f"backend {backend!r}: one of {', '.join(BACKENDS)}")
    if family != "flow" and (backend != "torch" or ck.kind == "onnx"):
        raise FlowplanError(f"method {name}: the {backend} backend runs the flow methods (torch for the others)")
    if precision == "auto":
        precision = auto_precision(ck.run.model.encoder.d_model, device)
    if ck.kind == "onnx" or backend == "onnx":
        out = Path(ck.source) if ck.kind == "onnx" else Path(onnx.directory or _onnx_dir(ck))
        if not (out / "meta.json").exists():
            export_onnx(ck.source, out)
        return OnnxBackend(out, threads, None if onnx.providers is None else list(onnx.providers))
    if backend == "torch-graph":
        return TorchGraphBackend(build_net(ck), threads, precision=precision, device=device)
    if backend == "torch-compile":  # its one precision, also where the caller left fp32
        return TorchCompileBackend(build_net(ck), threads, precision="bf16-gemm" if precision == "fp32" else precision,
                                   device=device)
    return TorchBackend(build_net(ck), threads, precision=precision, device=device)


def load_planner(checkpoint: str | Path, method_name: str | None = None, **kw) -> ScenePlanner:
    """The planner of any checkpoint: ``method_name``, else its family's default method
    (flow -> flow-adaptive, diffusion -> ddpm-10, consistency -> consistency-guided)."""
    ck = load_checkpoint(checkpoint)
    return build_planner(method_name or DEFAULT_METHOD[ck.method], ck, **kw)


def shipped_methods() -> list[str]:
    """The methods that plan from a prepared sample and whose default checkpoint ships with the
    package (open-loop evaluation's default)."""
    have = shipped()
    return [m.name for m in METHODS.values() if m.inputs == "sample" and (m.checkpoint in have or m.family == REFERENCE)]
