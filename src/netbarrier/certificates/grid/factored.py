"""Factored transitions of the grid (SPEC 2.5.1): :class:`Marginals`, :func:`marginals`, :func:`factored_upper`.

The coordinates of ``z+`` are independent given ``z`` (:mod:`.model`), so the kernel from any point of
a cell is a product of per-coordinate slab distributions.  Per cell and coordinate ``d`` the marginal
lies in an interval set over ``L_d + 2`` targets: the window slabs (the bounds
:func:`.abstraction._coordinate_rows` computes for the joint rows), the in-domain tail outside the
window (``[0, outside mass]``, value 1) and the exit outside ``X`` along ``d`` (``[1 - in_hi, 1 - in_lo]``,
value 1 strict, 0 assumed).  A target tuple's value is that of its outermost coordinate not in a
window slab (tail: 1; exit: the exit's value, exactly what leaving ``X`` gives), else the cell's: an
upper bound of the true value.  The nested maximisation

.. math::  \\max_{q_1 \\in Q_1} \\sum_{j_1} q_1(j_1) \\max_{q_2 \\in Q_2} \\sum_{j_2} q_2(j_2) \\cdots V(j)

bounds every product kernel from above (the outer weights are non-negative); each level is the
one-dimensional robust step, its LP dual at the exact greedy's pivot (sound for any pivot), padded
as :func:`.value.bellman_upper` and capped at 1, so the padded inner values only raise the outer
ones (the step is monotone in the values).  Only ``sum_d (L_d + 2)`` intervals are stored per cell,
against ``prod_d L_d`` joint entries; the step costs ``O(prod_d L_d)`` per cell (:func:`.kernel.factored_rows`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernel
from .probability import round_down, round_up

__all__ = ["Marginals", "marginals", "factored_upper", "strides"]

@dataclass(frozen=True, eq=False)
class Marginals:
    """The marginal interval vectors of every row (SPEC 2.5.1).

    Attributes
    ----------
    shape : tuple of int
        Slabs per coordinate of the partition.
    first, length : ndarray of int64
        Shape ``(dims, R)``: each row's first window slab and its window's length per coordinate.
    lower, width : ndarray
        Shape ``(dims, R, L)``: the window slabs' lower probability bounds and widths (``upper - lower``,
        rounded up); entries past ``length`` are 0.
    tail : ndarray
        Shape ``(dims, R)``: the upper bound of the in-domain mass outside the window (its lower bound is 0).
    exit_lo, exit_width : ndarray
        Shape ``(dims, R)``: the mass leaving the domain along the coordinate, lower bound and width.
    strict : bool
        Whether an exit is a failure (value 1) or a stop (value 0).
    """

    shape: tuple
    first: np.ndarray
    length: np.ndarray
    lower: np.ndarray
    width: np.ndarray
    tail: np.ndarray
    exit_lo: np.ndarray
    exit_width: np.ndarray
    strict: bool

    @property
    def rows(self) -> int:
        """The number of rows."""
        return self.first.shape[1]

    @property
    def entries(self) -> int:
        """The number of stored intervals (``sum_d (L_d + 2)`` per row)."""
        return int(self.length.sum()) + 2 * self.first.size

    @property
    def nbytes(self) -> int:
        """The bytes of the stored arrays."""
        return sum(a.nbytes for a in (self.first, self.length, self.lower, self.width, self.tail, self.exit_lo,
                                      self.exit_width))

    @property
    def product_entries(self) -> int:
        """``sum`` over the rows of ``prod_d L_d``: the values one nested step reads."""
        return int(np.prod(self.length, axis=0, dtype=np.float64).sum())

    def upper(self, d: int, r: int) -> np.ndarray:
        """The upper bounds of row ``r``'s window slabs along coordinate ``d`` (``lower + width``)."""
        L = int(self.length[d, r])
        return self.lower[d, r, :L] + self.width[d, r, :L]


def marginals(shape, pieces, strict: bool) -> Marginals:
    """The marginals of a partition of ``shape`` from ``pieces``: per chunk of rows, per coordinate, the tuple
    ``(slab, valid, p_lo, p_hi, outside, (in_lo, in_hi))`` that :func:`.abstraction._coordinate_rows` computes
    for the joint rows (the same windows and bounds); ``strict`` makes an exit a failure."""
    dims = len(shape)
    R = sum(p[0][0].shape[0] for p in pieces)
    longest = max((p[d][0].shape[1] for p in pieces for d in range(dims)), default=1)
    first = np.zeros((dims, R), np.int64)
    length = np.zeros((dims, R), np.int64)
    lower = np.zeros((dims, R, longest))
    width = np.zeros((dims, R, longest))
    tail, exit_lo, exit_width = np.zeros((dims, R)), np.zeros((dims, R)), np.zeros((dims, R))
    at = 0
    for piece in pieces:
        n = piece[0][0].shape[0]
        for d, (slab, valid, p_lo, p_hi, outside, (in_lo, in_hi)) in enumerate(piece):
            L = slab.shape[1]
            first[d, at:at + n] = slab[:, 0]
            length[d, at:at + n] = valid.sum(axis=1)
            p_lo, p_hi = np.maximum(p_lo, 0.0), np.minimum(p_hi, 1.0)
            lower[d, at:at + n, :L] = np.where(valid, p_lo, 0.0)
            width[d, at:at + n, :L] = np.where(valid, np.maximum(round_up(p_hi - p_lo), 0.0), 0.0)
            tail[d, at:at + n] = np.minimum(outside, 1.0)
            e_lo = np.maximum(round_down(1.0 - in_hi), 0.0)
            e_hi = np.minimum(round_up(1.0 - in_lo), 1.0)
            exit_lo[d, at:at + n] = e_lo
            exit_width[d, at:at + n] = np.maximum(round_up(e_hi - e_lo), 0.0)
        at += n
    return Marginals(tuple(shape), first, length, lower, width, tail, exit_lo, exit_width, bool(strict))


def strides(shape) -> np.ndarray:
    """The C-order strides (in cells) of a partition of ``shape``."""
    out = np.ones(len(shape), np.int64)
    for d in range(len(shape) - 2, -1, -1):
        out[d] = out[d + 1] * shape[d + 1]
    return out


def factored_upper(m: Marginals, values: np.ndarray, pad: bool = True) -> np.ndarray:
    """The nested robust step of every row of ``m`` at the next step's ``values`` (every state): an upper
    bound of the product kernels' expectation (padded; ``pad=False`` for comparisons with exact values)."""
    if m.rows == 0:
        return np.zeros(0)
    return kernel.factored_rows(strides(m.shape), m.first, m.length, m.lower, m.width, m.tail, m.exit_lo,
                                m.exit_width, 1.0 if m.strict else 0.0, values, pad)
