"""Evaluation: the paper's metrics (docs/design.md section 5), the harness behind
``flowplan evaluate`` and the latency benchmark behind ``flowplan bench``."""
