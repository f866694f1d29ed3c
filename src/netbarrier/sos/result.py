"""Solutions of SOS programs, mapped back to decisions, polynomials and Gram matrices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NetbarrierError, SOSProgramError
from ..math.parametric import ParametricPolynomial
from ..math.polynomial import Polynomial
from ..conic.contract import SolverOutput, SolverStatus
from .compile import CompiledProgram
from .program import DecisionBlock, SOSConstraint, SOSProgram


class NoSolutionError(NetbarrierError, RuntimeError):
    """Numbers were requested from a solve that produced none."""


def gram_to_polynomial(gram: np.ndarray, basis: np.ndarray, space) -> Polynomial:
    """``m(z)^T Q m(z)`` rebuilt with numeric polynomial algebra (no compiled data).

    ``gram`` is the symmetric matrix ``Q``, ``basis`` the exponent rows of ``m`` and ``space`` the
    polynomial's variables."""
    k = basis.shape[0]
    i, j = np.divmod(np.arange(k * k), k)
    return Polynomial(tuple(space), basis[i] + basis[j], np.asarray(gram, dtype=float).reshape(-1))


@dataclass(frozen=True, eq=False)
class SOSResult:
    """A solved (or failed) SOS program.

    Numbers are only handed out when the solver returned a point
    (``optimal`` or ``almost-optimal``); otherwise accessors raise
    :class:`NoSolutionError`.  Whether the point is a *certificate* is decided
    by :func:`netbarrier.validate.verify.verify_certificate`, not here.

    Attributes
    ----------
    program : SOSProgram
        The program solved.
    compiled : CompiledProgram
        Its conic form (the column map back to the decisions).
    output : SolverOutput
        The final solve's output.
    build_time : float
        Seconds to build and compile the program.
    phases : tuple of SolverOutput
        Every solve of the strategy (optimal, then interior, ...), in order.
    gram_margin : float or None
        The common Gram margin the interior solve reached, if it ran.
    """

    program: SOSProgram
    compiled: CompiledProgram
    output: SolverOutput
    build_time: float
    phases: tuple[SolverOutput, ...] = ()
    gram_margin: float | None = None
    outcome: object = None  # the interior-point strategy's InteriorOutcome (netbarrier.sos.interior), if it ran

    @property
    def status(self) -> SolverStatus:
        """The final solve's :class:`~netbarrier.solvers.SolverStatus`."""
        return self.output.status

    @property
    def solve_time(self) -> float:
        """Seconds in the solver (the final output's)."""
        return self.output.solve_time

    def _x(self) -> np.ndarray:
        if not self.status.has_solution or self.output.x is None:
            raise NoSolutionError(
                f"the solver returned status {self.status.value!r} ({self.output.raw_status}); there are no values"
            )
        return self.output.x

    @property
    def decisions(self) -> np.ndarray:
        """The decision vector (NoSolutionError without a point)."""
        return self.compiled.decisions(self._x())

    @property
    def objective(self) -> float:
        """The user's objective at the point (NoSolutionError without a point)."""
        return self.compiled.objective(self._x())

    def polynomial(self, expr) -> Polynomial:
        """The numeric polynomial of ``expr`` (a parametric polynomial of this program) at the decisions; a numeric ``expr`` is returned as is."""
        if isinstance(expr, Polynomial):
            return expr
        if not isinstance(expr, ParametricPolynomial):
            raise SOSProgramError(f"expected a parametric polynomial of this program, got {type(expr).__name__}")
        return expr.with_decisions(self.decisions)

    def value(self, expr) -> float:
        """The number of the scalar ``expr`` (degree 0) at the decisions."""
        poly = self.polynomial(expr)
        if not poly.is_constant():
            raise SOSProgramError("value() needs a scalar expression; use polynomial() for a polynomial")
        return poly.constant_term()

    def gram(self, block: DecisionBlock) -> np.ndarray:
        """The Gram matrix of the Gram decision ``block`` at the point."""
        return self.compiled.gram(block, self._x())

    def gram_polynomials(self, constraint: SOSConstraint) -> list[Polynomial]:
        """``m_b^T Q_b m_b`` for each block of the constraint, in scaled coordinates."""
        return [gram_to_polynomial(self.gram(b), b.basis, self.program.variables) for b in constraint.blocks]

    def multipliers(self, constraint: SOSConstraint) -> list[tuple[Polynomial, Polynomial]]:
        """``(g_k, s_k)`` pairs of the Putinar certificate in the original coordinates.

        With them, ``p = sigma_0 + sum_k s_k g_k`` where ``g_k`` are the set's
        inequalities as rescaled (``g~_k(t(z))``).  ``constraint`` is one of the program's
        :class:`~netbarrier.sos.program.SOSConstraint`.
        """
        pairs = list(zip(constraint.weights, self.gram_polynomials(constraint)))
        if constraint.rescaling is None:
            return pairs
        back = constraint.rescaling.backward(self.program.variables)
        return [(g.compose(back), s.compose(back)) for g, s in pairs]

    def to_dict(self) -> dict:
        """JSON-ready summary: status, timings, the solver's and each phase's output, the Gram margin, the problem's size and (with a point) the objective."""
        out = {"status": self.status.value, "build_time_s": self.build_time, "solve_time_s": self.solve_time,
               "solver": self.output.to_dict(), "phases": [p.to_dict() for p in self.phases],
               "gram_margin": self.gram_margin, "problem": self.compiled.problem.describe()}
        if self.outcome is not None:
            out["strategy"] = self.outcome.to_dict()
        if self.status.has_solution and self.output.x is not None:
            out["objective"] = self.objective
        return out
