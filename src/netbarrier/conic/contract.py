"""Solver-facing types: the status enum, settings and the raw solver output."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np


class SolverStatus(str, Enum):
    """Outcome of a conic solve, mapped from each solver's own status.

    Only ``OPTIMAL`` can lead to a verified certificate; ``ALMOST_OPTIMAL``
    ("inaccurate") never does.
    """

    OPTIMAL = "optimal"
    ALMOST_OPTIMAL = "almost-optimal"
    INFEASIBLE = "infeasible"
    ALMOST_INFEASIBLE = "almost-infeasible"  # an inaccurate infeasibility certificate: not "infeasible"
    UNBOUNDED = "unbounded"
    ALMOST_UNBOUNDED = "almost-unbounded"
    FAILURE = "failure"

    @property
    def has_solution(self) -> bool:
        """Whether the solver returned a point (optimal or almost optimal); only optimal can be verified."""
        return self in (SolverStatus.OPTIMAL, SolverStatus.ALMOST_OPTIMAL)


@dataclass(frozen=True)
class SolverSettings:
    """Settings shared by every backend (each adapter translates them).

    Attributes
    ----------
    tolerance_gap_abs : float
        Absolute duality-gap tolerance (default ``1e-9``).
    tolerance_gap_rel : float
        Relative duality-gap tolerance (default ``1e-9``).
    tolerance_feasibility : float
        Primal and dual feasibility tolerance (default ``1e-9``).
    max_iterations : int
        Iteration limit (default ``200``; SCS uses ``100 * max_iterations``).
    time_limit : float or None
        Wall-clock limit in seconds (default ``None``: no limit).
    verbose : bool
        Let the solver print its log (default ``False``).
    threads : int or None
        Threads for backends that take them (default ``1``: local problems run one per
        process, and Clarabel's two-thread factorisation was slower on the 2-core
        reference machine; ``None``: the solver's own default).
    refine_directions : bool
        Iterative refinement of the interior-point search directions, for backends that have it
        (default True).  The margin-priced solve turns it off: it roughly halves Clarabel's time
        per iteration, and the least-norm projection onto the equalities then removes the larger
        residual it leaves (the validator checks the result either way).
    """

    tolerance_gap_abs: float = 1e-9
    tolerance_gap_rel: float = 1e-9
    tolerance_feasibility: float = 1e-9
    max_iterations: int = 200
    time_limit: float | None = None
    verbose: bool = False
    threads: int | None = 1
    refine_directions: bool = True


@dataclass(frozen=True, eq=False)
class SolverOutput:
    """What a backend returns: status, primal ``x``/``s``, dual ``z`` and figures.

    Attributes
    ----------
    solver : str
        The backend's name.
    status : SolverStatus
        The mapped status.
    raw_status : str
        The solver's own status string.
    x, s, z : ndarray or None
        Primal point, primal slack (``s = b - A x``) and dual, in the neutral problem's layout.
    primal_objective, dual_objective : float
        As reported (NaN when unknown).
    iterations : int
        Iterations used.
    solve_time : float
        Seconds in the solver.
    extra : dict
        Backend- and strategy-specific details (the interior-point path, for one).
    """

    solver: str
    status: SolverStatus
    raw_status: str
    x: np.ndarray | None = None
    s: np.ndarray | None = None
    z: np.ndarray | None = None
    primal_objective: float = float("nan")
    dual_objective: float = float("nan")
    iterations: int = 0
    solve_time: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready summary: solver, status, raw status, objectives, iterations and solve time (no vectors)."""
        return {
            "solver": self.solver,
            "status": self.status.value,
            "raw_status": self.raw_status,
            "primal_objective": self.primal_objective,
            "dual_objective": self.dual_objective,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time,
        }
