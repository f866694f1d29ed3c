"""Exponent matrices in canonical graded-lexicographic order.

A set of monomials over ``n`` variables is an integer matrix ``E`` of shape
``(m, n)``; row ``t`` is the multi-index of ``z^E[t] = prod_j z_j^E[t, j]``.
The canonical order is *ascending graded lexicographic*: first by total degree,
then lexicographically with the first variable most significant.  Every
polynomial in the package keeps its rows in this order, without duplicates.

All routines are vectorised: rows are ordered through a single integer key
``deg * base**n + sum_j E[:, j] * base**(n - 1 - j)`` whenever it fits in 63
bits, and through :func:`numpy.lexsort` otherwise.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations_with_replacement

import numpy as np

from ..errors import PolynomialError
from .memo import BoundedMemo

_INT = np.int64
_MAX_KEY = np.iinfo(np.int64).max


def as_exponents(exponents, nvars: int | None = None) -> np.ndarray:
    """Validate and return ``exponents`` as a C-contiguous int64 matrix (terms x variables).

    With ``nvars`` given, it must have that many columns (a flat row of ``nvars`` entries is
    read as one term).

    Raises :class:`PolynomialError` for non-integer or negative entries or a
    wrong number of columns.
    """
    raw = np.asarray(exponents)
    if raw.ndim == 1 and nvars is not None and raw.size == nvars:
        raw = raw.reshape(1, nvars)
    if raw.ndim != 2:
        raise PolynomialError(f"exponent matrix must be 2-D (terms x variables), got shape {raw.shape}")
    if nvars is not None and raw.shape[1] != nvars:
        raise PolynomialError(
            f"exponent matrix has {raw.shape[1]} columns but there are {nvars} variables"
        )
    if raw.size and raw.dtype.kind not in "iub":
        if raw.dtype.kind != "f" or not np.all(np.isfinite(raw)) or np.any(raw != np.round(raw)):
            raise PolynomialError("exponents must be non-negative integers, got non-integer values")
    out = np.ascontiguousarray(raw, dtype=_INT)
    if out.size and out.min() < 0:
        raise PolynomialError("exponents must be non-negative integers, got a negative exponent")
    return out


def _key_base(exponents: np.ndarray) -> int | None:
    """Radix for the integer ordering key, or None when the key would overflow."""
    m, n = exponents.shape
    if m == 0:
        return 1
    base = int((exponents @ _ones(n)).max()) + 1  # the largest total degree, plus one
    if base ** (n + 1) >= _MAX_KEY:
        return None
    return base


@lru_cache(maxsize=256)
def _ones(n: int) -> np.ndarray:
    out = np.ones(n, dtype=_INT)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=1024)
def _key_weights(base: int, n: int) -> np.ndarray:
    """``base**n + base**(n - 1 - j)`` for each column ``j``: the degree's weight folded into every column."""
    weights = base ** np.arange(n, -1, -1, dtype=_INT)  # base**n for degree, then lex
    out = weights[0] + weights[1:]
    out.setflags(write=False)
    return out


def grlex_keys(exponents: np.ndarray, base: int) -> np.ndarray:
    """Integer keys of the rows of ``exponents`` whose ascending order is ascending graded lex order.

    ``base`` is the radix (larger than every total degree; ``base ** (n + 1)`` must fit in int64).
    The key ``deg * base**n + sum_j E[:, j] * base**(n - 1 - j)`` is one product with
    ``base**n + base**(n - 1 - j)`` (``deg = sum_j E[:, j]``), exact in int64 since every
    partial sum is at most the key."""
    return exponents @ _key_weights(int(base), exponents.shape[1])


def grlex_order(exponents: np.ndarray) -> np.ndarray:
    """Stable permutation that sorts the rows of ``exponents`` in ascending graded lex order."""
    base = _key_base(exponents)
    if base is not None:
        return np.argsort(grlex_keys(exponents, base), kind="stable")
    columns = [exponents[:, j] for j in range(exponents.shape[1] - 1, -1, -1)]
    return np.lexsort(columns + [exponents.sum(axis=1)])


_UNIQUE = BoundedMemo(64 * 2**20)  # per process: 64 MB of unique_rows results
MEMO_MIN_ROWS = 32  # smaller matrices are cheaper to order than to key


def _compact_key(exponents: np.ndarray):
    """An exact key of an exponent matrix: its shape and its entries' bytes, as uint8 when they fit."""
    data = np.ascontiguousarray(exponents)
    if data.dtype == _INT and data.size and 0 <= int(data.min()) and int(data.max()) < 256:
        return data.shape, "u1", data.astype(np.uint8).tobytes()
    return data.shape, data.dtype.str, data.tobytes()


def unique_rows(exponents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct rows in canonical order and, for each input row, its index there.

    Returns ``(unique, inverse)`` with ``unique[inverse] == exponents``, both read-only for
    matrices of :data:`MEMO_MIN_ROWS` rows or more: those are memoised (at most 64 MB per
    process) by their exact content, since same-shaped problems (every vehicle of a network, a
    program and its validation) merge the same exponent layouts again and again.
    """
    if exponents.shape[0] < MEMO_MIN_ROWS:
        return unique_rows_uncached(exponents)
    return _UNIQUE.get(_compact_key(exponents), lambda: _read_only(unique_rows_uncached(exponents)))


def _read_only(arrays):
    for array in arrays:
        array.setflags(write=False)
    return arrays


def unique_rows_uncached(exponents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`unique_rows` computed afresh (never memoised, writable results).

    Parameters
    ----------
    exponents : ndarray of int, shape (terms, variables)
        The rows.
    """
    m, n = exponents.shape
    if m == 0:
        return exponents.reshape(0, n), np.zeros(0, dtype=_INT)
    base = _key_base(exponents)
    if base is not None:
        keys = grlex_keys(exponents, base)
        if m == 1 or bool(np.all(keys[1:] > keys[:-1])):  # already canonical: the common case, O(m)
            return exponents.copy(), np.arange(m, dtype=_INT)
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
        return exponents[first], inverse.reshape(-1)
    order = grlex_order(exponents)
    sorted_rows = exponents[order]
    new_group = np.ones(m, dtype=bool)
    new_group[1:] = np.any(sorted_rows[1:] != sorted_rows[:-1], axis=1)
    group = np.cumsum(new_group) - 1
    inverse = np.empty(m, dtype=_INT)
    inverse[order] = group
    return sorted_rows[new_group], inverse


def locate_rows(table: np.ndarray, queries: np.ndarray) -> np.ndarray:
    """Index of each row of ``queries`` in the canonical (sorted, unique) exponent matrix ``table``, or -1."""
    if queries.shape[0] == 0:
        return np.zeros(0, dtype=_INT)
    if table.shape[0] == 0:
        return np.full(queries.shape[0], -1, dtype=_INT)
    both = np.vstack([table, queries])
    base = _key_base(both)
    if base is not None:
        table_keys = grlex_keys(table, base)
        query_keys = grlex_keys(queries, base)
        pos = np.searchsorted(table_keys, query_keys)
        pos_clipped = np.minimum(pos, table_keys.size - 1)
        found = table_keys[pos_clipped] == query_keys
        return np.where(found, pos_clipped, -1)
    lookup = {tuple(row): i for i, row in enumerate(table.tolist())}
    return np.array([lookup.get(tuple(row), -1) for row in queries.tolist()], dtype=_INT)


def parent_closure(exponents: np.ndarray) -> np.ndarray:
    """The rows of ``exponents``, the zero row and every row reached by repeatedly lowering
    the first nonzero exponent by one, distinct and in canonical order.

    Every nonzero row of the closure has its parent (itself with the first nonzero exponent
    lowered by one) in the closure, so monomials can be built degree by degree, each as its
    parent times one variable."""
    parts, frontier = [exponents, np.zeros((1, exponents.shape[1]), _INT)], exponents
    while frontier.shape[0]:
        frontier = frontier[frontier.sum(axis=1) > 0].copy()
        if not frontier.shape[0]:
            break
        frontier[np.arange(frontier.shape[0]), np.argmax(frontier > 0, axis=1)] -= 1
        parts.append(frontier)
    closure, _ = unique_rows(np.vstack(parts))
    return closure


@lru_cache(maxsize=256)
def _monomials_cached(nvars: int, max_degree: int, min_degree: int) -> np.ndarray:
    rows = []
    for degree in range(min_degree, max_degree + 1):
        for combo in combinations_with_replacement(range(nvars), degree):
            row = [0] * nvars
            for j in combo:
                row[j] += 1
            rows.append(row)
    out = np.array(rows, dtype=_INT).reshape(-1, nvars)
    out = out[grlex_order(out)] if out.shape[0] else out
    out.setflags(write=False)
    return out


def monomials_up_to(nvars: int, max_degree: int, min_degree: int = 0) -> np.ndarray:
    """All monomials in ``nvars`` variables with ``min_degree <= deg <= max_degree``.

    Returned in canonical order as a read-only exponent matrix.
    """
    for label, value in (("nvars", nvars), ("max_degree", max_degree), ("min_degree", min_degree)):
        if int(value) != value or value < 0:
            raise PolynomialError(f"{label} must be a non-negative integer, got {value!r}")
    if min_degree > max_degree:
        return np.zeros((0, nvars), dtype=_INT)
    return _monomials_cached(int(nvars), int(max_degree), int(min_degree))
