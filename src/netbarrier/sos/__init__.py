"""SOS programming: programs over named indeterminates compiled to conic problems."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..solvers import SolverSettings, SolverStatus, resolve
from .basis import gram_basis
from .compile import CompiledProgram, compile_program, with_gram_margin
from .conic import Cone, ConeKind, ConicProblem, smat, svec
from .program import DecisionBlock, SOSConstraint, SOSProgram
from .result import NoSolutionError, SOSResult, gram_to_polynomial


def solve_program(program: SOSProgram, solver=None, settings: SolverSettings | None = None,
                  interior: bool = True, interior_slack: float = 1e-7, max_interior_slack: float = 1e-3,
                  retry_tolerances=(1e-8, 1e-7), build_started: float | None = None) -> SOSResult:
    """Compile ``program``, solve it and wrap the answer.

    Parameters
    ----------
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
    retry_tolerances : sequence of float
        When the solver stops "almost optimal", re-solve with these (looser) tolerances in
        turn (default ``(1e-8, 1e-7)``).  An "optimal" answer at a looser tolerance is
        still only a candidate: the validator decides whether it is a certificate.
    build_started : float, optional
        ``time.perf_counter()`` at which building the program began, so that
        ``build_time`` covers everything before the solver starts.
    """
    start = time.perf_counter() if build_started is None else build_started
    backend = resolve(solver)
    settings = settings or SolverSettings()
    compiled = compile_program(program)
    build_time = time.perf_counter() - start
    output = backend.solve(compiled.problem, settings)
    phases = [output]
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
    return SOSResult(program, compiled, output, build_time, tuple(phases), margin)


MULTIPLIER_FLOOR = 1e-8  # fixed eigenvalue floor of multiplier Gram matrices in the interior re-solve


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
    n_max = max((b.order for b in compiled.blocks if b.name in set(compiled.main_gram_blocks)), default=1)
    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    extra = []
    while True:
        bound = optimum + slack * (1.0 + abs(optimum)) if has_objective else None
        second = backend.solve(with_gram_margin(problem, bound, flags, floor=MULTIPLIER_FLOOR), settings)
        if second.status is not SolverStatus.OPTIMAL:  # some multiplier must be singular: no floor
            extra.append(second)
            second = backend.solve(with_gram_margin(problem, bound, flags), settings)
        extra.append(second)
        if second.status is SolverStatus.OPTIMAL and second.x is not None:
            x, t = second.x[:-1], float(second.x[-1])
            residual = float(np.abs(problem.b[:zero_rows] - problem.A[:zero_rows] @ x).max(initial=0.0))
            if t > 16.0 * n_max * residual:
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
    "gram_to_polynomial",
]
