"""Facial reduction of Gram blocks: solve on a face of the PSD cone, validate as usual.

A Gram block ``Q`` over the basis ``m`` is restricted to the monomials ``K`` of ``m``: the
rows and columns of the other monomials are fixed to exactly ``0``, so

.. math::  m^T Q m = m_K^T Q_{KK} m_K, \\qquad Q \\succeq 0 \\iff Q_{KK} \\succeq 0 .

Any point of the restricted problem is therefore a point of the full one (same decision
vector, same identities): restricting to a face is always sound, only optimality can be lost.
The validator (:mod:`netbarrier.validate.verify`) recognises rows that are exactly zero and applies the
Löfberg margin test to ``Q_KK`` on ``m_K``, where a margin can exist.

:func:`restrict` builds the reduced conic problem (the dropped Gram entries are removed as
columns, with their PSD rows) and maps its points back to the full decision vector.
:func:`weak_monomials` chooses what to drop from a solved point: the monomials whose diagonal
entry is negligible against the largest one of the block (a PSD matrix with ``Q_ii = 0``
has row ``i`` equal to zero, so they span, to that accuracy, directions of the optimal face).
:func:`lift_face` carries a face found at one degree to a larger basis: a monomial is dropped
when it is a multiple of a dropped one of degree at least 2 (``Q_mm`` of a product is bounded
by the weak factor's, the pattern the ACC programs show).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .compile import CompiledProgram
from ..conic.problem import Cone, ConeKind, ConicProblem, svec_indices
from .program import DecisionBlock


@dataclass(frozen=True, eq=False)
class Restricted:
    """A compiled program restricted to a face, and the map back to the full decision vector.

    Attributes
    ----------
    compiled : CompiledProgram
        The reduced program: its Gram blocks carry the kept monomials only.
    columns : ndarray of int
        ``x_full[columns] = x_reduced``; every other decision is exactly ``0``.
    width : int
        Columns of the full program.
    kept : dict
        Block name to the indices (into the full basis) of the kept monomials, for the reduced blocks.
    full_orders : dict
        Block name to its full order, for the reduced blocks.
    rows : ndarray of int
        The full problem's rows that the reduced problem keeps, in order.
    psd_row_of_column : ndarray of int
        For each full column, the full row of its PSD-cone entry (Gram entries), else ``-1``.
    """

    compiled: CompiledProgram
    columns: np.ndarray
    width: int
    kept: dict
    full_orders: dict
    rows: np.ndarray
    psd_row_of_column: np.ndarray

    def expand(self, x: np.ndarray) -> np.ndarray:
        """The full decision vector of a reduced point ``x`` (extra trailing columns, such as a margin, dropped)."""
        full = np.zeros(self.width)
        full[self.columns] = np.asarray(x, dtype=float)[: self.columns.size]
        return full

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """The reduced coordinates of a full decision vector ``x``."""
        return np.asarray(x, dtype=float)[self.columns]

    def orders(self) -> dict:
        """``{block: (kept, full order)}`` for the reduced blocks."""
        return {name: (int(idx.size), self.full_orders[name]) for name, idx in self.kept.items()}


def restrict(compiled: CompiledProgram, kept: dict) -> Restricted:
    """Restrict the Gram blocks of ``compiled`` named in ``kept`` (name -> indices of kept basis monomials) to a face.

    Columns of dropped Gram entries and their PSD rows are removed; equality rows left with no
    column and a zero right-hand side are removed too (they hold identically).  An equality row
    left with no column but a nonzero right-hand side is kept: the reduced problem is then
    infeasible, as the full one is on this face.
    """
    problem = compiled.problem
    width = problem.A.shape[1]
    keep_col = np.ones(width, dtype=bool)
    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    nonneg_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.NONNEGATIVE)
    keep_row = np.ones(problem.A.shape[0], dtype=bool)
    grams = [b for b in compiled.blocks if b.kind == "gram"]
    psd = [c for c in problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
    if len(grams) != len(psd):
        raise ValueError("the compiled program's Gram blocks and PSD cones do not match")
    orders = {}
    start = zero_rows + nonneg_rows
    new_orders = []
    psd_row = np.full(width, -1, dtype=np.int64)
    for blk, cone in zip(grams, psd):
        psd_row[blk.start:blk.start + blk.size] = start + np.arange(cone.dim)
        idx = kept.get(blk.name)
        if idx is None:
            new_orders.append(cone.order)
        else:
            idx = np.unique(np.asarray(idx, dtype=np.int64))
            if idx.size == 0 or idx[0] < 0 or idx[-1] >= blk.order:
                raise ValueError(f"block {blk.name!r}: kept monomials must be a non-empty subset of 0..{blk.order - 1}")
            inside = np.zeros(blk.order, dtype=bool)
            inside[idx] = True
            rows, cols = svec_indices(blk.order)
            entry = inside[rows] & inside[cols]
            keep_col[blk.start:blk.start + blk.size] = entry
            keep_row[start:start + cone.dim] = entry
            new_orders.append(int(idx.size))
            orders[blk.name] = idx
        start += cone.dim
    columns = np.nonzero(keep_col)[0]
    A = sp.csr_matrix(problem.A)[:, columns]
    empty = np.diff(A.indptr) == 0
    trivially = np.zeros_like(keep_row)
    trivially[:zero_rows] = empty[:zero_rows] & (problem.b[:zero_rows] == 0)
    keep_row &= ~trivially
    rows = np.nonzero(keep_row)[0]
    new_zero = int(np.count_nonzero(keep_row[:zero_rows]))
    cones = []
    if new_zero:
        cones.append(Cone(ConeKind.ZERO, new_zero))
    if nonneg_rows:
        cones.append(Cone(ConeKind.NONNEGATIVE, nonneg_rows))
    cones += [Cone(ConeKind.PSD_TRIANGLE, n) for n in new_orders]
    reduced = ConicProblem(A=sp.csc_matrix(A[rows]), b=problem.b[rows], q=problem.q[columns], cones=tuple(cones),
                           objective_offset=problem.objective_offset, objective_sign=problem.objective_sign)
    before = np.concatenate([[0], np.cumsum(keep_col)])  # kept columns before each full column
    blocks = []
    for blk in compiled.blocks:
        size = int(before[blk.start + blk.size] - before[blk.start])
        basis = blk.basis if blk.name not in orders else blk.basis[orders[blk.name]]
        blocks.append(DecisionBlock(blk.name, blk.kind, int(before[blk.start]), size, basis))
    full = {b.name: b.order for b in grams if b.name in orders}
    return Restricted(CompiledProgram(reduced, tuple(blocks), compiled.main_gram_blocks), columns, width, orders,
                      full, rows, psd_row)


def weak_monomials(gram: np.ndarray, threshold: float) -> np.ndarray:
    """Indices of the monomials whose diagonal entry of ``gram`` is at most ``threshold`` times the largest one."""
    diagonal = np.diag(gram)
    top = float(diagonal.max(initial=0.0))
    return np.nonzero(diagonal <= threshold * top)[0] if top > 0 else np.zeros(0, np.int64)


def lift_face(weak: np.ndarray, basis: np.ndarray, min_degree: int = 2) -> np.ndarray:
    """Indices of ``basis`` rows that are multiples of a ``weak`` exponent row of degree ``>= min_degree``."""
    weak = np.asarray(weak, dtype=np.int64).reshape(-1, basis.shape[1])
    weak = weak[weak.sum(axis=1) >= min_degree]
    if not weak.shape[0]:
        return np.zeros(0, np.int64)
    divisible = np.all(basis[:, None, :] >= weak[None, :, :], axis=2).any(axis=1)
    return np.nonzero(divisible)[0]
