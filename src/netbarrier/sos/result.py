"""Solutions of SOS programs, mapped back to decisions, polynomials and Gram matrices."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NetbarrierError, SOSProgramError
from ..poly.parametric import ParametricPolynomial
from ..poly.polynomial import Polynomial
from ..solvers.base import SolverOutput, SolverStatus
from .compile import CompiledProgram
from .program import DecisionBlock, SOSConstraint, SOSProgram


class NoSolutionError(NetbarrierError, RuntimeError):
    """Numbers were requested from a solve that produced none."""


def gram_to_polynomial(gram: np.ndarray, basis: np.ndarray, space) -> Polynomial:
    """``m(z)^T Q m(z)`` rebuilt with numeric polynomial algebra (no compiled data)."""
    k = basis.shape[0]
    i, j = np.divmod(np.arange(k * k), k)
    return Polynomial(tuple(space), basis[i] + basis[j], np.asarray(gram, dtype=float).reshape(-1))


@dataclass(frozen=True, eq=False)
class SOSResult:
    """A solved (or failed) SOS program.

    Numbers are only handed out when the solver returned a point
    (``optimal`` or ``almost-optimal``); otherwise accessors raise
    :class:`NoSolutionError`.  Whether the point is a *certificate* is decided
    by :func:`netbarrier.verify.verify_certificate`, not here.
    """

    program: SOSProgram
    compiled: CompiledProgram
    output: SolverOutput
    build_time: float
    phases: tuple[SolverOutput, ...] = ()
    gram_margin: float | None = None

    @property
    def status(self) -> SolverStatus:
        return self.output.status

    @property
    def solve_time(self) -> float:
        return self.output.solve_time

    def _x(self) -> np.ndarray:
        if not self.status.has_solution or self.output.x is None:
            raise NoSolutionError(
                f"the solver returned status {self.status.value!r} ({self.output.raw_status}); there are no values"
            )
        return self.output.x

    @property
    def decisions(self) -> np.ndarray:
        return self.compiled.decisions(self._x())

    @property
    def objective(self) -> float:
        return self.compiled.objective(self._x())

    def polynomial(self, expr) -> Polynomial:
        if isinstance(expr, Polynomial):
            return expr
        if not isinstance(expr, ParametricPolynomial):
            raise SOSProgramError(f"expected a parametric polynomial of this program, got {type(expr).__name__}")
        return expr.with_decisions(self.decisions)

    def value(self, expr) -> float:
        poly = self.polynomial(expr)
        if not poly.is_constant():
            raise SOSProgramError("value() needs a scalar expression; use polynomial() for a polynomial")
        return poly.constant_term()

    def gram(self, block: DecisionBlock) -> np.ndarray:
        return self.compiled.gram(block, self._x())

    def gram_polynomials(self, constraint: SOSConstraint) -> list[Polynomial]:
        """``m_b^T Q_b m_b`` for each block of the constraint, in scaled coordinates."""
        return [gram_to_polynomial(self.gram(b), b.basis, self.program.variables) for b in constraint.blocks]

    def multipliers(self, constraint: SOSConstraint) -> list[tuple[Polynomial, Polynomial]]:
        """``(g_k, s_k)`` pairs of the Putinar certificate in the original coordinates.

        With them, ``p = sigma_0 + sum_k s_k g_k`` where ``g_k`` are the set's
        inequalities as rescaled (``g~_k(t(z))``).
        """
        pairs = list(zip(constraint.weights, self.gram_polynomials(constraint)))
        if constraint.rescaling is None:
            return pairs
        back = constraint.rescaling.backward(self.program.variables)
        return [(g.compose(back), s.compose(back)) for g, s in pairs]

    def to_dict(self) -> dict:
        out = {"status": self.status.value, "build_time_s": self.build_time, "solve_time_s": self.solve_time,
               "solver": self.output.to_dict(), "phases": [p.to_dict() for p in self.phases],
               "gram_margin": self.gram_margin, "problem": self.compiled.problem.describe()}
        if self.status.has_solution and self.output.x is not None:
            out["objective"] = self.objective
        return out
