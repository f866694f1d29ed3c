"""Solver-neutral conic problems (the only thing a solver adapter ever sees).

.. math::  \\min_x\\; q^T x \\quad \\text{s.t.}\\quad A x + s = b,\\; s \\in K

with ``K`` a product of cones in the order listed: zero cones, nonnegative
cones and PSD-triangle cones.  A PSD-triangle cone of order ``n`` holds the
upper triangle of a symmetric matrix column by column, off-diagonal entries
multiplied by ``sqrt(2)`` (Clarabel's convention); :func:`svec` and
:func:`smat` convert.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import scipy.sparse as sp

SQRT2 = np.sqrt(2.0)


class ConeKind(str, Enum):
    """The cone kinds of ``K``, in the order they appear: zero (equalities), nonnegative, PSD triangle."""

    ZERO = "zero"
    NONNEGATIVE = "nonnegative"
    PSD_TRIANGLE = "psd-triangle"


@dataclass(frozen=True)
class Cone:
    """One cone of ``K``: ``dim`` is the number of rows it spans, ``order`` the matrix order (PSD only).

    ``kind`` is its :class:`ConeKind`; for the zero and nonnegative cones ``order`` is the number
    of rows."""

    kind: ConeKind
    order: int

    @property
    def dim(self) -> int:
        """The rows the cone spans: ``order (order + 1) / 2`` for a PSD triangle, ``order`` otherwise."""
        return self.order * (self.order + 1) // 2 if self.kind is ConeKind.PSD_TRIANGLE else self.order


def triangle_size(order: int) -> int:
    """``order (order + 1) / 2``: the entries of the upper triangle of an ``order x order`` matrix."""
    return order * (order + 1) // 2


def svec_indices(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each svec entry of an ``order x order`` matrix (upper triangle, column-major)."""
    cols = np.repeat(np.arange(order), np.arange(1, order + 1))
    rows = np.concatenate([np.arange(j + 1) for j in range(order)]) if order else np.zeros(0, np.int64)
    return rows, cols


def svec(matrix: np.ndarray) -> np.ndarray:
    """The scaled upper triangle of the symmetric ``matrix``, column by column, off-diagonal entries times ``sqrt(2)`` (inner products are kept)."""
    rows, cols = svec_indices(matrix.shape[0])
    scale = np.where(rows == cols, 1.0, SQRT2)
    return matrix[rows, cols] * scale


def smat(vector: np.ndarray, order: int) -> np.ndarray:
    """The symmetric ``order x order`` matrix of an svec ``vector`` (the inverse of :func:`svec`)."""
    rows, cols = svec_indices(order)
    values = np.asarray(vector, dtype=float) / np.where(rows == cols, 1.0, SQRT2)
    out = np.zeros((order, order))
    out[rows, cols] = values
    out[cols, rows] = values
    return out


@dataclass(frozen=True, eq=False)
class ConicProblem:
    """``min q^T x  s.t.  A x + s = b, s in cones`` (see module doc).

    Attributes
    ----------
    A : scipy.sparse.csc_matrix, shape (rows, variables)
    b : ndarray, shape (rows,)
    q : ndarray, shape (variables,)
    cones : tuple of Cone, in row order
    objective_offset : float
        Constant added to ``q^T x`` to give the user's objective.
    objective_sign : float
        ``+1`` for a minimisation, ``-1`` when the user maximised (``q`` negated).
    """

    A: sp.csc_matrix
    b: np.ndarray
    q: np.ndarray
    cones: tuple[Cone, ...]
    objective_offset: float = 0.0
    objective_sign: float = 1.0

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, variables)`` of ``A``."""
        return self.A.shape

    def cone_slices(self):
        """Yield ``(cone, slice of rows)`` for every cone, in order."""
        start = 0
        for cone in self.cones:
            yield cone, slice(start, start + cone.dim)
            start += cone.dim

    def describe(self) -> dict:
        """A JSON-ready size summary: variables, rows, nonzeros, cones per kind and the largest PSD order."""
        counts: dict[str, int] = {}
        for cone in self.cones:
            counts[cone.kind.value] = counts.get(cone.kind.value, 0) + 1
        psd = [c.order for c in self.cones if c.kind is ConeKind.PSD_TRIANGLE]
        return {
            "variables": self.A.shape[1],
            "rows": self.A.shape[0],
            "nonzeros": int(self.A.nnz),
            "cones": counts,
            "largest_psd_order": max(psd, default=0),
        }
