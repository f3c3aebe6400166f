"""A smooth basis for trajectories over the planning horizon: clamped uniform B-splines.

Used where a trajectory should be smooth by construction: the transformer
baseline's output head (:class:`flowplan.model.baselines.TransformerNet`).
"""

from __future__ import annotations

import torch


def bspline_basis(n: int, length: int, degree: int = 3) -> torch.Tensor:
    """(length, n) clamped uniform B-spline basis of ``degree`` with ``n`` control points, at the
    future steps t = (k + 1) / length (Cox-de Boor). Rows sum to 1 and the last row is the last
    control point alone, so a mode's end point is one output."""
    if n <= degree:
        raise ValueError(f"a degree-{degree} B-spline needs more than {degree} control points")
    inner = torch.linspace(0.0, 1.0, n - degree + 1, dtype=torch.float64)
    knots = torch.cat([torch.zeros(degree), inner, torch.ones(degree)])
    t = torch.arange(1, length + 1, dtype=torch.float64) / length
    # degree 0: indicator of [k_i, k_i+1); t = 1 belongs to the last non-empty span
    b = ((knots[None, :-1] <= t[:, None]) & (t[:, None] < knots[None, 1:])).double()
    b[t == 1.0, n - 1] = 1.0
    for d in range(1, degree + 1):
        m = len(knots) - d - 1
        left_den = knots[d:d + m] - knots[:m]
        right_den = knots[d + 1:d + 1 + m] - knots[1:1 + m]
        left = torch.where(left_den > 0, (t[:, None] - knots[None, :m]) / left_den.clamp_min(1e-12), 0.0)
        right = torch.where(right_den > 0, (knots[None, d + 1:d + 1 + m] - t[:, None]) / right_den.clamp_min(1e-12),
                            0.0)
        b = left * b[:, :m] + right * b[:, 1:m + 1]
    return b
