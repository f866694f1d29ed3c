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
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

__all__ = ["IntervalRows", "robust_value_iteration", "bellman_upper", "lower_value_iteration"]

_UNIT = 2.0 ** -53
REORDER_TOLERANCE = 1e-6
"""A sort of the entries is reused while no value exceeds an earlier one by more than this share of the largest."""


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
    def _order_cache(self) -> dict:
        return {}  # the entry permutation of the last greedy sort, reused while it still sorts the values


def _entry_order(rows: IntervalRows, values) -> np.ndarray:
    """The permutation of the entries that sorts each row by decreasing ``values`` of its targets.

    The last one is reused while it still sorts the values up to :data:`REORDER_TOLERANCE` of the
    largest (the values' order changes little from one step to the next; a near order costs the
    greedy at most that share of tightness, and the dual stays sound for any pivot); else each row
    is sorted again (scipy's per-row sort)."""
    cache = rows._order_cache
    order = cache.get("states")
    if order is not None and np.max(np.diff(values[order]), initial=0.0) <= REORDER_TOLERANCE * values.max():
        return cache["entries"]
    order = np.argsort(-values, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    permuted = sp.csr_matrix((np.arange(rows.entries, dtype=np.float64), rank[rows.indices], rows.indptr.copy()),
                             shape=(rows.rows, rows.columns))
    permuted.has_sorted_indices = False
    permuted.sort_indices()
    cache["states"], cache["entries"] = order, permuted.data.astype(np.int64)
    return cache["entries"]


def _pivots(rows: IntervalRows, values, remaining, row_ids):
    """The greedy's pivot value per row: the value at which the mass ``remaining`` is used up."""
    entries = _entry_order(rows, values)
    data, sorted_values = rows.width[entries], values[rows.indices[entries]]
    total = np.cumsum(data)
    starts = rows.indptr[:-1]
    offset = np.where(starts > 0, total[np.maximum(starts - 1, 0)], 0.0)
    before = total - data - offset[row_ids]
    crossing = (before < remaining[row_ids]) & (before + data >= remaining[row_ids])
    # no crossing: the float sum of the widths fell short of r by rounding (the float intervals hold
    # the true distribution, so in exact arithmetic they reach r): the row's last (smallest) value
    last = rows.indptr[1:] - 1
    pivot = np.where(rows.indptr[1:] > starts, sorted_values[np.maximum(last, 0)], 1.0)
    hits = np.flatnonzero(crossing)
    first = np.unique(row_ids[hits], return_index=True)
    pivot[first[0]] = sorted_values[hits[first[1]]]
    pivot[remaining <= 0] = 1.0  # nothing left to place: lambda = 1 makes the dual sum_j p_lo V_j + r
    return pivot


def _dual(rows: IntervalRows, values: np.ndarray, pivot):
    row_ids = rows.row_ids()
    base = np.bincount(row_ids, weights=rows.lower * values[rows.indices], minlength=rows.rows)
    remaining = 1.0 - rows.lower_sums()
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


def robust_value_iteration(rows: IntervalRows, row_states, fixed_values, horizon: int,
                           failing_before_last=None, with_next: bool = False):
    """``V_0`` over all states after ``horizon`` robust Bellman steps from ``V_T = fixed_values``
    (``with_next``: the pair ``(V_0, V_1)``, for the independent check of the last step).

    ``rows`` (:class:`IntervalRows`) are the transitions; ``row_states`` names the state of each row (the others keep ``fixed_values``: absorbing
    failures at 1, stops at 0); ``failing_before_last`` (boolean over the states, optional) marks
    states that count as failures at every step ``k < T`` but not at ``T`` (an input outside ``U``).
    """
    values = np.asarray(fixed_values, float).copy()
    previous = values
    for k in range(horizon - 1, -1, -1):
        previous = values
        updated = np.asarray(fixed_values, float).copy()
        updated[row_states] = bellman_upper(rows, values)
        if failing_before_last is not None:
            updated[failing_before_last] = 1.0
        values = updated
    return (values, previous) if with_next else values
