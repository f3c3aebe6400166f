"""Latency measurement behind ``flowplan bench``: the planner's stages timed per backend, cold
and online along replayed drives. It sits above the evaluation and the simulators it drives."""
