"""SDPA adapter through the ``sdpa-python`` wheel (optional: ``pip install netbarrier[sdpa]``).

Reduction to SDPAP's standard form ``min c^T y  s.t.  A y = b,  y in K``:

==========================================  =========================================
neutral problem (``A x + s = b``)           SDPAP
==========================================  =========================================
zero-cone rows                              equality rows ``A y = b`` (``J.f``)
nonnegative row ``-x_k + s = 0``            ``x_k`` becomes an ``l``-cone variable
other nonnegative row ``a x + s = b``       equality ``a x + sigma = b``, slack ``sigma`` in ``l``
PSD rows ``-svec(X) + s = 0`` on columns    the columns become a full ``n x n`` block in ``s``
other PSD rows                              slack block ``S`` with ``A x + svec(S) = b``
remaining columns                           free (``K.f``; SDPAP eliminates them)
==========================================  =========================================

The inverse reads ``x`` back from ``y`` (``svec`` of each block, scaled by ``sqrt(2)``
off the diagonal).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import SolverUnavailableError
from ..conic.problem import SQRT2, ConeKind, ConicProblem, svec_indices
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus

NAME = "sdpa"
MIN_TOLERANCE = 1e-8  # SDPA in double precision stalls ("noINFO") when asked for less

STATUS_MAP = {
    "pdOPT": SolverStatus.OPTIMAL,
    "pFEAS_dFEAS": SolverStatus.ALMOST_OPTIMAL,
    "pdFEAS": SolverStatus.ALMOST_OPTIMAL,
    "pINF_dFEAS": SolverStatus.INFEASIBLE,
    "pFEAS_dINF": SolverStatus.UNBOUNDED,
    "pdINF": SolverStatus.INFEASIBLE,
}


def unavailable_reason() -> str | None:
    """Why SDPA cannot be used here (one line, with the install hint), or None when it can."""
    try:
        import sdpap  # noqa: F401
    except ImportError:
        return "the sdpa-python package is not installed (pip install netbarrier[sdpa])"
    return None


def is_available() -> bool:
    """Whether SDPA can be used (:func:`unavailable_reason` is None)."""
    return unavailable_reason() is None


def _is_identity_block(block: sp.csr_matrix, b: np.ndarray) -> np.ndarray | None:
    """Columns ``j_r`` if every row ``r`` is exactly ``-e_{j_r}`` with ``b_r = 0``."""
    if np.any(b != 0) or np.any(np.diff(block.indptr) != 1) or np.any(block.data != -1.0):
        return None
    return block.indices.copy()


def reduce(problem: ConicProblem):
    """The SDPAP data and the column map of the reduction of the neutral ``problem`` (see module doc).

    Returns ``(A, b, c, (n_free, n_l, block sizes), T)`` with ``x = T y``."""
    A = sp.csr_matrix(problem.A)
    n = A.shape[1]
    owner = np.full(n, -1)  # -1 free, 0 nonnegative, k>0 PSD block k
    eq_a, eq_b, l_slack_rows, psd_specs = [], [], [], []
    nonneg_cols: list[int] = []
    for cone, rows in problem.cone_slices():
        block, rhs = A[rows], problem.b[rows]
        cols = _is_identity_block(block, rhs)
        if cone.kind is ConeKind.ZERO:
            eq_a.append(block), eq_b.append(rhs)
        elif cone.kind is ConeKind.NONNEGATIVE:
            for r in range(block.shape[0]):
                row = block[r]
                if row.nnz == 1 and row.data[0] == -1.0 and rhs[r] == 0 and owner[row.indices[0]] == -1:
                    owner[row.indices[0]] = 0
                    nonneg_cols.append(int(row.indices[0]))
                else:
                    l_slack_rows.append((row, rhs[r]))
        elif cols is not None and np.all(owner[cols] == -1):
            owner[cols] = len(psd_specs) + 1
            psd_specs.append(("columns", cone.order, cols))
        else:
            psd_specs.append(("slack", cone.order, (block, rhs)))
    free_cols = np.nonzero(owner == -1)[0]
    n_free, n_l = free_cols.size, len(nonneg_cols) + len(l_slack_rows)
    sizes = [spec[1] for spec in psd_specs]
    offsets = np.cumsum([0] + [s * s for s in sizes])
    width = n_free + n_l + int(offsets[-1])
    # map every original column to a linear combination of new variables: x = T y
    t_rows, t_cols, t_vals = [], [], []
    t_rows += free_cols.tolist(); t_cols += list(range(n_free)); t_vals += [1.0] * n_free  # noqa: E702
    t_rows += nonneg_cols; t_cols += list(range(n_free, n_free + len(nonneg_cols))); t_vals += [1.0] * len(nonneg_cols)  # noqa: E501,E702
    extra_eq_a, extra_eq_b = [], []
    for k, (kind, order, data) in enumerate(psd_specs):
        base = n_free + n_l + int(offsets[k])
        rows_, cols_ = svec_indices(order)
        full_a = cols_ * order + rows_
        full_b = rows_ * order + cols_
        scale = np.where(rows_ == cols_, 1.0, SQRT2 / 2)
        if kind == "columns":
            # x_svec = sqrt(2) X_ij = (X_ij + X_ji)/sqrt(2), diagonal X_ii
            for idx, col in enumerate(data):
                if rows_[idx] == cols_[idx]:
                    t_rows.append(col), t_cols.append(base + full_a[idx]), t_vals.append(1.0)
                else:
                    t_rows += [col, col]; t_cols += [base + full_a[idx], base + full_b[idx]]; t_vals += [scale[idx]] * 2  # noqa: E501,E702
        else:
            block, rhs = data  # A x + svec(S) = b
            conv = sp.csr_matrix((np.concatenate([scale, scale[rows_ != cols_]]),
                                  (np.concatenate([np.arange(rows_.size), np.nonzero(rows_ != cols_)[0]]),
                                   base + np.concatenate([full_a, full_b[rows_ != cols_]]))),
                                 shape=(rows_.size, width))
            extra_eq_a.append(("psd", block, conv)), extra_eq_b.append(rhs)
    T = sp.csr_matrix((t_vals, (t_rows, t_cols)), shape=(n, width))
    parts_a = [sp.vstack(eq_a) @ T] if eq_a else []
    parts_b = [np.concatenate(eq_b)] if eq_b else []
    for (_, block, conv), rhs in zip(extra_eq_a, extra_eq_b):
        parts_a.append(block @ T + conv)
        parts_b.append(rhs)
    for s_idx, (row, rhs) in enumerate(l_slack_rows):  # a x + sigma = b
        slack = sp.csr_matrix(([1.0], ([0], [n_free + len(nonneg_cols) + s_idx])), shape=(1, width))
        parts_a.append(row @ T + slack)
        parts_b.append(np.array([rhs]))
    big_a = sp.vstack(parts_a, format="csc")
    big_b = np.concatenate(parts_b)
    c = T.T @ problem.q
    return big_a, big_b, c, (n_free, n_l, tuple(sizes)), T


def solve(problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
    """Solve the neutral conic ``problem`` (``min q^T x``, ``A x + s = b``, ``s`` in the cones) with SDPA.

    ``settings`` are the shared :class:`~netbarrier.solvers.SolverSettings` (through the reduction of :func:`reduce`).  Returns the
    :class:`~netbarrier.solvers.SolverOutput` with ``x``, ``s``, ``z`` in the neutral problem's
    layout and the solver's status mapped to :class:`~netbarrier.solvers.SolverStatus`; raises
    SolverUnavailableError when SDPA is missing.
    """
    if not is_available():
        raise SolverUnavailableError(unavailable_reason())
    import sdpap

    big_a, big_b, c, (f, l, sizes), T = reduce(problem)
    K = sdpap.SymCone(f=f, l=l, s=sizes)
    J = sdpap.SymCone(f=big_a.shape[0])
    option = {"print": "display" if settings.verbose else "no", "maxIteration": int(settings.max_iterations),
              "epsilonStar": max(settings.tolerance_gap_rel, MIN_TOLERANCE),
              "epsilonDash": max(settings.tolerance_feasibility, MIN_TOLERANCE)}
    start = time.perf_counter()
    y, _, info, _, sdpainfo = sdpap.solve(big_a, sp.csc_matrix(big_b.reshape(-1, 1)),
                                          sp.csc_matrix(c.reshape(-1, 1)), K, J, option)
    elapsed = time.perf_counter() - start
    raw = str(sdpainfo.get("phasevalue", info.get("phasevalue", "unknown")))
    status = STATUS_MAP.get(raw, SolverStatus.FAILURE)
    yv = np.asarray(y.todense() if sp.issparse(y) else y, dtype=float).reshape(-1)
    return SolverOutput(
        solver=NAME, status=status, raw_status=raw, x=T @ yv,
        primal_objective=float(problem.q @ (T @ yv)), dual_objective=float(info.get("dualObj", np.nan)),
        iterations=int(sdpainfo.get("iteration", 0)), solve_time=elapsed,
    )
