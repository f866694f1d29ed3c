"""The compiled grid loops (numba): the robust Bellman step (:func:`dual_rows`, the same numbers as
:mod:`.value`'s numpy path), the joint-row build (:func:`joint_rows`, the same entries as
:func:`.abstraction._rows_of`'s numpy products) and the nested step of factored transitions
(:func:`factored_rows`, SPEC 2.5.1).

The Bellman step makes one pass per row, in the row's memory, with no sort: the greedy's pivot (SPEC 2.5,
the value at which the mass ``r = 1 - sum p_lo`` is used up when the largest values are filled first) is
found by a weighted quickselect (each round sums, without moving anything, the exact widths above and at
a split value, then keeps one side; the first split is the last step's pivot), whose sums are the same
exact fixed-point integers as :func:`.value._pivots` (widths in units of ``2^-62``, rounded down).  The pivot does not depend on how ties are ordered, so it is the sorted greedy's, entry for
entry, and the dual is then summed in CSR order like ``np.bincount`` sums it: the kernel's result
equals the numpy path's bit for bit (tested), and any pivot is sound anyway (the dual is an upper
bound for every ``lambda``).

Expected cost ``O(m)`` per row of ``m`` entries (about ``2 m`` element moves), against ``O(m log m)``
for the per-row sort that the numpy path repeats whenever the order of the values changed.  The
functions compile on first use and are cached on disk (numba's ``cache=True``); without numba the
numpy path is used (:data:`AVAILABLE`).
"""

from __future__ import annotations

import importlib.util
from functools import lru_cache

import numpy as np

AVAILABLE = importlib.util.find_spec("numba") is not None
"""Whether the compiled kernel can be used (numba is a dependency; without it the numpy path runs)."""

__all__ = ["AVAILABLE", "dual_rows", "joint_rows", "factored_rows"]

_FIXED = 2.0 ** 62


def _median_of_three(values, lo, hi):
    a, b, c = values[lo], values[(lo + hi) // 2], values[hi - 1]
    if a < b:
        a, b = b, a
    if b < c:
        b = c
        if a < b:
            b = a
    return b


def _pivot_of_row(values, widths, count, need, first, work_v, work_w):
    """The greedy's pivot of one row: ``values[:count]`` with the fixed-point ``widths[:count]`` (int64,
    each ``<= 2^62``), ``need`` (``<= 2^62``) the mass ``r``; ``first`` a value to split at
    first (``NaN``: none); ``work_v``, ``work_w`` scratch of ``count`` entries.

    Each round sums, without moving anything, the exact widths above and at a split value ``p``: if
    the mass runs out among the larger values, they are kept (copied to the front of the scratch);
    if it runs out at ``p``, ``p`` is the pivot (the greedy stops in that tie group, whatever their
    order); else their widths are counted as used and the smaller values kept.  Invariant: ``used``
    (the width of the values above the kept ones) ``< need``; a sum stops growing once it reaches
    ``need - used``, so no sum overflows.  A good ``first`` (the last step's pivot) ends it in one
    read-only pass."""
    smallest = values[0]
    for k in range(1, count):
        if values[k] < smallest:
            smallest = values[k]
    if need <= 0:
        return smallest  # r rounds down to no mass: no entry crosses on the integer path either
    src_v, src_w, n, used = values, widths, count, 0
    p = first if first == first else _median_of_three(values, 0, count)
    while n > 0:
        left = need - used
        above, at = 0, 0
        for k in range(n):
            v = src_v[k]
            if v > p:
                if above < left:
                    above += src_w[k]
            elif v == p:
                if at < left:
                    at += src_w[k]
        if above >= left:  # the crossing lies among the larger values
            keep = 0
            for k in range(n):
                if src_v[k] > p:
                    work_v[keep] = src_v[k]
                    work_w[keep] = src_w[k]
                    keep += 1
        elif at >= left - above:  # (above + at itself may pass 2^63)
            return p  # before the tie group < r <= through it: the greedy stops at p
        else:
            used += above + at
            keep = 0
            for k in range(n):
                if src_v[k] < p:
                    work_v[keep] = src_v[k]
                    work_w[keep] = src_w[k]
                    keep += 1
        src_v, src_w, n = work_v, work_w, keep
        if n > 0:
            p = _median_of_three(work_v, 0, n)
    return smallest  # the rounded-down widths fall short of r: the row's smallest value


def _dual_rows(indptr, indices, lower, width, remaining, values, pivot_in, use_pivot, hint, out_dual, out_pivot):
    rows = indptr.size - 1
    longest = 0
    for i in range(rows):
        longest = max(longest, indptr[i + 1] - indptr[i])
    gathered = np.empty(longest)  # the row's target values in CSR order
    fixed = np.empty(longest, np.int64)  # its widths in fixed point
    work_v = np.empty(longest)  # the selection's scratch
    work_w = np.empty(longest, np.int64)
    for i in range(rows):
        start, stop = indptr[i], indptr[i + 1]
        count = stop - start
        r = remaining[i]
        select = not use_pivot and r > 0.0 and count > 0
        base = 0.0
        for k in range(count):
            v = values[indices[start + k]]
            gathered[k] = v
            base += lower[start + k] * v
        if use_pivot:
            lam = pivot_in[i]
        elif not select:
            lam = 1.0  # nothing left to place (r <= 0): the dual is sum p_lo V + r
        else:
            need = np.int64(min(r, 1.0) * _FIXED)
            for k in range(count):
                fixed[k] = np.int64(min(max(width[start + k], 0.0), 1.0) * _FIXED)
            first = values[hint[i]] if hint[i] >= 0 else np.nan
            lam = _pivot_of_row(gathered, fixed, count, need, first, work_v, work_w)
        excess = 0.0
        for k in range(count):
            v = gathered[k]
            if v == lam:
                hint[i] = indices[start + k]
            e = v - lam
            if e < 0.0:
                e = 0.0
            excess += width[start + k] * e
        out_dual[i] = base + lam * r + excess
        out_pivot[i] = lam


def _joint_rows(shape, slab, valid_count, p_lo, p_hi, extra_cols, extra_lo, extra_hi, indptr, fill,
                cols, lower, width):
    """The joint rows (SPEC 2.5): per row, the product over the coordinates of their window slabs
    (row-major in the windows, as :func:`.abstraction._rows_of` builds them with numpy), the lower
    and upper products rounded outward (``np.nextafter``) at every factor, the entries kept where the
    upper product is positive, then the row's extra entries (fail, stop).  Each coordinate's valid
    slabs are a prefix of its window (``valid_count[d, r]`` of them): the products run over those only.
    Pass one (``fill`` false) writes each row's count to ``indptr[r + 1]``; pass two writes the entries
    at ``indptr[r]``."""
    rows, dims = slab.shape[1], slab.shape[0]
    idx = np.zeros(dims, np.int64)
    lo = np.ones(dims + 1)
    hi = np.ones(dims + 1)
    col = np.zeros(dims + 1, np.int64)
    for r in range(rows):
        at = indptr[r] if fill else 0
        kept = 0
        empty = False
        for d in range(dims):
            idx[d] = 0
            if valid_count[d, r] == 0:
                empty = True
        level = 0  # the first coordinate whose factor must be recomputed
        while not empty:
            for d in range(level, dims):
                j = idx[d]
                lo[d + 1] = np.nextafter(lo[d] * p_lo[d, r, j], -np.inf)
                hi[d + 1] = np.nextafter(hi[d] * p_hi[d, r, j], np.inf)
                col[d + 1] = col[d] * shape[d] + slab[d, r, j]
            e_lo = max(lo[dims], 0.0)
            e_hi = min(hi[dims], 1.0)
            if e_hi > 0:
                if fill:
                    cols[at + kept] = col[dims]
                    lower[at + kept] = e_lo
                    width[at + kept] = max(np.nextafter(e_hi - e_lo, np.inf), 0.0)
                kept += 1
            d = dims - 1  # the odometer: the last coordinate turns fastest
            while d >= 0:
                idx[d] += 1
                if idx[d] < valid_count[d, r]:
                    break
                idx[d] = 0
                d -= 1
            if d < 0:
                break
            level = d
        for e in range(extra_cols.shape[1]):
            if fill:
                cols[at + kept] = extra_cols[r, e]
                lower[at + kept] = extra_lo[r, e]
                width[at + kept] = max(np.nextafter(extra_hi[r, e] - extra_lo[r, e], np.inf), 0.0)
            kept += 1
        if not fill:
            indptr[r + 1] = kept


def joint_rows(shape, slabs, valids, lows, highs, extra_cols, extra_lo, extra_hi):
    """``(counts, columns, lower, width)`` of the joint rows of one chunk, the numbers of
    :func:`.abstraction._rows_of`'s numpy products exactly (tested).

    Parameters
    ----------
    shape : sequence of int
        Slabs per coordinate.
    slabs, valids, lows, highs : list of ndarray
        Per coordinate, shape ``(R, L_d)``: each row's window slabs, whether each is in the window,
        and the slab probability bounds.
    extra_cols, extra_lo, extra_hi : ndarray
        Shape ``(R, E)``: the entries appended to every row (the fail and stop targets).
    """
    rows, dims = extra_cols.shape[0], len(slabs)
    longest = max(a.shape[1] for a in slabs)

    def padded(arrays, dtype, fill):
        out = np.full((dims, rows, longest), fill, dtype)
        for d, a in enumerate(arrays):
            out[d, :, :a.shape[1]] = a
        return out

    valid_count = np.stack([v.sum(axis=1) for v in valids]).astype(np.int64)
    if not all(np.array_equal(v, np.arange(v.shape[1])[None, :] < c[:, None]) for v, c in zip(valids, valid_count)):
        raise ValueError("each coordinate's valid window slabs must be a prefix of its window")
    args = (np.asarray(shape, np.int64), padded(slabs, np.int64, 0), valid_count,
            padded(lows, float, 0.0), padded(highs, float, 0.0),
            np.ascontiguousarray(extra_cols, np.int64), np.ascontiguousarray(extra_lo, float),
            np.ascontiguousarray(extra_hi, float))
    indptr = np.zeros(rows + 1, np.int64)
    build = _compiled_build()
    build(*args, indptr, False, np.empty(0, np.int64), np.empty(0), np.empty(0))
    counts = indptr[1:].copy()
    np.cumsum(counts, out=indptr[1:])
    cols, lower, width = np.empty(indptr[-1], np.int64), np.empty(indptr[-1]), np.empty(indptr[-1])
    build(*args, indptr, True, cols, lower, width)
    return counts, cols, lower, width


@lru_cache(maxsize=None)
def _compiled_build():
    import numba

    return numba.njit(cache=True, nogil=True)(_joint_rows)


@lru_cache(maxsize=None)
def _compiled():
    """The compiled row loop (numba imported, and the functions compiled or loaded from its cache,
    on first use only: importing numba costs about a second, which a run without a grid never pays)."""
    import numba

    global _pivot_of_row, _median_of_three
    jit = numba.njit(cache=True, nogil=True)
    _median_of_three = jit(_median_of_three)
    _pivot_of_row = jit(_pivot_of_row)
    return jit(_dual_rows)


def dual_rows(indptr, indices, lower, width, remaining, values, pivot=None, hint=None):
    """``(dual, pivot)`` per row: ``sum_j p_lo,j V_j + lambda r + sum_j w_j (V_j - lambda)_+`` at the
    greedy's pivot ``lambda`` (or the given ``pivot``), in floats, unpadded (as :func:`.value._dual`).

    Parameters
    ----------
    indptr, indices, lower, width : ndarray
        The CSR rows (:class:`.value.IntervalRows`).
    remaining : ndarray
        ``r = 1 - sum_j p_lo,j`` per row.
    values : ndarray
        The next step's values of every target.
    pivot : ndarray, optional
        ``lambda`` per row; default the greedy's pivot.
    hint : ndarray of int64, optional
        Per row, a target whose value to partition around first (``-1``: none); updated in place to
        a target holding the pivot found, for the next step (the order of the values changes little
        from step to step).  It changes only the work, never the pivot.
    """
    rows = indptr.size - 1
    out_dual, out_pivot = np.empty(rows), np.empty(rows)
    given = pivot is not None
    pivot_in = np.asarray(pivot, float) if given else np.empty(0)
    if hint is None:
        hint = np.full(rows, -1, np.int64)
    _compiled()(indptr, indices, lower, width, np.asarray(remaining, float), np.asarray(values, float),
               pivot_in, given, hint, out_dual, out_pivot)
    return out_dual, out_pivot


_UNIT = 2.0 ** -53
_TINY = 2.0 ** -1020
"""The absolute padding of a level (``bellman_upper``'s ``(m + 3) 2^-1060``, rounded up to a normal number for
every ``m < 2^40``: arithmetic on subnormal numbers is a hundred times slower)."""


SMALL_ROW = 12
"""Levels of at most this many entries find the greedy's pivot by an insertion sort and a walk of the exact
fixed-point widths (the first value where the running width reaches ``r``; ties stop in their group whatever
their order, so it is :func:`_pivot_of_row`'s pivot), longer ones by :func:`_pivot_of_row`."""


def _factored_rows(strides, first, length, lower, width, tail, exit_lo, exit_w, exit_value, values, pad, out):
    """The nested robust step (SPEC 2.5.1) of every row: gather ``values`` over the row's window product
    (row-major, the last coordinate fastest), then reduce the last coordinate by the one-dimensional step over
    (its window slabs, the in-domain tail [value 1], the exit [``exit_value``]), then the one before, down to
    one number per row, written to ``out``.  Each block's step is the dual ``sum p_lo V + lambda r +
    sum w (V - lambda)_+`` at the exact greedy's pivot (fixed-point widths, as :func:`_dual_rows`), padded
    when ``pad`` as :func:`.value.bellman_upper` pads a row of the block's length (its absolute term rounded
    up to :data:`_TINY`), at most 1."""
    dims, rows = first.shape[0], first.shape[1]
    longest = lower.shape[2]
    size = 1
    for r in range(rows):
        total = 1
        for d in range(dims):
            total *= length[d, r]
        size = max(size, total)
    buf = np.empty(size)
    vals = np.empty(longest + 2)
    low = np.empty(longest + 2)
    wid = np.empty(longest + 2)
    fixed = np.empty(longest + 2, np.int64)
    work_v = np.empty(longest + 2)
    work_w = np.empty(longest + 2, np.int64)
    idx = np.zeros(dims, np.int64)
    last = dims - 1
    for r in range(rows):
        inner = length[last, r]
        outer = 1
        for d in range(last):
            outer *= length[d, r]
            idx[d] = 0
        at = 0
        for o in range(outer):  # the odometer over the outer coordinates, the last one contiguous
            col = first[last, r] * strides[last]
            for d in range(last):
                col += (first[d, r] + idx[d]) * strides[d]
            for k in range(inner):
                buf[at] = values[col + k * strides[last]]
                at += 1
            d = last - 1
            while d >= 0:
                idx[d] += 1
                if idx[d] < length[d, r]:
                    break
                idx[d] = 0
                d -= 1
        n = at
        for d in range(last, -1, -1):
            L = length[d, r]
            blocks = n // L
            sum_low = 0.0
            for k in range(L):
                low[k] = lower[d, r, k]
                wid[k] = width[d, r, k]
                sum_low += low[k]
            low[L], wid[L] = 0.0, tail[d, r]
            low[L + 1], wid[L + 1] = exit_lo[d, r], exit_w[d, r]
            sum_low += low[L + 1]
            remaining = 1.0 - sum_low
            need = np.int64(min(max(remaining, 0.0), 1.0) * _FIXED)
            for k in range(L + 2):
                fixed[k] = np.int64(min(max(wid[k], 0.0), 1.0) * _FIXED)
            hint = np.nan
            count = L + 2
            for o in range(blocks):  # one robust step per block (written out here: a call per block costs more)
                for k in range(L):
                    vals[k] = buf[o * L + k]
                vals[L] = 1.0
                vals[L + 1] = exit_value
                base = 0.0
                for k in range(count):
                    base += low[k] * vals[k]
                if remaining <= 0.0:
                    lam = 1.0  # nothing left to place: the dual is sum p_lo V + r
                elif count <= SMALL_ROW:  # the greedy's pivot by an insertion sort (SMALL_ROW)
                    for k in range(count):
                        v, w = vals[k], fixed[k]
                        j = k
                        while j > 0 and work_v[j - 1] < v:
                            work_v[j] = work_v[j - 1]
                            work_w[j] = work_w[j - 1]
                            j -= 1
                        work_v[j] = v
                        work_w[j] = w
                    lam = work_v[count - 1]
                    if need > 0:
                        used = 0
                        for k in range(count):
                            if work_w[k] >= need - used:
                                lam = work_v[k]
                                break
                            used += work_w[k]
                else:
                    lam = _pivot_of_row(vals, fixed, count, need, hint, work_v, work_w)
                hint = lam
                excess = 0.0
                for k in range(count):
                    e = vals[k] - lam
                    if e > 0.0:
                        excess += wid[k] * e
                dual = base + lam * remaining + excess
                if pad:
                    dual += 2.0 * (count + 3) * _UNIT * dual + 2.0 * (count + 2) * _UNIT * abs(lam) + _TINY
                buf[o] = min(1.0, dual)
            n = blocks
        out[r] = buf[0]


@lru_cache(maxsize=None)
def _compiled_factored():
    """The compiled nested step (after :func:`_compiled`, which compiles the pivot selection it calls)."""
    import numba

    _compiled()
    return numba.njit(cache=True, nogil=True)(_factored_rows)


def factored_rows(strides, first, length, lower, width, tail, exit_lo, exit_w, exit_value, values, pad=True):
    """The nested per-coordinate robust step (SPEC 2.5.1) of every row, an upper bound of
    ``max_{q_1..q_n} sum_j prod_d q_d(j_d) V(j)`` over the marginal interval sets (padded when ``pad``).

    Parameters
    ----------
    strides : ndarray of int64
        Per coordinate, the cell-index stride (C order).
    first, length : ndarray of int64
        Shape ``(dims, R)``: each row's first window slab and window length per coordinate.
    lower, width : ndarray
        Shape ``(dims, R, L)``: the window slabs' lower bounds and widths (entries past ``length`` unused).
    tail : ndarray
        Shape ``(dims, R)``: the upper bound of the in-domain mass outside the window (lower bound 0).
    exit_lo, exit_w : ndarray
        Shape ``(dims, R)``: the exit mass along each coordinate, lower bound and width.
    exit_value : float
        The value of an exit (1 strict, 0 assumed).
    values : ndarray
        The next step's values of every state.
    pad : bool
        Pad every level's float dual (default True); unpadded for the tests' comparison with exact values.
    """
    out = np.empty(first.shape[1])
    _compiled_factored()(np.asarray(strides, np.int64), first, length, lower, width, tail, exit_lo, exit_w,
                         float(exit_value), np.asarray(values, float), bool(pad), out)
    return out
