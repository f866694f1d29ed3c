"""SCS adapter (optional: ``pip install netbarrier[scs]``).

SCS stores a PSD cone as the *lower* triangle, column-major, scaled by
``sqrt(2)``; the neutral problem uses the upper triangle, so rows of each PSD
block are permuted on the way in and the slack/dual on the way out.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import SolverUnavailableError
from ..conic.problem import ConeKind, ConicProblem
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus

NAME = "scs"

STATUS_MAP = {
    1: SolverStatus.OPTIMAL,
    2: SolverStatus.ALMOST_OPTIMAL,
    -1: SolverStatus.UNBOUNDED,
    -6: SolverStatus.ALMOST_UNBOUNDED,  # "unbounded_inaccurate"
    -2: SolverStatus.INFEASIBLE,
    -7: SolverStatus.ALMOST_INFEASIBLE,  # "infeasible_inaccurate"
}


def unavailable_reason() -> str | None:
    """Why SCS cannot be used here (one line, with the install hint), or None when it can."""
    try:
        import scs  # noqa: F401
    except ImportError:
        return "the scs package is not installed (pip install netbarrier[scs])"
    return None


def is_available() -> bool:
    """Whether SCS can be used (:func:`unavailable_reason` is None)."""
    return unavailable_reason() is None


def lower_from_upper(order: int) -> np.ndarray:
    """``perm[p]``: upper-triangle index of the p-th lower-triangle (column-major) entry
    of an ``order x order`` block."""
    perm = []
    for col in range(order):
        for row in range(col, order):
            perm.append(row * (row + 1) // 2 + col)  # entry (row, col) == upper (col, row)
    return np.array(perm, dtype=np.int64)


def solve(problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
    """Solve the neutral conic ``problem`` (``min q^T x``, ``A x + s = b``, ``s`` in the cones) with SCS.

    ``settings`` are the shared :class:`~netbarrier.solvers.SolverSettings` (SCS gets
    ``100 * max_iterations``).  Returns the
    :class:`~netbarrier.solvers.SolverOutput` with ``x``, ``s``, ``z`` in the neutral problem's
    layout and the solver's status mapped to :class:`~netbarrier.solvers.SolverStatus`; raises
    SolverUnavailableError when SCS is missing.
    """
    if not is_available():
        raise SolverUnavailableError(unavailable_reason())
    import scs

    perm = np.arange(problem.A.shape[0])
    cone = {"z": 0, "l": 0, "s": []}
    for c, rows in problem.cone_slices():
        if c.kind is ConeKind.ZERO:
            cone["z"] += c.dim
        elif c.kind is ConeKind.NONNEGATIVE:
            cone["l"] += c.dim
        else:
            cone["s"].append(c.order)
            perm[rows] = rows.start + lower_from_upper(c.order)
    A = sp.csc_matrix(sp.csr_matrix(problem.A)[perm])
    data = {"A": A, "b": problem.b[perm], "c": problem.q}
    start = time.perf_counter()
    solver = scs.SCS(
        data, cone, verbose=settings.verbose, eps_abs=settings.tolerance_gap_abs,
        eps_rel=settings.tolerance_gap_rel, max_iters=100 * int(settings.max_iterations),
        time_limit_secs=float(settings.time_limit or 0.0),
    )
    sol = solver.solve()
    elapsed = time.perf_counter() - start
    info = sol["info"]
    status = STATUS_MAP.get(int(info["status_val"]), SolverStatus.FAILURE)
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(perm.size)
    return SolverOutput(
        solver=NAME, status=status, raw_status=str(info["status"]), x=np.asarray(sol["x"]),
        s=np.asarray(sol["s"])[inverse], z=np.asarray(sol["y"])[inverse],
        primal_objective=float(info["pobj"]), dual_objective=float(info["dobj"]),
        iterations=int(info["iter"]), solve_time=elapsed,
    )
