"""Every planning method by name, as plain data: the checkpoint family it needs, the
shipped model it uses by default, its generator and its refinement. The one list
the CLI's choices, ``flowplan evaluate``, the demo, the latency bench and the
conformance tests read; :func:`flowplan.planner.build_planner` turns a name into a
planner. Plain data so that reading it loads no torch (``flowplan --help`` stays fast).

Methods are named as in the paper's tables (section V-C).
"""

from __future__ import annotations

from dataclasses import dataclass

from flowplan.core.errors import FlowplanError

#: the checkpoint families (a run config's ``method``: the network that is trained)
FAMILIES = ("flow", "diffusion", "consistency", "transformer")
#: inference backends of the flow methods' networks (planner.backends; docs/planner.md measures each):
#: eager PyTorch, frozen TorchScript graphs, the bf16 U-Net compiled by torch.compile, onnxruntime
BACKENDS = ("torch", "torch-graph", "torch-compile", "onnx")
#: methods of this family need no checkpoint (closed-form reference planners)
REFERENCE = "reference"
#: generators: "flow-calibrated" (variance-adaptive Euler at the checkpoint's eta), "euler" /
#: "ddpm" / "ddim" with ``steps``, "consistency" (the checkpoint's Karras levels), "transformer"
GENERATORS = ("flow-calibrated", "euler", "ddpm", "ddim", "consistency", "transformer", "goal-spline", "route-spline",
              "constant-velocity", "idm", "log")
#: what a method plans from: a prepared sample (every learned method, the closed-form references),
#: a scene with its map (``idm`` follows lane centre lines), or a simulator (``log``: the expert drives)
INPUTS = ("sample", "scene", "simulator")
#: refinements: the QP, capped gradient guidance, nothing
REFINEMENTS = ("qp", "guidance", "none", "guarded-route")
#: which of K samples drives: the one whose end is nearest the goal, or the best by the
#: selector's score of the sample's own joint prediction (:mod:`flowplan.planner.select`)
SELECTIONS = ("goal", "cost")
#: what the network is conditioned on: the goal pose 8 s ahead (the paper's; with the route where
#: the checkpoint sees one), or the route alone (the goal vector zeroed: what a driving stack has)
CONDITIONINGS = ("goal", "route")


@dataclass(frozen=True)
class Method:
    """One registered method."""

    name: str
    family: str
    checkpoint: str  # the shipped model used when no checkpoint is given ("" for a reference planner)
    generator: str
    steps: int  # function evaluations of fixed-step generators (0: set by the generator or the checkpoint)
    refine: str
    summary: str
    inputs: str = "sample"
    select: str = "goal"  # which sample drives: the one nearest the goal, or the best scored ("cost")
    conditioning: str = "goal"  # :data:`CONDITIONINGS`

    def __post_init__(self):
        if self.family not in FAMILIES + (REFERENCE,) or self.generator not in GENERATORS \
                or self.refine not in REFINEMENTS or self.inputs not in INPUTS or self.select not in SELECTIONS \
                or self.conditioning not in CONDITIONINGS:
            raise ValueError(f"method {self.name}: bad family, generator or refinement")


#: the flow methods' shipped model: cpu-small that sees its route (docs/training.md); it plans
#: better than cpu-small open loop and drives far better closed loop (docs/closed_loop.md).
#: ``flow-adaptive-guarded`` keeps cpu-small (it replaces the lateral plan and drove better with
#: it); cpu-small stays the paper's like-for-like model (the baselines' encoder, the demo's tables)
ROUTE_MODEL = "cpu-small-route"

METHODS: dict[str, Method] = {m.name: m for m in (
    Method("flow-adaptive", "flow", ROUTE_MODEL, "flow-calibrated", 0, "qp",
           "variance-adaptive Euler at the checkpoint's calibrated eta, then the QP (the paper's method)"),
    Method("flow-euler-5", "flow", ROUTE_MODEL, "euler", 5, "qp", "5 equal Euler steps, then the QP"),
    Method("flow-euler-50", "flow", ROUTE_MODEL, "euler", 50, "qp", "50 equal Euler steps, then the QP"),
    Method("flow-adaptive-guarded", "flow", "cpu-small", "flow-calibrated", 0, "guarded-route",
           "variance-adaptive Euler; its speed profile along the route's centre line (lateral offset within "
           "+-0.25 m), its progress capped by an IDM safety envelope behind the leader and red lights computed "
           "from the observed scene, no QP after it (needs a goal with a route, as the closed loop gives)",
           inputs="scene"),
    Method("flow-adaptive-select", "flow", ROUTE_MODEL, "flow-calibrated", 0, "qp",
           "variance-adaptive Euler and the QP on K = 8 samples (or more if asked), each also slower along "
           "its path (braked to a stop, or to half its speed); the one driven is the best by a score of its own "
           "joint prediction: collision with and time to the predicted agents, road edges, the route, progress "
           "and comfort (needs a scene with its map; a route if the goal has one)",
           inputs="scene", select="cost"),
    Method("flow-adaptive-route-only", "flow", "cpu-small", "flow-calibrated", 0, "qp",
           "flow-adaptive conditioned on the route alone, no goal pose (needs a checkpoint that sees the route "
           "and was trained with goal dropout)", conditioning="route"),
    Method("flow-adaptive-noqp", "flow", ROUTE_MODEL, "flow-calibrated", 0, "none",
           "variance-adaptive Euler, no QP"),
    Method("transformer", "transformer", "transformer-cpu-small", "transformer", 0, "none",
           "MTR-style decoder: one pass, the K best-scored joint modes (does not see the goal)"),
    Method("ddpm-10", "diffusion", "diffusion-cpu-small", "ddpm", 10, "none", "ancestral DDPM, 10 steps"),
    Method("ddpm-20", "diffusion", "diffusion-cpu-small", "ddpm", 20, "none", "ancestral DDPM, 20 steps"),
    Method("ddim", "diffusion", "diffusion-cpu-small", "ddim", 4, "none", "deterministic DDIM, 4 steps"),
    Method("consistency-guided", "consistency", "consistency-cpu-small", "consistency", 0, "guidance",
           "4-step consistency sampling, then capped gradient guidance"),
    Method("goal-spline", REFERENCE, "", "goal-spline", 0, "none",
           "reference: the ego's cubic Hermite curve to the goal state, agents at constant velocity"),
    Method("route-spline", REFERENCE, "", "route-spline", 0, "none",
           "reference: the ego along its route's centre line at the goal's arc length and speed (the route "
           "model's reference), agents at constant velocity"),
    Method("constant-velocity", REFERENCE, "", "constant-velocity", 0, "none",
           "reference: the ego and every agent keep their current velocity"),
    Method("idm", REFERENCE, "", "idm", 0, "none",
           "reference: the route's lane centre line at IDM speed behind the leader and red lights "
           "(the closed loop's strong baseline; needs a scene with its map)", inputs="scene"),
    Method("log", REFERENCE, "", "log", 0, "none",
           "reference: the expert drives (log replay: the logged ego; SUMO: SUMO's driver model); "
           "closed loop only", inputs="simulator"),
)}

#: the methods that plan from a prepared sample towards its goal (open-loop evaluation, the demo's
#: tables: the paper's goal-conditioned protocol; a route-only method needs its own checkpoint)
SAMPLE_METHODS = tuple(m.name for m in METHODS.values() if m.inputs == "sample" and m.conditioning == "goal")

#: the method a checkpoint of each family plans with when none is named
DEFAULT_METHOD = {"flow": "flow-adaptive", "diffusion": "ddpm-10", "consistency": "consistency-guided",
                  "transformer": "transformer"}


def method(name: str) -> Method:
    """The registered method ``name``, or a one-line error listing the names."""
    if name not in METHODS:
        raise FlowplanError(f"unknown method {name!r}: choose from {', '.join(METHODS)}")
    return METHODS[name]
