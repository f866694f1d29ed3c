"""The solver-neutral conic problem ``min q^T x, A x + s = b, s in K``, the solver contract
(settings in; status and raw output back) and the memory estimate of a solve.

What every solver adapter sees and nothing more; may import :mod:`netbarrier.math` and the flat
modules only.
"""

from .contract import SolverOutput, SolverSettings, SolverStatus
from .problem import Cone, ConeKind, ConicProblem, smat, svec, svec_indices, triangle_size

__all__ = ["Cone", "ConeKind", "ConicProblem", "SolverOutput", "SolverSettings", "SolverStatus", "smat", "svec",
           "svec_indices", "triangle_size"]
