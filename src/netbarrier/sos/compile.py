"""Reduction of an :class:`SOSProgram` to a :class:`ConicProblem`, and its inverse.

=================================  ==============================================
program item                       rows of ``A x + s = b``
=================================  ==============================================
equality ``L d + c = 0`` (per      zero cone: ``A = L``, ``b = -c``
monomial; includes every SOS
identity)
nonnegative scalar ``d_k``         nonnegative cone: ``A = -e_k``, ``b = 0``
inequality ``L d + c >= 0``        nonnegative cone: ``A = -L``, ``b = c``
Gram block ``svec(Q)``             PSD-triangle cone: ``A = -I``, ``b = 0``
=================================  ==============================================

The inverse (:class:`CompiledProgram`) maps a solver's ``x`` back to decision
values and Gram matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..errors import SOSProgramError
from ..conic.problem import Cone, ConeKind, ConicProblem, smat, svec_indices
from .program import DecisionBlock, SOSProgram


def _pad(matrix, width):
    matrix = sp.csr_matrix(matrix)
    return sp.csr_matrix((matrix.data, matrix.indices, matrix.indptr), shape=(matrix.shape[0], width))


@dataclass(frozen=True, eq=False)
class CompiledProgram:
    """A conic problem plus what is needed to map its solution back.

    ``problem`` is the :class:`~netbarrier.conic.problem.ConicProblem`, ``blocks`` the program's
    decision blocks (their columns in ``x``) and ``main_gram_blocks`` the names of the main Gram
    block of each SOS constraint (the ones the interior re-solve gives a margin)."""

    problem: ConicProblem
    blocks: tuple[DecisionBlock, ...]
    main_gram_blocks: tuple[str, ...] = ()

    def margin_flags(self) -> list[bool]:
        """Per PSD cone (block order): is it the main Gram matrix of a certificate?"""
        main = set(self.main_gram_blocks)
        return [blk.name in main for blk in self.blocks if blk.kind == "gram"]

    @property
    def width(self) -> int:
        """The number of columns of the conic problem (the decision vector's length, plus any extra columns of a reduction)."""
        return self.problem.A.shape[1]

    def decisions(self, x: np.ndarray) -> np.ndarray:
        """The program's decision vector: the first :attr:`width` entries of the solver's ``x``."""
        return np.asarray(x, dtype=float)[: self.width]

    def gram(self, block: DecisionBlock, x: np.ndarray) -> np.ndarray:
        """The symmetric Gram matrix of the Gram decision ``block``, read from the solver's ``x`` (:func:`~netbarrier.conic.problem.smat`)."""
        if block.kind != "gram":
            raise SOSProgramError(f"decision block {block.name!r} is not a Gram block")
        return smat(np.asarray(x)[block.columns], block.order)

    def objective(self, x: np.ndarray) -> float:
        """The user's objective at the solver's ``x`` (sign and constant offset restored)."""
        p = self.problem
        return float(p.objective_sign * (p.q @ x) + p.objective_offset)


def compile_program(program: SOSProgram) -> CompiledProgram:
    """Assemble the sparse conic problem of ``program`` (see module doc)."""
    width = program.width
    if width == 0:
        raise SOSProgramError("the program has no decision variables")
    a_parts, b_parts, cones = [], [], []
    zero_rows = 0
    for eq in program.equalities:
        expr = eq.expression
        a_parts.append(_pad(expr.linear, width))
        b_parts.append(-expr.constant)
        zero_rows += expr.nterms
    if zero_rows:
        cones.append(Cone(ConeKind.ZERO, zero_rows))
    nonneg = [blk for blk in program.blocks if blk.kind == "nonnegative"]
    nonneg_rows = 0
    for blk in nonneg:
        a_parts.append(sp.csr_matrix((-np.ones(blk.size), (np.arange(blk.size), blk.start + np.arange(blk.size))),
                                     shape=(blk.size, width)))
        b_parts.append(np.zeros(blk.size))
        nonneg_rows += blk.size
    for ineq in program.inequalities:
        a_parts.append(-_pad(ineq.expression.linear, width))
        b_parts.append(ineq.expression.constant.copy())
        nonneg_rows += ineq.expression.nterms
    if nonneg_rows:
        cones.append(Cone(ConeKind.NONNEGATIVE, nonneg_rows))
    for blk in program.blocks:
        if blk.kind == "gram":
            a_parts.append(sp.csr_matrix((-np.ones(blk.size), (np.arange(blk.size), blk.start + np.arange(blk.size))),
                                         shape=(blk.size, width)))
            b_parts.append(np.zeros(blk.size))
            cones.append(Cone(ConeKind.PSD_TRIANGLE, blk.order))
    A = sp.vstack(a_parts, format="csc") if a_parts else sp.csc_matrix((0, width))
    b = np.concatenate(b_parts) if b_parts else np.zeros(0)
    q = np.zeros(width)
    offset = 0.0
    if program.objective is not None:
        obj = program.objective
        if obj.nterms:
            dense = np.asarray(_pad(obj.linear, width).todense()).reshape(-1)
            q = program.objective_sign * dense
            offset = float(obj.constant[0])
    problem = ConicProblem(A=A, b=b, q=q, cones=tuple(cones), objective_offset=offset,
                           objective_sign=program.objective_sign)
    main = tuple(con.blocks[0].name for con in program.sos_constraints)
    return CompiledProgram(problem, tuple(program.blocks), main)


def with_gram_margin(problem: ConicProblem, objective_bound: float | None, margin_blocks=None,
                     margin_cap: float = 1.0, floor: float = 0.0) -> ConicProblem:
    """Reduction for the *interior* re-solve: maximise a common Gram margin ``t``.

    ``problem`` is the compiled problem, ``objective_bound`` the bound on ``q^T x`` (None: no
    bound) and ``margin_cap`` the cap of ``t`` (default 1).  ``margin_blocks`` flags, per PSD cone in order, whether it gets the margin
    (default: all); a number instead of a flag is that cone's margin coefficient ``c_b``
    (``Q_b - c_b t I >= 0``).  The other Gram matrices get the fixed margin ``floor``
    (``Q - floor I >= 0``; a sequence: one floor per PSD cone); the validator shifts multiplier Gram matrices that are
    not PSD and absorbs the shift into the residual of the main one, so a small
    floor keeps that residual small.

    .. math::  \\max_{x,t}\\; t \\quad\\text{s.t.}\\quad Q_b(x) - t I \\succeq 0\\ \\forall b,\\quad
               q^T x \\le \\text{objective\\_bound},\\quad t \\le \\text{margin\\_cap}

    plus every original constraint.  The extra column ``t`` is the last one; its
    inverse is to drop it.  A certificate with ``lambda_min(Q_b) >= t > 0`` can
    absorb the solver's residual (see :mod:`netbarrier.validate.verify`).
    """
    n = problem.A.shape[1]
    A = sp.csr_matrix(problem.A)
    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    nonneg_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.NONNEGATIVE)
    psd_cones = [c for c in problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
    t_column = np.zeros((A.shape[0], 1))
    start = zero_rows + nonneg_rows
    flags = [True] * len(psd_cones) if margin_blocks is None else list(margin_blocks)
    b = problem.b.copy()
    floors = [floor] * len(psd_cones) if np.ndim(floor) == 0 else list(floor)
    for cone, flagged, cone_floor in zip(psd_cones, flags, floors):
        rows, cols = svec_indices(cone.order)
        diagonal = start + np.nonzero(rows == cols)[0]
        if flagged:
            t_column[diagonal, 0] = float(flagged)  # s = svec(Q) - c t * svec(I)  (c = 1 for a flag)
        elif cone_floor:
            b[diagonal] -= cone_floor  # s = svec(Q) - floor * svec(I)
        start += cone.dim
    body = sp.hstack([A, sp.csr_matrix(t_column)], format="csr")
    extra_a, extra_b = [], []
    if objective_bound is not None:
        extra_a.append(sp.csr_matrix(np.concatenate([problem.q, [0.0]])[None, :]))  # q x + s = bound
        extra_b.append(objective_bound)
    cap = np.zeros((1, n + 1))
    cap[0, n] = 1.0
    extra_a.append(sp.csr_matrix(cap))
    extra_b.append(margin_cap)
    zero_part = body[:zero_rows]
    nonneg_part = body[zero_rows:zero_rows + nonneg_rows]
    psd_part = body[zero_rows + nonneg_rows:]
    new_A = sp.vstack([zero_part, nonneg_part] + extra_a + [psd_part], format="csc")
    new_b = np.concatenate([b[:zero_rows], b[zero_rows:zero_rows + nonneg_rows], extra_b, b[zero_rows + nonneg_rows:]])
    cones = []
    if zero_rows:
        cones.append(Cone(ConeKind.ZERO, zero_rows))
    cones.append(Cone(ConeKind.NONNEGATIVE, nonneg_rows + len(extra_b)))
    cones.extend(psd_cones)
    q = np.zeros(n + 1)
    q[n] = -1.0
    return ConicProblem(A=new_A, b=new_b, q=q, cones=tuple(cones))
