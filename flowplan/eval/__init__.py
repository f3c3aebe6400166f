"""Evaluation: the paper's metrics (DESIGN.md section 5) and the harness behind
``flowplan evaluate``."""
