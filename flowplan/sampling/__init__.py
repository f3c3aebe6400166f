"""Samplers for the flow ODE dz/dt = v(z, t); they take a velocity callable and
know nothing of the model (docs/design.md section 4)."""

from flowplan.sampling.flow import SampleResult, adaptive_euler, euler, heun

__all__ = ["SampleResult", "adaptive_euler", "euler", "heun"]
