"""Facial reduction of Gram blocks: solve on a face of the PSD cone, validate as usual.

A Gram block ``Q`` over the basis ``m`` is restricted to the monomials ``K`` of ``m``: the
rows and columns of the other monomials are fixed to exactly ``0``, so

.. math::  m^T Q m = m_K^T Q_{KK} m_K, \\qquad Q \\succeq 0 \\iff Q_{KK} \\succeq 0 .

Any point of the restricted problem is therefore a point of the full one (same decision
vector, same identities): restricting to a face is always sound, only optimality can be lost.
The validator (:mod:`netbarrier.validate.verify`) recognises rows that are exactly zero and applies the
Löfberg margin test to ``Q_KK`` on ``m_K``, where a margin can exist.

:func:`restrict` builds the reduced conic problem (the dropped Gram entries are removed as
columns, with their PSD rows) and maps its points back to the full decision vector.  It also
*splits* a block: ``Q`` block diagonal on disjoint groups of monomials covering the basis, each
group its own PSD cone (``Q >= 0`` iff every diagonal block is), the entries between groups
exactly 0.  A split keeps every monomial, so no row of ``Q`` is forced to 0 and the validator
checks the residual against the full basis's span with the Löfberg margin of the whole ``Q``
(its smallest eigenvalue is the smallest of the blocks'): the whole interior ladder can run on a
split, where a face whose identities only the multipliers reach can give only a reference.
:func:`weak_monomials` chooses what to drop from a solved point: the monomials whose diagonal
entry is negligible against the largest one of the block (a PSD matrix with ``Q_ii = 0``
has row ``i`` equal to zero, so they span, to that accuracy, directions of the optimal face).
:func:`lift_face` carries a face found at one degree to a larger basis: a monomial is dropped
when it is a multiple of a dropped one of degree at least 2 (``Q_mm`` of a product is bounded
by the weak factor's, the pattern the ACC programs show).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .compile import CompiledProgram
from ..conic.problem import Cone, ConeKind, ConicProblem, svec_indices
from .program import DecisionBlock


@dataclass(frozen=True, eq=False)
class Restricted:
    """A compiled program restricted to a face (or split into diagonal blocks), and the map back to the full decision vector.

    Attributes
    ----------
    compiled : CompiledProgram
        The reduced program: its Gram blocks carry the kept monomials only (a split block is one
        Gram block per group, the first with the block's name, the others ``name#2``, ``name#3``, ...).
    columns : ndarray of int
        ``x_full[columns] = x_reduced``; every other decision is exactly ``0``.
    width : int
        Columns of the full program.
    kept : dict
        Block name to the indices (into the full basis) of the kept monomials, for the reduced blocks
        (a split block: every group's, sorted).
    full_orders : dict
        Block name to its full order, for the reduced blocks.
    rows : ndarray of int
        The full problem's rows that the reduced problem keeps, in the reduced problem's order.
    psd_row_of_column : ndarray of int
        For each full column, the full row of its PSD-cone entry (Gram entries), else ``-1``.
    groups : dict
        Block name to its diagonal blocks (a tuple of index arrays; one for a face).
    """

    compiled: CompiledProgram
    columns: np.ndarray
    width: int
    kept: dict
    full_orders: dict
    rows: np.ndarray
    psd_row_of_column: np.ndarray
    groups: dict = field(default_factory=dict)

    def expand(self, x: np.ndarray) -> np.ndarray:
        """The full decision vector of a reduced point ``x`` (extra trailing columns, such as a margin, dropped)."""
        full = np.zeros(self.width)
        full[self.columns] = np.asarray(x, dtype=float)[: self.columns.size]
        return full

    def reduce(self, x: np.ndarray) -> np.ndarray:
        """The reduced coordinates of a full decision vector ``x``."""
        return np.asarray(x, dtype=float)[self.columns]

    def orders(self) -> dict:
        """``{block: (largest order solved, full order)}`` for the reduced blocks (a face: the kept monomials)."""
        return {name: (max(int(g.size) for g in self.groups.get(name, (idx,))), self.full_orders[name])
                for name, idx in self.kept.items()}

    @property
    def complete(self) -> bool:
        """Whether every reduced block keeps every monomial (a split, no face): no Gram row is forced to 0, so
        the validator's span is the full basis's."""
        return all(idx.size == self.full_orders[name] for name, idx in self.kept.items())


def split_groups(value, order: int, name: str = "") -> tuple[np.ndarray, ...]:
    """The diagonal blocks of one entry ``value`` of :func:`restrict`'s ``kept``: an index array (a face: one
    group) or a tuple or list of index arrays (a split); checked to be non-empty, disjoint and inside
    ``0 .. order - 1`` (``name``, the block's, is for the error message)."""
    items = value if isinstance(value, (tuple, list)) and len(value) and np.ndim(value[0]) == 1 else (value,)
    groups = tuple(np.unique(np.asarray(g, dtype=np.int64)) for g in items)
    joined = np.concatenate(groups)
    if any(g.size == 0 for g in groups) or joined.min() < 0 or joined.max() >= order or \
            np.unique(joined).size != joined.size:
        raise ValueError(f"block {name!r}: kept monomials must be non-empty, disjoint subsets of 0..{order - 1}")
    return groups


def _svec_positions(group: np.ndarray) -> np.ndarray:
    """Positions, in the full block's svec, of the svec entries of its principal submatrix on ``group`` (sorted)."""
    rows, cols = svec_indices(group.size)
    i, j = group[rows], group[cols]
    return j * (j + 1) // 2 + i


def restrict(compiled: CompiledProgram, kept: dict) -> Restricted:
    """Restrict the Gram blocks of ``compiled`` named in ``kept`` to a face, or split them into diagonal blocks.

    ``kept`` maps a block name to the indices of the kept basis monomials (a face: the others' rows
    and columns are 0), or to a tuple of disjoint index arrays (a split: ``Q`` is block diagonal
    on them, the entries between groups are 0, and each group is its own PSD cone, since a block
    diagonal matrix is PSD iff its blocks are).  Either is a restriction: its points are points of
    the full problem.  Columns of dropped Gram entries and their PSD rows are removed; equality
    rows left with no column and a zero right-hand side are removed too (they hold identically).
    An equality row left with no column but a nonzero right-hand side is kept: the reduced
    problem is then infeasible, as the full one is on this face.
    """
    problem = compiled.problem
    width = problem.A.shape[1]
    zero_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.ZERO)
    nonneg_rows = sum(c.dim for c in problem.cones if c.kind is ConeKind.NONNEGATIVE)
    grams = [b for b in compiled.blocks if b.kind == "gram"]
    psd = [c for c in problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
    if len(grams) != len(psd):
        raise ValueError("the compiled program's Gram blocks and PSD cones do not match")
    psd_start, start = {}, zero_rows + nonneg_rows
    psd_row = np.full(width, -1, dtype=np.int64)
    for blk, cone in zip(grams, psd):
        psd_start[blk.name] = start
        psd_row[blk.start:blk.start + blk.size] = start + np.arange(cone.dim)
        start += cone.dim
    columns, psd_rows, cones, blocks, orders, groups = [], [], [], [], {}, {}
    main, new_main, at = set(compiled.main_gram_blocks), list(compiled.main_gram_blocks), 0
    for blk in compiled.blocks:
        if blk.kind != "gram" or blk.name not in kept:
            columns.append(np.arange(blk.start, blk.start + blk.size))
            if blk.kind == "gram":
                psd_rows.append(psd_start[blk.name] + np.arange(blk.size))
                cones.append(Cone(ConeKind.PSD_TRIANGLE, blk.order))
            blocks.append(DecisionBlock(blk.name, blk.kind, at, blk.size, blk.basis))
            at += blk.size
            continue
        parts = split_groups(kept[blk.name], blk.order, blk.name)
        groups[blk.name], orders[blk.name] = parts, np.sort(np.concatenate(parts))
        for k, g in enumerate(parts):
            pos = _svec_positions(g)
            columns.append(blk.start + pos)
            psd_rows.append(psd_start[blk.name] + pos)
            cones.append(Cone(ConeKind.PSD_TRIANGLE, int(g.size)))
            name = blk.name if k == 0 else f"{blk.name}#{k + 1}"
            blocks.append(DecisionBlock(name, "gram", at, pos.size, blk.basis[g]))
            at += pos.size
            if k and blk.name in main:
                new_main.append(name)
    columns = np.concatenate(columns) if columns else np.zeros(0, np.int64)
    A = sp.csr_matrix(problem.A)[:, columns]
    empty = np.diff(A.indptr) == 0
    eq_rows = np.nonzero(~(empty[:zero_rows] & (problem.b[:zero_rows] == 0)))[0]
    rows = np.concatenate([eq_rows, zero_rows + np.arange(nonneg_rows)] + psd_rows).astype(np.int64)
    new_cones = ([Cone(ConeKind.ZERO, int(eq_rows.size))] if eq_rows.size else []) + \
        ([Cone(ConeKind.NONNEGATIVE, nonneg_rows)] if nonneg_rows else []) + cones
    reduced = ConicProblem(A=sp.csc_matrix(A[rows]), b=problem.b[rows], q=problem.q[columns], cones=tuple(new_cones),
                           objective_offset=problem.objective_offset, objective_sign=problem.objective_sign)
    full = {b.name: b.order for b in grams if b.name in orders}
    return Restricted(CompiledProgram(reduced, tuple(blocks), tuple(new_main)), columns, width, orders,
                      full, rows, psd_row, groups)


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
