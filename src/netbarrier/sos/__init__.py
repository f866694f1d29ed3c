"""SOS programming: programs over named indeterminates compiled to conic problems."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..errors import SOSProgramError
from ..solvers import SolverSettings, SolverStatus, resolve
from .basis import gram_basis
from .compile import CompiledProgram, compile_program, with_gram_margin
from .conic import Cone, ConeKind, ConicProblem, smat, svec
from .memory import check_memory, estimate_solver_memory
from .program import DecisionBlock, SOSConstraint, SOSProgram
from .result import NoSolutionError, SOSResult, gram_to_polynomial


def solve_program(program: SOSProgram, solver=None, settings: SolverSettings | None = None,
                  interior: bool = True, interior_slack: float = 1e-7, max_interior_slack: float = 1e-3,
                  retry_tolerances=(1e-8, 1e-7), build_started: float | None = None,
                  margin_first: float | None = None) -> SOSResult:
    """Compile ``program``, solve it and wrap the answer.

    Parameters
    ----------
    program : SOSProgram
        The program to compile (:func:`~netbarrier.sos.compile.compile_program`) and solve.
    solver : str or backend object, optional
        ``"clarabel"`` (default), ``"scs"``, ``"sdpa"``, ``"mosek"`` or an object with ``solve``.
    settings : SolverSettings, optional
        Tolerances and limits (defaults documented on :class:`SolverSettings`).
    interior : bool
        After an optimal solve, re-solve for the largest common margin of the main
        Gram matrices (``Q_0 - t I >= 0`` for every certificate) with the
        objective held within ``interior_slack`` of its optimum (default True).  An
        optimum sits on the boundary of the PSD cone, where no floating-point
        certificate can be validated; the re-solve returns a strictly interior
        point whose objective is at most ``interior_slack * (1 + |f*|)`` worse.
    interior_slack : float
        Initial relative objective slack of the interior re-solve (default ``1e-7``); it grows
        tenfold while the margin is too small to absorb the residual, up to ``max_interior_slack``
        (default ``1e-3``).  The slack actually used is in ``result.output.extra``.
    max_interior_slack : float
        The largest objective slack of the interior re-solve (default ``1e-3``).
    retry_tolerances : sequence of float
        When the solver stops "almost optimal", re-solve with these (looser) tolerances in
        turn (default ``(1e-8, 1e-7)``).  An "optimal" answer at a looser tolerance is
        still only a candidate: the validator decides whether it is a certificate.
    build_started : float, optional
        ``time.perf_counter()`` at which building the program began, so that
        ``build_time`` covers everything before the solver starts.
    margin_first : float, optional
        Try one solve of the margin-priced problem first (default None: do not):

        .. math::  \\min_{x,t}\\; q^T x - w\\,t \\quad\\text{s.t.}\\quad Q_b(x) - t I \\succeq 0,\\;
                   0 \\le t \\le t_{cap}

        with ``t_cap = margin_first`` and weight ``w = 1e-4 / t_cap``, so the objective is at
        most ``1e-4`` worse than the best point that meets the multiplier floor.  The point
        is projected onto the equalities (least norm); when its margin then passes the
        interior forecast it is the answer (one SDP instead of two or more), otherwise the
        default optimal-then-interior path runs.  The validator decides either way.
    """
    start = time.perf_counter() if build_started is None else build_started
    backend = resolve(solver)
    settings = settings or SolverSettings()
    compiled = compile_program(program)
    if getattr(backend, "NAME", None) == "clarabel":  # refuse what would not fit, before the solver allocates it
        check_memory(compiled.problem)
    build_time = time.perf_counter() - start
    phases = []
    if interior and margin_first is not None:
        priced = _margin_priced(program, compiled, backend, settings, margin_first, retry_tolerances)
        phases.append(priced[0])
        if priced[1] is not None:
            return SOSResult(program, compiled, priced[0], build_time, tuple(phases), priced[1])
    output = backend.solve(compiled.problem, settings)
    phases.append(output)
    for tolerance in retry_tolerances:
        if output.status is not SolverStatus.ALMOST_OPTIMAL:
            break
        settings = replace(settings, tolerance_gap_abs=tolerance, tolerance_gap_rel=tolerance,
                           tolerance_feasibility=tolerance)
        output = backend.solve(compiled.problem, settings)
        phases.append(output)
    margin = None
    if interior and output.status is SolverStatus.OPTIMAL and output.x is not None:
        output, margin, extra = _interior_resolve(program, compiled, backend, settings, output,
                                                  interior_slack, max_interior_slack)
        phases += extra
    if len(phases) > 1 and phases[0].extra.get("interior", "").startswith("margin-first"):
        output = replace(output, solve_time=output.solve_time + phases[0].solve_time)  # the failed priced try
    return SOSResult(program, compiled, output, build_time, tuple(phases), margin)


def validation_result(program: SOSProgram, decisions) -> SOSResult:
    """An :class:`SOSResult` whose point is ``decisions``, reported optimal, for re-validating a saved
    certificate: nothing is compiled or solved (the validator reads the program and the point only).
    """
    import scipy.sparse as sp

    from ..solvers.base import SolverOutput

    x = np.asarray(decisions, dtype=float)
    width = program.width
    if x.shape != (width,):
        raise SOSProgramError(f"{x.size} decision values for a program with {width}")
    shell = ConicProblem(A=sp.csc_matrix((0, width)), b=np.zeros(0), q=np.zeros(width), cones=())
    main = tuple(con.blocks[0].name for con in program.sos_constraints)
    output = SolverOutput(solver="saved certificate", status=SolverStatus.OPTIMAL, raw_status="saved decision vector",
                          x=x)
    return SOSResult(program, CompiledProgram(shell, tuple(program.blocks), main), output, 0.0, (output,))


MULTIPLIER_FLOOR = 1e-8  # fixed eigenvalue floor of multiplier Gram matrices in the interior re-solve
PRICED_OBJECTIVE_LOSS = 1e-4  # margin_first: weight * cap, the most the objective can lose


def _forecast(compiled, x, t) -> bool:
    """The interior forecast: margin ``t`` above ``16 n_max r`` (``r`` the equality residual)."""
    problem = compiled.problem
    n_max = max((b.order for b in compiled.blocks if b.name in set(compiled.main_gram_blocks)), default=1)
    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    residual = float(np.abs(problem.b[:zero_rows] - problem.A[:zero_rows] @ x).max(initial=0.0))
    return t > 16.0 * n_max * residual


def _project_onto_equalities(problem: ConicProblem, x: np.ndarray) -> np.ndarray:
    """The least-norm ``dx`` with ``A (x + dx) = b`` on the equality rows."""
    from scipy.sparse.linalg import lsqr

    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    if not zero_rows:
        return np.zeros_like(x)
    rows = problem.A[:zero_rows]
    residual = problem.b[:zero_rows] - rows @ x
    return lsqr(rows, residual, atol=1e-15, btol=1e-15, iter_lim=10 * rows.shape[1])[0]


def _interior_point(compiled, x: np.ndarray, t: float) -> np.ndarray | None:
    """The point to hand the validator, or None when the forecast fails.

    The projection onto the equalities (a floating-point polish, not a proof) trades the
    solver's residual for a Gram shift ``dQ``; by Weyl's inequality ``lambda_min`` falls by at
    most ``||dQ||_2``, so the projected point is used when ``t - max ||dQ_b||_2`` still passes
    the forecast, else the point as solved when ``t`` does.  The validator re-checks all.
    """
    dx = _project_onto_equalities(compiled.problem, x)
    main = set(compiled.main_gram_blocks)
    shift = max((float(np.linalg.norm(smat(dx[b.columns], b.order), 2)) for b in compiled.blocks
                 if b.kind == "gram" and b.name in main), default=0.0)
    if _forecast(compiled, x + dx, t - shift):
        return x + dx
    return x if _forecast(compiled, x, t) else None


def _margin_priced(program, compiled, backend, settings, cap, retry_tolerances=()):
    """One solve with the margin priced into the objective (see ``margin_first``); margin or None."""
    problem = compiled.problem
    priced = with_gram_margin(problem, None, compiled.margin_flags(), margin_cap=cap, floor=MULTIPLIER_FLOOR)
    priced = replace(priced, q=np.concatenate([problem.q, [-PRICED_OBJECTIVE_LOSS / cap]]))
    settings = replace(settings, refine_directions=False)  # the projection below removes the residual
    out = backend.solve(priced, settings)
    spent = out.solve_time
    for tolerance in retry_tolerances:  # as for the plain solve: "almost optimal" is retried, never accepted
        if out.status is not SolverStatus.ALMOST_OPTIMAL:
            break
        out = backend.solve(priced, replace(settings, tolerance_gap_abs=tolerance, tolerance_gap_rel=tolerance,
                                            tolerance_feasibility=tolerance))
        spent += out.solve_time
    out = replace(out, solve_time=spent, extra={"interior": "margin-first (margin too small)"})
    if out.status is not SolverStatus.OPTIMAL or out.x is None:
        return out, None
    t = float(out.x[-1])
    x = _interior_point(compiled, out.x[:-1], t)
    if x is None:
        return out, None
    return replace(out, x=x, s=None, z=None, primal_objective=float(problem.q @ x),
                   extra={"interior": "margin-first", "margin_cap": cap}), t


def _interior_resolve(program, compiled, backend, settings, first, slack, max_slack):
    """Re-solve for a Gram margin large enough to absorb the solver's residual.

    The slack grows tenfold (up to ``max_slack``) while the margin ``t`` stays
    below ``16 * n_max * r`` (``n_max`` the largest main Gram order, ``r`` the
    largest equality residual of the candidate point), a cheap forecast of the
    validator's Löfberg test.
    """
    problem = compiled.problem
    optimum = float(problem.q @ first.x)
    has_objective = program.objective is not None and bool(np.any(problem.q))
    flags = compiled.margin_flags()
    extra = []
    while True:
        bound = optimum + slack * (1.0 + abs(optimum)) if has_objective else None
        second = backend.solve(with_gram_margin(problem, bound, flags, floor=MULTIPLIER_FLOOR), settings)
        if second.status is not SolverStatus.OPTIMAL:  # some multiplier must be singular: no floor
            extra.append(second)
            second = backend.solve(with_gram_margin(problem, bound, flags), settings)
        extra.append(second)
        if second.status is SolverStatus.OPTIMAL and second.x is not None:
            t = float(second.x[-1])
            x = _interior_point(compiled, second.x[:-1], t)
            if x is not None:
                total = sum(p.solve_time for p in extra) + first.solve_time
                iterations = sum(p.iterations for p in extra) + first.iterations
                chosen = replace(second, x=x, s=None, z=None, solve_time=total, iterations=iterations,
                                 extra={"interior_slack": slack})
                return chosen, t, extra
        if not has_objective or slack * 10 > max_slack * (1 + 1e-12):
            return first, None, extra
        slack *= 10




__all__ = [
    "SOSProgram", "SOSConstraint", "DecisionBlock", "SOSResult", "NoSolutionError", "CompiledProgram",
    "ConicProblem", "Cone", "ConeKind", "compile_program", "solve_program", "gram_basis", "svec", "smat",
    "gram_to_polynomial", "validation_result", "check_memory", "estimate_solver_memory",
]
