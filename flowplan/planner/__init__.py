"""The planner: composes features, the trained networks (torch or onnxruntime),
a sampler and the QP refinement. Only this package, eval and cli compose everything."""

from flowplan.planner.planner import SAMPLERS, FlowPlanner, Goal, Plan, SamplerConfig

__all__ = ["FlowPlanner", "Goal", "Plan", "SAMPLERS", "SamplerConfig"]
