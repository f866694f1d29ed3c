"""Robust value iteration of an interval Markov chain (SPEC 2.5): :func:`robust_value_iteration`.

Each row ``i`` has lower and upper transition probabilities ``p_lo <= p <= p_hi`` (sparse, the
same pattern), and the adversary picks any distribution between them:

.. math::  V_k(i) = \\max_{p_{lo} \\le p \\le p_{hi},\\ \\sum p = 1} \\sum_j p_j V_{k+1}(j)
           = \\sum_j p_{lo,j} V_j + \\max_{0 \\le q \\le w,\\ \\sum q = r} \\sum_j q_j V_j

with ``w = p_hi - p_lo`` and ``r = 1 - sum p_lo``.  The inner maximum is the sorted-greedy
(O-maximisation): fill the highest values first.  The number handed on is not the greedy's but
its LP dual, valid for *any* ``lambda`` (weak duality, ``V >= 0``):

.. math::  \\max_q \\sum_j q_j V_j \\le \\lambda r + \\sum_j w_j (V_j - \\lambda)_+

so a rounding error in the greedy can cost tightness but never soundness; ``lambda`` is the
greedy's pivot value (where the exact dual is tight).  The float evaluation of the dual is
padded (:func:`bellman_upper`) relative to its value (``m`` entries, ``u = 2^-53``): the error of a
float sum of non-negative terms, so a tiny value keeps a tiny padding.

The pivot is the exact greedy's up to the rounding of single widths: every row is sorted by the
exact order of the values (a cached order is kept only in the rows it still sorts,
:func:`_entry_order`), and the mass is counted by in-row prefix sums (:func:`_pivots`, exact
integers), so values near ``1e-9`` next to failures at 1 and rows after ``10^7`` entries get the
greedy's value, not just a sound one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from . import kernel

__all__ = ["IntervalRows", "robust_value_iteration", "bellman_upper", "lower_value_iteration"]

_UNIT = 2.0 ** -53
_FIXED = 2.0 ** 62
"""The fixed-point scale of the greedy's in-row prefix sums (:func:`_pivots`): widths in units of ``2^-62``."""
RESORT_SHARE = 0.25
"""When the rows whose cached order no longer sorts the values hold more than this share of the entries,
all rows are sorted again (scipy's per-row sort); else only those rows are."""


@dataclass(frozen=True, eq=False)
class IntervalRows:
    """Interval transition rows in CSR form over ``columns`` target states.

    Attributes
    ----------
    indptr, indices : ndarray
        The CSR pattern (row ``i``'s targets are ``indices[indptr[i]:indptr[i+1]]``).
    lower, width : ndarray
        ``p_lo`` and ``p_hi - p_lo`` of every entry.
    columns : int
        The number of target states.
    """

    indptr: np.ndarray
    indices: np.ndarray
    lower: np.ndarray
    width: np.ndarray
    columns: int

    @property
    def rows(self) -> int:
        """The number of rows."""
        return self.indptr.size - 1

    @property
    def entries(self) -> int:
        """The number of stored entries."""
        return self.indices.size

    def row_ids(self) -> np.ndarray:
        """The row of every entry."""
        return self._row_ids

    def lower_sums(self) -> np.ndarray:
        """``sum_j p_lo`` per row (computed once: the rows are not changed after construction)."""
        return self._sums[0]

    def upper_sums(self) -> np.ndarray:
        """``sum_j p_hi`` per row."""
        return self._sums[1]

    @cached_property
    def _sums(self):
        return (np.bincount(self._row_ids, weights=self.lower, minlength=self.rows),
                np.bincount(self._row_ids, weights=self.lower + self.width, minlength=self.rows))

    @cached_property
    def _row_ids(self) -> np.ndarray:
        return np.repeat(np.arange(self.rows), np.diff(self.indptr))

    @cached_property
    def _inner(self) -> np.ndarray:
        """``True`` at entry ``k`` when entry ``k + 1`` is in the same row (the pairs the sort order compares)."""
        inner = np.ones(max(self.entries - 1, 0), bool)
        ends = self.indptr[1:-1] - 1
        inner[ends[(ends >= 0) & (ends < inner.size)]] = False
        return inner

    @cached_property
    def _order_cache(self) -> dict:
        return {}  # the entry permutation of the last greedy sort, reused where it still sorts the values


def _sorted_rows(rows: IntervalRows, values, which=None) -> tuple:
    """``(sorted, positions)``: ``positions`` are the entry positions of the rows ``which`` (default: all)
    in CSR order, ``sorted`` the same positions with each row's ordered by decreasing ``values`` of its
    targets (scipy's per-row sort of the targets' ranks; ties in the order of ``np.argsort``)."""
    order = np.argsort(-values, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    if which is None:
        indptr, positions, targets = rows.indptr, np.arange(rows.entries, dtype=np.int64), rows.indices
    else:
        counts = np.diff(rows.indptr)[which]
        indptr = np.concatenate([[0], np.cumsum(counts)])
        positions = np.repeat(rows.indptr[which] - indptr[:-1], counts) + np.arange(indptr[-1], dtype=np.int64)
        targets = rows.indices[positions]
    permuted = sp.csr_matrix((positions.copy(), rank[targets], indptr), shape=(indptr.size - 1, rows.columns))
    permuted.has_sorted_indices = False
    permuted.sort_indices()
    return permuted.data, positions


def _entry_order(rows: IntervalRows, values):
    """``(entries, sorted_values)``: the permutation of the entries that sorts each row by decreasing
    ``values`` of its targets, and those values in that order.

    The last permutation is kept in every row where it still sorts the values exactly (ties in any
    order: the greedy's result does not depend on how equal values are ordered); the rows where it
    does not are sorted again (all rows when they hold more than :data:`RESORT_SHARE` of the entries).
    So the greedy always sees an exact order: a stale one is never reused where it could change the
    pivot (a small value out of place near ``1e-9`` changes the greedy by far more than its share of
    the largest value)."""
    cache = rows._order_cache
    entries = cache.get("entries")
    if entries is not None:
        sorted_values = values[rows.indices[entries]]
        rising = np.flatnonzero((sorted_values[1:] > sorted_values[:-1]) & rows._inner)
        if rising.size == 0:
            return entries, sorted_values
        marked = np.zeros(rows.rows, bool)
        marked[rows.row_ids()[rising]] = True
        stale = np.flatnonzero(marked)
        if np.diff(rows.indptr)[stale].sum() <= RESORT_SHARE * rows.entries:
            repaired, positions = _sorted_rows(rows, values, stale)
            entries[positions] = repaired  # the cache's own array, in place
            cache["entries"] = entries
            sorted_values[positions] = values[rows.indices[repaired]]
            return entries, sorted_values
    entries = _sorted_rows(rows, values)[0]
    cache["entries"] = entries
    return entries, values[rows.indices[entries]]


def _pivots(rows: IntervalRows, values, remaining, row_ids):
    """The greedy's pivot value per row: the value at which the mass ``remaining`` is used up.

    The prefix sums of the widths restart at every row, exactly: each width (at most 1) is taken
    in fixed point (units of ``2^-62``, rounded down) and summed in 64-bit integers, whose sums are
    exact modulo ``2^64``.  One running sum ``S`` over all entries then gives row ``i``'s in-row sum
    through an entry, minus the row's ``r`` (also rounded down), as ``S - (S_before_row + r)``: exact
    while the in-row sum is below ``2^63``, which holds up to and including the first crossing
    (``before < r <= 2^62``, ``width <= 2^62``); the first crossing is the first entry where that
    number ``a`` has ``0 <= a < width``.  So a long running sum costs nothing (one float running sum
    over ``10^7`` entries lost about ``1e-9`` and missed crossings); the only error is the rounding
    down of each width and of ``r`` (at most ``2^-62`` each), and any pivot is sound anyway."""
    entries, sorted_values = _entry_order(rows, values)
    pivot = np.ones(rows.rows)
    if rows.entries == 0:
        return pivot
    data = np.clip(rows.width[entries], 0.0, 1.0)
    data *= _FIXED
    data = data.astype(np.int64)
    need = (np.clip(remaining, 0.0, 1.0) * _FIXED).astype(np.int64)
    total = np.cumsum(data)                   # int64, wrapping: exact modulo 2^64
    starts = rows.indptr[:-1]
    shift = need.copy()
    inside = starts > 0
    with np.errstate(over="ignore"):
        shift[inside] += total[starts[inside] - 1]
        total -= shift[row_ids]               # the in-row sum through the entry minus r (exact up to the crossing)
    crossing = total >= 0
    crossing &= total < data
    # no crossing: the rounded-down widths fell short of r (the float intervals hold the true
    # distribution, so in exact arithmetic they reach r): the row's last (smallest) value
    counts = np.diff(rows.indptr)
    pivot[counts > 0] = sorted_values[rows.indptr[1:][counts > 0] - 1]
    hits = np.flatnonzero(crossing)  # about one per row: a second only after a wrap past the first
    hit_rows = row_ids[hits]
    first = np.flatnonzero(np.r_[hits.size > 0, hit_rows[1:] != hit_rows[:-1]])
    pivot[hit_rows[first]] = sorted_values[hits[first]]
    pivot[remaining <= 0] = 1.0  # nothing left to place: lambda = 1 makes the dual sum_j p_lo V_j + r
    return pivot


def _dual(rows: IntervalRows, values: np.ndarray, pivot, compiled: bool = kernel.AVAILABLE):
    """``(dual, pivot)`` unpadded: the compiled kernel (:mod:`.kernel`) or the numpy path, the same numbers."""
    remaining = 1.0 - rows.lower_sums()
    if compiled:
        hint = rows._order_cache.setdefault("hint", np.full(rows.rows, -1, np.int64))
        return kernel.dual_rows(rows.indptr, rows.indices, rows.lower, rows.width, remaining, values, pivot, hint)
    row_ids = rows.row_ids()
    base = np.bincount(row_ids, weights=rows.lower * values[rows.indices], minlength=rows.rows)
    if pivot is None:
        pivot = _pivots(rows, values, remaining, row_ids)
    excess = np.maximum(values[rows.indices] - pivot[row_ids], 0.0)
    return base + pivot * remaining + np.bincount(row_ids, weights=rows.width * excess, minlength=rows.rows), pivot


def bellman_upper(rows: IntervalRows, values: np.ndarray, pivot: np.ndarray | None = None) -> np.ndarray:
    """One robust Bellman step: an upper bound of ``max_p sum_j p_j values_j`` per row of ``rows``
    (the module's dual), ``values`` the next step's values of every state.

    ``pivot`` gives the ``lambda`` per row (default: the greedy's pivot); any ``lambda`` in ``[0, 1]`` is sound.
    The float error is padded: the dual is a sum of ``m + 3`` non-negative terms (relative error at
    most ``2 (m + 3) u``), ``r = 1 - sum p_lo`` is off by at most ``(m + 1) u`` absolutely, which
    ``lambda`` multiplies, and a product that underflows loses at most the subnormal spacing.
    """
    dual, pivot = _dual(rows, values, pivot)
    counts = np.diff(rows.indptr)
    pad = (2.0 * (counts + 3) * _UNIT * dual + 2.0 * (counts + 2) * _UNIT * np.abs(pivot)
           + (counts + 3) * 2.0 ** -1060)  # underflow: each product may lose up to the subnormal spacing
    return np.minimum(1.0, dual + pad)


def lower_value_iteration(rows: IntervalRows, row_states, fixed_values, horizon: int) -> np.ndarray:
    """``V_0`` of the minimising adversary (``min_p``, the greedy on the lowest values first), in floats
    without outward rounding: about the least failure probability any distribution in the intervals
    gives, after ``horizon`` steps from ``fixed_values`` on the transitions ``rows`` of the states
    ``row_states`` (as :func:`robust_value_iteration`).  A guide (where the danger is certain), never a
    bound handed out."""
    values = np.asarray(fixed_values, float).copy()
    for _ in range(horizon):
        updated = np.asarray(fixed_values, float).copy()
        updated[row_states] = np.clip(-_dual(rows, -values, None)[0], 0.0, 1.0)
        values = updated
    return values


def robust_value_iteration(rows: IntervalRows | None, row_states, fixed_values, horizon: int,
                           failing_before_last=None, with_next: bool = False, marginals=None, marginal_rows=None):
    """``V_0`` over all states after ``horizon`` robust Bellman steps from ``V_T = fixed_values``
    (``with_next``: the pair ``(V_0, V_1)``, for the independent check of the last step).

    ``rows`` (:class:`IntervalRows`) are the transitions; ``row_states`` names the state of each row (the others keep ``fixed_values``: absorbing
    failures at 1, stops at 0); ``failing_before_last`` (boolean over the states, optional) marks
    states that count as failures at every step ``k < T`` but not at ``T`` (an input outside ``U``).  With
    ``marginals`` (:class:`.factored.Marginals` of the same rows) each step takes, per state, the smaller of
    the joint step and the factored one (SPEC 2.5.1): both bound the true expectation from above given the
    next values, so their minimum does; ``rows`` None: the factored step alone.  ``marginal_rows`` picks, per
    row, the marginals' row it uses (default: the same index; a reach-avoid chain keeps a subset).
    """
    values = np.asarray(fixed_values, float).copy()
    previous = values
    for k in range(horizon - 1, -1, -1):
        previous = values
        updated = np.asarray(fixed_values, float).copy()
        step = bellman_upper(rows, values) if rows is not None else None
        if marginals is not None:
            from .factored import factored_upper

            factored = factored_upper(marginals, values)
            if marginal_rows is not None:
                factored = factored[marginal_rows]
            step = factored if step is None else np.minimum(step, factored)
        updated[row_states] = step
        if failing_before_last is not None:
            updated[failing_before_last] = 1.0
        values = updated
    return (values, previous) if with_next else values
