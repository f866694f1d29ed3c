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
                  interior: bool = True, interior_slack: float = 1e-7,
                  build_started: float | None = None) -> SOSResult:
    """Compile ``program``, solve it and wrap the answer.

    Parameters
    ----------
    solver : str or backend object, optional
        ``"clarabel"`` (default), ``"scs"``, ``"sdpa"``, ``"mosek"`` or an object with ``solve``.
    settings : SolverSettings, optional
        Tolerances and limits (defaults documented on :class:`SolverSettings`).
    interior : bool
        After an optimal solve, re-solve for the largest common Gram margin with the
        objective held within ``interior_slack`` of its optimum (default True).  An
        optimum sits on the boundary of the PSD cone, where no floating-point
        certificate can be validated; the re-solve returns a strictly interior
        point whose objective is at most ``interior_slack * (1 + |f*|)`` worse.
    interior_slack : float
        Relative objective slack for the interior re-solve (default ``1e-7``).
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
    phases = (output,)
    margin = None
    if interior and output.status is SolverStatus.OPTIMAL and output.x is not None:
        problem = compiled.problem
        bound = None
        if program.objective is not None and np.any(problem.q):
            optimum = float(problem.q @ output.x)
            bound = optimum + interior_slack * (1.0 + abs(optimum))
        second = backend.solve(with_gram_margin(problem, bound), settings)
        phases = (output, second)
        if second.status is SolverStatus.OPTIMAL and second.x is not None and second.x[-1] > 0:
            margin = float(second.x[-1])
            output = replace(second, x=second.x[:-1], s=None, z=None,
                             solve_time=output.solve_time + second.solve_time,
                             iterations=output.iterations + second.iterations)
    return SOSResult(program, compiled, output, build_time, phases, margin)


__all__ = [
    "SOSProgram", "SOSConstraint", "DecisionBlock", "SOSResult", "NoSolutionError", "CompiledProgram",
    "ConicProblem", "Cone", "ConeKind", "compile_program", "solve_program", "gram_basis", "svec", "smat",
    "gram_to_polynomial",
]
