"""A backend with canned answers, for tests of everything around the solver."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..conic.problem import ConicProblem
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus

NAME = "fake"


@dataclass
class FakeSolver:
    """Returns ``answer(problem)`` (or the fixed ``x`` with ``status``) and records each problem.

    Parameters
    ----------
    x : array or None
        Primal vector to return (``s = b - A x`` is computed from it).
    status : SolverStatus
        Status to report (default optimal).
    answer : callable, optional
        ``problem -> x`` computed per call; overrides ``x``.
    calls : list
        Every problem passed to :meth:`solve`, in order (filled by the solver).
    """

    x: np.ndarray | None = None
    status: SolverStatus = SolverStatus.OPTIMAL
    answer: Callable[[ConicProblem], np.ndarray] | None = None
    calls: list = field(default_factory=list)

    def solve(self, problem: ConicProblem, settings: SolverSettings) -> SolverOutput:
        """Record ``problem`` and return the configured ``x`` (or ``answer(problem)``) with ``status``; ``settings`` are ignored."""
        self.calls.append(problem)
        x = self.answer(problem) if self.answer is not None else self.x
        x = None if x is None else np.asarray(x, dtype=float)
        s = None if x is None else problem.b - problem.A @ x
        objective = float(problem.q @ x) if x is not None else float("nan")
        return SolverOutput(
            solver=NAME, status=self.status, raw_status=f"fake:{self.status.value}", x=x, s=s,
            primal_objective=objective, dual_objective=objective,
        )
