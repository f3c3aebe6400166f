"""Post-processing of the ego plan: the refinement QP (paper section IV-C) with its comfort
term, the finite-difference kinematics it constrains, and gradient guidance."""

from flowplan.refine.kinematics import Kinematics, Violations, kinematics, violations
from flowplan.refine.qp import QP_PRESETS, QPConfig, QPRefiner, RefineResult

__all__ = ["Kinematics", "Violations", "QPConfig", "QPRefiner", "QP_PRESETS", "RefineResult", "kinematics",
           "violations"]
