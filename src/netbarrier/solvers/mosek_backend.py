"""MOSEK adapter (optional: ``pip install netbarrier[mosek]`` plus a licence).

Uses the Optimizer API on the standard form of :func:`sdpa_backend.reduce`
(free and nonnegative scalar variables, PSD blocks as bar variables, equality
rows).  A row's coefficients ``a_ij`` on the full vectorisation of a block
become the symmetric matrix ``A_bar`` with ``<A_bar, X> = sum a_ij X_ij``:
lower-triangle entries ``(a_ij + a_ji) / 2``, diagonal ``a_ii``.
"""

from __future__ import annotations

import time
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from ..errors import SolverUnavailableError
from ..conic.problem import ConicProblem
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus
from .sdpa_backend import reduce

NAME = "mosek"


@lru_cache(maxsize=1)
def unavailable_reason() -> str | None:
    """Why MOSEK cannot be used here (one line, with the install hint), or None when it can."""
    try:
        import mosek
    except ImportError:
        return "the mosek package is not installed (pip install netbarrier[mosek])"
    try:  # a one-variable LP tells whether a licence can be checked out
        with mosek.Env() as env, env.Task() as task:
            task.appendvars(1)
            task.putvarbound(0, mosek.boundkey.fx, 0.0, 0.0)
            task.optimize()
    except mosek.Error as exc:
        return f"MOSEK is installed but cannot run: {exc}"
    return None


def is_available() -> bool:
    """Whether MOSEK can be used (:func:`unavailable_reason` is None)."""
    return unavailable_reason() is None


def lower_triangle_entries(full_row: np.ndarray, order: int):
    """``(i, j, value)`` with ``i >= j`` of ``A_bar`` for coefficients on ``vec(X)`` (column-major).

    ``full_row`` holds one row's ``order * order`` coefficients on the block's full
    vectorisation; the result is the symmetrised lower triangle's nonzero entries.
    """
    a = np.asarray(full_row, dtype=float).reshape(order, order, order="F")
    sym = (a + a.T) / 2
    i, j = np.tril_indices(order)
    keep = sym[i, j] != 0
    return i[keep], j[keep], sym[i, j][keep]


def _status(mosek, task) -> tuple[SolverStatus, str]:
    solsta = task.getsolsta(mosek.soltype.itr)
    raw = str(solsta)
    if solsta == mosek.solsta.optimal:
        return SolverStatus.OPTIMAL, raw
    if solsta == mosek.solsta.prim_infeas_cer:
        return SolverStatus.INFEASIBLE, raw
    if solsta == mosek.solsta.dual_infeas_cer:
        return SolverStatus.UNBOUNDED, raw
    return SolverStatus.FAILURE, raw


def solve(problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
    """Solve the neutral conic ``problem`` (``min q^T x``, ``A x + s = b``, ``s`` in the cones) with MOSEK.

    ``settings`` are the shared :class:`~netbarrier.solvers.SolverSettings` (through :func:`~netbarrier.solvers.sdpa_backend.reduce`).  Returns the
    :class:`~netbarrier.solvers.SolverOutput` with ``x``, ``s``, ``z`` in the neutral problem's
    layout and the solver's status mapped to :class:`~netbarrier.solvers.SolverStatus`; raises
    SolverUnavailableError when MOSEK is missing.
    """
    if not is_available():
        raise SolverUnavailableError(unavailable_reason())
    import mosek

    big_a, big_b, c, (n_free, n_l, sizes), T = reduce(problem)
    big_a = sp.csr_matrix(big_a)
    n_scalar = n_free + n_l
    offsets = np.cumsum([n_scalar] + [s * s for s in sizes])
    start = time.perf_counter()
    with mosek.Env() as env, env.Task() as task:
        if settings.verbose:
            task.set_Stream(mosek.streamtype.log, lambda text: print(text, end=""))
        task.putdouparam(mosek.dparam.intpnt_co_tol_rel_gap, settings.tolerance_gap_rel)
        task.putdouparam(mosek.dparam.intpnt_co_tol_pfeas, settings.tolerance_feasibility)
        task.putdouparam(mosek.dparam.intpnt_co_tol_dfeas, settings.tolerance_feasibility)
        task.putintparam(mosek.iparam.intpnt_max_iterations, int(settings.max_iterations))
        if settings.time_limit is not None:
            task.putdouparam(mosek.dparam.optimizer_max_time, float(settings.time_limit))
        task.appendvars(n_scalar)
        task.appendbarvars(list(sizes))
        task.appendcons(big_a.shape[0])
        for j in range(n_scalar):
            key = mosek.boundkey.fr if j < n_free else mosek.boundkey.lo
            task.putvarbound(j, key, 0.0, 0.0)
            task.putcj(j, float(c[j]))
        for r in range(big_a.shape[0]):
            row = big_a[r]
            scalar = row.indices < n_scalar
            task.putarow(r, row.indices[scalar].tolist(), row.data[scalar].tolist())
            task.putconbound(r, mosek.boundkey.fx, float(big_b[r]), float(big_b[r]))
            for k, order in enumerate(sizes):
                segment = row.toarray().ravel()[offsets[k]:offsets[k + 1]]
                if segment.any():
                    i, j, v = lower_triangle_entries(segment, order)
                    task.putbaraij(r, k, [task.appendsparsesymmat(order, i.tolist(), j.tolist(), v.tolist())], [1.0])
        for k, order in enumerate(sizes):
            segment = c[offsets[k]:offsets[k + 1]]
            if np.any(segment):
                i, j, v = lower_triangle_entries(segment, order)
                task.putbarcj(k, [task.appendsparsesymmat(order, i.tolist(), j.tolist(), v.tolist())], [1.0])
        task.putobjsense(mosek.objsense.minimize)
        task.optimize()
        status, raw = _status(mosek, task)
        y = np.zeros(T.shape[1])
        y[:n_scalar] = task.getxx(mosek.soltype.itr)
        for k, order in enumerate(sizes):
            full = _symmetric_from_lower(np.array(task.getbarxj(mosek.soltype.itr, k)), order)
            y[offsets[k]:offsets[k + 1]] = full.reshape(-1, order="F")
        iterations = task.getintinf(mosek.iinfitem.intpnt_iter)
    elapsed = time.perf_counter() - start
    x = T @ y
    return SolverOutput(solver=NAME, status=status, raw_status=raw, x=x, primal_objective=float(problem.q @ x),
                        iterations=int(iterations), solve_time=elapsed)


def _symmetric_from_lower(lower: np.ndarray, order: int) -> np.ndarray:
    """Full symmetric matrix from MOSEK's lower triangle stored column by column."""
    out = np.zeros((order, order))
    cols = np.repeat(np.arange(order), np.arange(order, 0, -1))
    rows = np.concatenate([np.arange(j, order) for j in range(order)])
    out[rows, cols] = lower
    out[cols, rows] = lower
    return out
