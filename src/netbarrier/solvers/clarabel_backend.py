"""Clarabel adapter (the default backend)."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import SolverUnavailableError
from ..conic.problem import ConeKind, ConicProblem
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus

NAME = "clarabel"

STATUS_MAP = {
    "Solved": SolverStatus.OPTIMAL,
    "AlmostSolved": SolverStatus.ALMOST_OPTIMAL,
    "PrimalInfeasible": SolverStatus.INFEASIBLE,
    "AlmostPrimalInfeasible": SolverStatus.ALMOST_INFEASIBLE,
    "DualInfeasible": SolverStatus.UNBOUNDED,
    "AlmostDualInfeasible": SolverStatus.ALMOST_UNBOUNDED,
    "MaxIterations": SolverStatus.FAILURE,
    "MaxTime": SolverStatus.FAILURE,
    "NumericalError": SolverStatus.FAILURE,
    "InsufficientProgress": SolverStatus.FAILURE,
    "CallbackTerminated": SolverStatus.FAILURE,
    "Unsolved": SolverStatus.FAILURE,
}


def _module():
    try:
        import clarabel
    except ImportError as exc:  # pragma: no cover - clarabel is a runtime dependency
        raise SolverUnavailableError("the clarabel package is not installed (pip install clarabel)") from exc
    return clarabel


def unavailable_reason() -> str | None:
    """Why Clarabel cannot be used here (one line, with the install hint), or None when it can."""
    try:
        _module()
    except SolverUnavailableError as exc:  # pragma: no cover
        return str(exc)
    return None


def is_available() -> bool:
    """Whether Clarabel can be used (:func:`unavailable_reason` is None)."""
    return unavailable_reason() is None


def solve(problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
    """Solve the neutral conic ``problem`` (``min q^T x``, ``A x + s = b``, ``s`` in the cones) with Clarabel.

    ``settings`` are the shared :class:`~netbarrier.solvers.SolverSettings`.  Returns the
    :class:`~netbarrier.solvers.SolverOutput` with ``x``, ``s``, ``z`` in the neutral problem's
    layout and the solver's status mapped to :class:`~netbarrier.solvers.SolverStatus`; raises
    SolverUnavailableError when Clarabel is missing.
    """
    clarabel = _module()
    cones = []
    for cone in problem.cones:
        if cone.kind is ConeKind.ZERO:
            cones.append(clarabel.ZeroConeT(cone.order))
        elif cone.kind is ConeKind.NONNEGATIVE:
            cones.append(clarabel.NonnegativeConeT(cone.order))
        else:
            cones.append(clarabel.PSDTriangleConeT(cone.order))
    opts = clarabel.DefaultSettings()
    opts.verbose = settings.verbose
    opts.max_iter = int(settings.max_iterations)
    opts.tol_gap_abs = settings.tolerance_gap_abs
    opts.tol_gap_rel = settings.tolerance_gap_rel
    opts.tol_feas = settings.tolerance_feasibility
    if settings.time_limit is not None:
        opts.time_limit = float(settings.time_limit)
    if settings.threads is not None:
        opts.max_threads = int(settings.threads)
    opts.iterative_refinement_enable = bool(settings.refine_directions)
    n = problem.A.shape[1]
    start = time.perf_counter()
    solver = clarabel.DefaultSolver(sp.csc_matrix((n, n)), problem.q, sp.csc_matrix(problem.A), problem.b, cones, opts)
    sol = solver.solve()
    elapsed = time.perf_counter() - start
    raw = str(sol.status)
    status = STATUS_MAP.get(raw, SolverStatus.FAILURE)
    return SolverOutput(
        solver=NAME,
        status=status,
        raw_status=raw,
        x=np.array(sol.x),
        s=np.array(sol.s),
        z=np.array(sol.z),
        primal_objective=float(sol.obj_val),
        dual_objective=float(getattr(sol, "obj_val_dual", np.nan)),
        iterations=int(sol.iterations),
        solve_time=elapsed,
        extra={"r_prim": float(getattr(sol, "r_prim", np.nan)), "r_dual": float(getattr(sol, "r_dual", np.nan))},
    )
