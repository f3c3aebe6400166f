"""Planning: the :class:`Planner` interface, the generative :class:`ScenePlanner` behind
every method, the method registry, eta calibration. Composes features, networks
(torch or onnxruntime), samplers and refinement; only eval, sim, viz and cli sit above it."""

from flowplan.planner.generators import SAMPLERS, SamplerConfig
from flowplan.planner.planner import Goal, Plan, Planner, ScenePlanner
from flowplan.core.methods import DEFAULT_METHOD, METHODS, method
from flowplan.planner.registry import build_planner, load_planner

__all__ = ["DEFAULT_METHOD", "Goal", "METHODS", "Plan", "Planner", "SAMPLERS", "SamplerConfig", "ScenePlanner",
           "build_planner", "load_planner", "method"]
