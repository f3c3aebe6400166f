"""Evaluation: the paper's metrics (DESIGN.md section 5), the harness behind
``flowplan evaluate`` and the latency benchmark behind ``flowplan bench``."""
