"""A time-varying lookup law on a grid (SPEC 6.5): :class:`TableLaw` and :class:`TableController`.

The law sees what the controller sees: the estimate ``x̂`` (for a fully observed subsystem the
state itself).  At step ``k`` it finds the cell of ``x̂`` in a rectilinear partition of ``X``
(``edges[d]``, sorted cut points per state coordinate) and applies ``inputs[k, cell]``.  A cell is
the half-open box ``[e_i, e_{i+1})`` except the last slab of each coordinate, which is closed
(``x̂ = max X`` belongs to it); the grid certificate computes each row over the *closed* cell, so
whichever of two touching cells a point on a shared face is given, its row holds the true kernel.
An ``x̂`` outside ``X`` is in no cell: the certificate counts that step as a failure (strict mode) or
a stop (assumed mode) and never uses an input there, so the law applies its declared ``outside``
input (by default the centre of ``U``) without any claim about what follows.  Nothing is clipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .systems import Controller

__all__ = ["TableLaw", "TableController", "cell_of"]


def cell_of(edges, points) -> np.ndarray:
    """The flat (C order) cell index of each point of ``points`` (a list of coordinate arrays, one per
    entry of ``edges``, all of one shape) in the partition ``edges``, or ``-1`` outside it."""
    shape = tuple(len(e) - 1 for e in edges)
    flat = np.zeros(np.shape(points[0]), np.int64)
    outside = np.zeros(np.shape(points[0]), bool)
    for d, (e, p) in enumerate(zip(edges, points)):
        e = np.asarray(e, float)
        p = np.asarray(p, float)
        slab = np.searchsorted(e, p, side="right") - 1
        slab = np.where(p == e[-1], e.size - 2, slab)  # the last slab is closed
        outside |= ~((p >= e[0]) & (p <= e[-1]))       # NaN is outside too
        flat = flat * shape[d] + np.clip(slab, 0, shape[d] - 1)
    return np.where(outside, -1, flat)


@dataclass(frozen=True, eq=False)
class TableLaw:
    """``u(k) = inputs[k, cell(x̂(k))]``: a time-varying lookup law on a rectilinear partition.

    Attributes
    ----------
    edges : tuple of ndarray
        The cut points per observed coordinate (the states, in order), each sorted, first and last
        the ends of ``X``.
    inputs : ndarray
        Shape ``(T, cells, m)``: the input of every step and cell (cells in C order of ``edges``).
    outside : ndarray
        Shape ``(m,)``: the input applied where ``x̂`` lies outside the partition (never certified upon).
    """

    edges: tuple
    inputs: np.ndarray
    outside: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def shape(self) -> tuple:
        """The number of slabs per observed coordinate."""
        return tuple(len(e) - 1 for e in self.edges)

    @property
    def horizon(self) -> int:
        """The number of steps ``T`` the table covers."""
        return int(self.inputs.shape[0])

    @property
    def cells(self) -> int:
        """The number of cells of the partition."""
        return int(np.prod(self.shape))

    def lookup(self, k: int, estimates) -> list:
        """The inputs at step ``k`` (one array per input, of the shape of the estimate arrays) for the
        estimate coordinate arrays ``estimates``; steps at or after ``T`` repeat the last step's table."""
        cells = cell_of(self.edges, estimates)
        step = self.inputs[min(int(k), self.horizon - 1)]
        out = []
        for j in range(self.inputs.shape[2]):
            u = step[np.maximum(cells, 0), j]
            out.append(np.where(cells < 0, self.outside[j], u))
        return out


@dataclass(frozen=True, eq=False)
class TableController(Controller):
    """A :class:`~netbarrier.models.systems.Controller` whose input comes from a :class:`TableLaw`
    (``table``), not from its polynomial ``law`` (empty).  Only the simulator and the grid strategy
    certificate understand it; no polynomial kind may certify it.

    Attributes
    ----------
    law : tuple
        Empty (no polynomial).
    name : str
        The controller's name.
    synthesized : bool
        True (designed by netbarrier).
    table : TableLaw
        The lookup law.
    """

    table: TableLaw | None = None
