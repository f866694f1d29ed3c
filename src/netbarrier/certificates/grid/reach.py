"""The chain the grid's value iteration runs on, for safety and for reach-avoid (SPEC 2.5, 2.7).

:func:`value_chain` turns an :class:`~netbarrier.certificates.grid.abstraction.Abstraction` into the
states, rows and fixed values whose robust value iteration bounds the event:

* safety: the abstraction itself, ``V_T = 1`` on the unsafe cells and ``FAIL``, 0 elsewhere;
* reach-avoid, one system (``"single"``): the target cells (inside a box of ``G``) are absorbing with
  value 0, ``V_T = 1`` on every other cell (not reached), ``FAIL`` and ``STOP`` at 1 (leaving ``X``
  never reaches ``G``, whatever the domain mode);
* reach-avoid in a network (``"network"``): two copies of the cells, *unreached* (the cells, then
  ``FAIL`` and ``STOP``) and *reached* (offset ``M + 2``); a transition into a target cell goes to its
  reached copy (the joint rows only: the factored step does not know the copies); ``V_T = 1`` on the
  unreached copies and 0 on the reached safe cells; unsafe cells,
  ``FAIL`` and ``STOP`` are 1 in both, so the bound covers "not reached by T, or unsafe or out of
  ``X`` at any time up to T".

A cell counts as a target cell only when it lies inside a box of ``G`` (a cell that merely meets
``G`` is treated as not reached: a smaller success set can only raise the bound), and the start of a
run in a target cell is reached at time 0.  The transition bounds are the abstraction's, unchanged:
only their targets are renumbered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...enums import DomainMode
from .value import IntervalRows

__all__ = ["ValueChain", "effective_reach", "exits_fail", "value_chain", "target_cells"]


@dataclass(frozen=True, eq=False)
class ValueChain:
    """What the robust value iteration runs on (module docstring).

    Attributes
    ----------
    rows : IntervalRows or None
        The transitions of the states ``row_states`` (None: a factored-only abstraction, safety only).
    row_states : ndarray
        The state of each row; the other states keep ``fixed``.
    fixed : ndarray
        ``V_T``, and the values of the states without a row.
    starts : ndarray
        The state of each initial cell (the bound is the largest ``V_0`` over them).
    failing : ndarray of bool or None
        States that count as failures at every step before ``T`` (an input outside ``U``), or None.
    base_rows : ndarray
        For each row, the abstraction's row it copies (the validation re-checks those).
    reach : str or None
        None, ``"single"`` or ``"network"``.
    """

    rows: IntervalRows
    row_states: np.ndarray
    fixed: np.ndarray
    starts: np.ndarray
    failing: np.ndarray | None
    base_rows: np.ndarray
    reach: str | None


def target_cells(model, lo, hi) -> np.ndarray:
    """Per cell ``[lo, hi]`` (shape ``(M, dim)``), whether its states lie inside a box of the grid model's
    target ``G`` (closed boxes; no target: none)."""
    n = model.n
    inside = np.zeros(lo.shape[0], bool)
    for glo, ghi in getattr(model, "target", ()):
        inside |= np.all((lo[:, :n] >= glo) & (hi[:, :n] <= ghi), axis=1)
    return inside


def effective_reach(model, options) -> str | None:
    """The reach-avoid form the grid of ``model`` (a grid model) bounds under ``options``: ``options.reach``
    when the subsystem has a target, else None (a type without a target in a reach-avoid network counts as
    reached from the start, so its event is the safety one: unsafe or out of ``X`` at any time up to T)."""
    return options.reach if getattr(model, "target", ()) else None


def exits_fail(options, reach: str | None) -> bool:
    """Whether the grid's abstraction sends leaving ``X`` to ``FAIL``: in strict mode (``options.domain``), and for
    every reach-avoid form ``reach`` (the target lies inside ``X``, so leaving it never reaches it), whatever the
    domain mode."""
    return options.domain == DomainMode.STRICT or reach is not None


def _renumbered(rows: IntervalRows, columns, mapping) -> IntervalRows:
    return IntervalRows(rows.indptr, mapping[rows.indices], rows.lower, rows.width, columns)


def value_chain(chain, reach: str | None, check_inputs: bool) -> ValueChain:
    """The :class:`ValueChain` of the abstraction ``chain`` for the specification ``reach`` (None: safety);
    ``check_inputs``: the cells whose input may leave ``U`` fail before ``T``."""
    cells = chain.partition.cells
    rows = chain.rows
    violation = chain.input_violation if check_inputs else np.zeros(cells, bool)
    initial = np.flatnonzero(chain.initial)
    if reach is None:
        failing = np.zeros(cells + 2, bool)
        failing[:cells] = violation
        return ValueChain(rows, chain.row_states, chain.terminal_values(), initial, failing if check_inputs else None,
                          np.arange(chain.row_states.size), None)
    target = chain.target
    if reach == "single":  # (the marginals' rows follow base_rows: the factored step serves this chain too)
        keep = np.flatnonzero(~target[chain.row_states])
        kept = None
        if rows is not None:
            starts_of = np.repeat(np.arange(rows.rows), np.diff(rows.indptr))
            entries = np.isin(starts_of, keep)
            counts = np.diff(rows.indptr)[keep]
            kept = IntervalRows(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), rows.indices[entries],
                                rows.lower[entries], rows.width[entries], cells + 2)
        fixed = np.ones(cells + 2)
        fixed[:cells][target] = 0.0
        failing = np.zeros(cells + 2, bool)
        failing[:cells] = violation & ~target
        return ValueChain(kept, chain.row_states[keep], fixed, initial, failing if check_inputs else None, keep,
                          reach)
    if reach != "network":
        raise ValueError(f"reach must be None, 'single' or 'network', got {reach!r}")
    if rows is None:
        raise ValueError("a network's reach-avoid chain needs the abstraction's joint rows (not the marginals alone)")
    offset = cells + 2
    columns = 2 * cells + 2
    to_unreached = np.arange(cells + 2)
    to_unreached[:cells][target] += offset  # entering a target cell reaches it
    to_reached = np.arange(cells + 2)
    to_reached[:cells] += offset
    first, second = _renumbered(rows, columns, to_unreached), _renumbered(rows, columns, to_reached)
    both = IntervalRows(np.concatenate([first.indptr, first.indptr[-1] + second.indptr[1:]]),
                        np.concatenate([first.indices, second.indices]), np.concatenate([rows.lower, rows.lower]),
                        np.concatenate([rows.width, rows.width]), columns)
    fixed = np.ones(columns)
    fixed[offset:][~chain.unsafe] = 0.0  # V_T: reached and safe
    failing = np.zeros(columns, bool)
    failing[:cells] = violation
    failing[offset:] = violation
    starts = np.where(target[initial], initial + offset, initial)
    return ValueChain(both, np.concatenate([chain.row_states, chain.row_states + offset]), fixed, starts,
                      failing if check_inputs else None, np.concatenate([np.arange(rows.rows)] * 2), reach)
