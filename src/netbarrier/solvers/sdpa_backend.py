"""SDPA adapter through the ``sdpa-python`` wheel (optional: ``pip install netbarrier[sdpa]``).

The neutral problem ``min q^T x, b - A x in K`` is passed to SDPAP's conic
form ``min c^T x, A' x - b' in J, x in K'`` with ``A' = -A``, ``b' = -b``,
``K'`` free and ``J = K``; PSD rows are expanded from the scaled upper
triangle to SDPAP's full column-major ``n^2`` vectorisation.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import SolverUnavailableError
from ..sos.conic import SQRT2, ConeKind, ConicProblem, svec_indices
from .base import SolverOutput, SolverSettings, SolverStatus

NAME = "sdpa"
MIN_TOLERANCE = 1e-8

STATUS_MAP = {
    "pdOPT": SolverStatus.OPTIMAL,
    "pFEAS_dFEAS": SolverStatus.ALMOST_OPTIMAL,
    "pdFEAS": SolverStatus.ALMOST_OPTIMAL,
    "pINF_dFEAS": SolverStatus.INFEASIBLE,
    "pFEAS_dINF": SolverStatus.UNBOUNDED,
    "pdINF": SolverStatus.INFEASIBLE,
}


def unavailable_reason() -> str | None:
    try:
        import sdpap  # noqa: F401
    except ImportError:
        return "the sdpa-python package is not installed (pip install netbarrier[sdpa])"
    return None


def is_available() -> bool:
    return unavailable_reason() is None


def _full_expansion(order: int) -> sp.csr_matrix:
    """Matrix mapping an svec vector to the full column-major vectorisation."""
    rows, cols = svec_indices(order)
    scale = np.where(rows == cols, 1.0, 1.0 / SQRT2)
    k = np.arange(rows.size)
    full_a = cols * order + rows
    full_b = rows * order + cols
    off = rows != cols
    r = np.concatenate([full_a, full_b[off]])
    c = np.concatenate([k, k[off]])
    v = np.concatenate([scale, scale[off]])
    return sp.csr_matrix((v, (r, c)), shape=(order * order, rows.size))


def solve(problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
    if not is_available():
        raise SolverUnavailableError(unavailable_reason())
    import sdpap

    A = sp.csr_matrix(problem.A)
    blocks_a, blocks_b = [], []
    f = l = 0
    sizes = []
    for cone, rows in problem.cone_slices():
        part_a, part_b = -A[rows], -problem.b[rows]
        if cone.kind is ConeKind.PSD_TRIANGLE:
            expand = _full_expansion(cone.order)
            part_a, part_b = expand @ part_a, expand @ part_b
            sizes.append(cone.order)
        elif cone.kind is ConeKind.ZERO:
            f += cone.dim
        else:
            l += cone.dim
        blocks_a.append(sp.csr_matrix(part_a))
        blocks_b.append(np.asarray(part_b).reshape(-1))
    big_a = sp.vstack(blocks_a, format="csc")
    big_b = sp.csc_matrix(np.concatenate(blocks_b).reshape(-1, 1))
    c = sp.csc_matrix(problem.q.reshape(-1, 1))
    K = sdpap.SymCone(f=problem.A.shape[1])
    J = sdpap.SymCone(f=f, l=l, s=tuple(sizes))
    # SDPA (double precision) does not reach gaps below ~1e-8; asking for more ends in "noINFO".
    option = {"print": "display" if settings.verbose else "no", "maxIteration": int(settings.max_iterations),
              "epsilonStar": max(settings.tolerance_gap_rel, MIN_TOLERANCE),
              "epsilonDash": max(settings.tolerance_feasibility, MIN_TOLERANCE)}
    start = time.perf_counter()
    x, y, info, timeinfo, sdpainfo = sdpap.solve(big_a, big_b, c, K, J, option)
    elapsed = time.perf_counter() - start
    raw = str(sdpainfo.get("phasevalue", info.get("phasevalue", "unknown")))
    status = STATUS_MAP.get(raw, SolverStatus.FAILURE)
    xv = np.asarray(x.todense() if sp.issparse(x) else x, dtype=float).reshape(-1)
    return SolverOutput(
        solver=NAME, status=status, raw_status=raw, x=xv,
        primal_objective=float(info.get("primalObj", np.nan)), dual_objective=float(info.get("dualObj", np.nan)),
        iterations=int(sdpainfo.get("iteration", 0)), solve_time=elapsed,
    )
