"""Substitution of polynomials into monomials, as a linear map on coefficients.

For an exponent matrix ``E`` (``m`` monomials in ``n`` variables) and ``n``
numeric substitutes ``F_1..F_n`` over common variables ``z``,

.. math::  \\sum_t c_t \\prod_j F_j(z)^{E_{tj}} = \\sum_u (M c)_u \\, z^{U_u}

:func:`composition_matrix` returns ``(U, M)``.  The same sparse ``M`` maps the
constant column and every decision column of a parametric polynomial, which is
how ``E[B(f(x, u, w, noise))]`` is built without symbolic algebra.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .memo import BoundedMemo
from .monomials import locate_rows, monomials_up_to, parent_closure, unique_rows



def _mixed_radix_keys(rows: np.ndarray) -> np.ndarray | None:
    """One integer per row, equal exactly when the rows are equal (None when it would overflow)."""
    if rows.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    radix = rows.max(axis=0).astype(np.int64) + 1
    if float(np.prod(radix.astype(float))) >= 2.0**62:
        return None
    weights = np.ones(rows.shape[1], dtype=np.int64)
    for j in range(rows.shape[1] - 2, -1, -1):
        weights[j] = weights[j + 1] * radix[j + 1]
    return rows @ weights


def _group_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first, inverse)``: one representative row index per distinct row, and each row's group."""
    keys = _mixed_radix_keys(rows)
    if keys is None:
        _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    else:
        _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return first, inverse.reshape(-1)


@dataclass(frozen=True, eq=False)
class ImagePlan:
    """The integer part of :func:`vectorised_images`, which depends only on exponents.

    Every monomial of the closure of the outer exponents (see
    :func:`~netbarrier.math.monomials.parent_closure`) is its parent times one substitute.
    Level ``d`` (one per degree) forms the products ``store[left] * substitute_coefficients[right]``
    and sums them by ``inverse`` into ``groups`` new store entries; the store starts with the
    constant 1.  The image terms of the outer monomials are ``store[take]``; ``owner`` says
    which outer monomial each term belongs to.

    Attributes
    ----------
    levels : tuple of (ndarray, ndarray, ndarray, int)
        ``(left, right, inverse, groups)`` per degree, in increasing degree.
    store_size : int
        The number of store entries the levels fill (the constant 1 included).
    take, owner : ndarray of int
        Store index and outer monomial of each image term.
    result_exponents : ndarray of int
        The distinct exponents of the image terms, in canonical order.
    result_rows : ndarray of int
        Each image term's row in ``result_exponents``.
    """

    levels: tuple
    store_size: int
    take: np.ndarray
    owner: np.ndarray
    result_exponents: np.ndarray
    result_rows: np.ndarray


def _build_plan(exponents: np.ndarray, substitute_exponents: tuple) -> ImagePlan:
    m, n = exponents.shape
    nz = substitute_exponents[0].shape[1] if n else 0
    closure = parent_closure(exponents)
    degree = closure.sum(axis=1)
    size = closure.shape[0]
    sub_counts = np.array([e.shape[0] for e in substitute_exponents], dtype=np.int64)
    sub_start = np.concatenate([[0], np.cumsum(sub_counts)[:-1]]) if n else np.zeros(0, np.int64)
    sub_exps = np.vstack(substitute_exponents) if n else np.zeros((0, nz), np.int64)
    # closure row k has its image in store[start[k]:start[k] + count[k]]
    start = np.zeros(size, dtype=np.int64)
    count = np.zeros(size, dtype=np.int64)
    count[degree == 0] = 1
    store_exps = [np.zeros((1, nz), np.int64)]
    used, levels = 1, []
    for d in range(1, int(degree.max(initial=0)) + 1):
        rows = np.nonzero(degree == d)[0]
        parents = closure[rows].copy()
        var = np.argmax(parents > 0, axis=1)
        parents[np.arange(rows.size), var] -= 1
        parent = locate_rows(closure, parents)
        pc, sc = count[parent], sub_counts[var]
        pairs = pc * sc
        total = int(pairs.sum())
        if total == 0:
            continue
        owner = np.repeat(np.arange(rows.size), pairs)
        offset = np.arange(total) - np.repeat(np.cumsum(pairs) - pairs, pairs)
        width = np.repeat(sc, pairs)
        left = np.repeat(start[parent], pairs) + offset // width
        right = np.repeat(sub_start[var], pairs) + offset % width
        all_exps = np.vstack(store_exps)
        store_exps = [all_exps]
        exps = all_exps[left] + sub_exps[right]
        first, inverse = _group_rows(np.hstack([owner[:, None], exps]))
        order = np.argsort(owner[first], kind="stable")  # the groups of one owner are contiguous
        rank = np.empty(first.size, dtype=np.int64)
        rank[order] = np.arange(first.size)
        bounds = np.searchsorted(owner[first][order], np.arange(rows.size + 1))
        start[rows] = used + bounds[:-1]
        count[rows] = np.diff(bounds)
        store_exps.append(exps[first][order])
        levels.append((left, right, rank[inverse], int(first.size)))
        used += first.size
    all_exps = np.vstack(store_exps)
    index = locate_rows(closure, exponents)
    counts = count[index]
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    take = np.repeat(start[index], counts) + (np.arange(ptr[-1]) - np.repeat(ptr[:-1], counts))
    owner = np.repeat(np.arange(m), counts)
    result_exponents, result_rows = unique_rows(all_exps[take]) if take.size else (np.zeros((0, nz), np.int64),
                                                                                    np.zeros(0, np.int64))
    for array in (take, owner, result_exponents, result_rows, *(a for level in levels for a in level[:3])):
        array.setflags(write=False)
    return ImagePlan(tuple(levels), used, take, owner, result_exponents, result_rows)


PLANS = BoundedMemo(256 * 2**20)  # per process: 256 MB of composition plans


def image_plan(exponents: np.ndarray, substitutes) -> ImagePlan:
    """The :class:`ImagePlan` of ``exponents`` and the substitutes' exponents, memoised.

    The plan is a pure function of integer arrays, so same-shaped problems (every vehicle of
    a heterogeneous platoon, a program and its validation) share one; the memo
    (:data:`PLANS`) is keyed on the arrays' bytes and holds at most 256 MB per process."""
    outer = np.ascontiguousarray(exponents, dtype=np.int64)
    subs = tuple(np.ascontiguousarray(s.exponents, dtype=np.int64) for s in substitutes)
    key = (outer.shape, outer.tobytes(), tuple((e.shape, e.tobytes()) for e in subs))
    return PLANS.get(key, lambda: _build_plan(outer, subs))


def vectorised_images(plan: ImagePlan, substitutes) -> np.ndarray:
    """The coefficients of the image terms of ``plan`` (see :class:`ImagePlan`) for numeric ``substitutes``.

    Equal, bit for bit, to forming each monomial's image as its parent's image times one
    substitute and merging equal monomials (an exactly cancelled term contributes 0.0 to
    every later sum, which leaves it unchanged)."""
    sub_coefs = np.concatenate([s.coefficients for s in substitutes]) if substitutes else np.zeros(0)
    store = np.empty(plan.store_size)
    store[0] = 1.0
    used = 1
    with np.errstate(over="ignore", invalid="ignore"):
        for left, right, inverse, groups in plan.levels:
            store[used:used + groups] = np.bincount(inverse, weights=store[left] * sub_coefs[right],
                                                    minlength=groups)
            used += groups
    return store[plan.take]


def composition_matrix(exponents: np.ndarray, substitutes) -> tuple[np.ndarray, sp.csr_matrix]:
    """Exponents ``U`` of the composed polynomial and the map ``M`` (see module doc).

    ``exponents`` is the ``(m, n)`` matrix ``E`` of the outer polynomial's monomials and
    ``substitutes`` the ``n`` numeric polynomials ``F_j`` over common variables ``z``; a
    non-finite coefficient of the composition raises PolynomialError.  ``U`` holds only the
    monomials with a nonzero entry in ``M``."""
    plan, values, nonzero, alive, renumber = _live_images(exponents, substitutes)
    if renumber is None:
        return _no_terms(substitutes), sp.csr_matrix((0, exponents.shape[0]))
    matrix = sp.csr_matrix((values[nonzero], (renumber[plan.result_rows[nonzero]], plan.owner[nonzero])),
                           shape=(int(alive.sum()), exponents.shape[0]))
    return plan.result_exponents[alive], matrix


def _no_terms(substitutes) -> np.ndarray:
    return np.zeros((0, substitutes[0].nvars if substitutes else 0), dtype=np.int64)


def _live_images(exponents: np.ndarray, substitutes):
    """The plan of a composition, its image values, which are nonzero, the result rows alive, and their
    renumbering (None when no row is alive); a non-finite value raises PolynomialError."""
    plan = image_plan(exponents, substitutes)
    values = vectorised_images(plan, substitutes)
    if not np.all(np.isfinite(values)):
        from ..errors import PolynomialError

        raise PolynomialError("polynomial coefficients overflowed to inf or NaN")
    nonzero = values != 0.0
    alive = np.bincount(plan.result_rows[nonzero], minlength=plan.result_exponents.shape[0]) > 0
    return plan, values, nonzero, alive, (np.cumsum(alive) - 1 if alive.any() else None)


def composed_coefficients(exponents: np.ndarray, coefficients: np.ndarray, substitutes) -> tuple[np.ndarray, np.ndarray]:
    """``(U, M @ coefficients)`` of :func:`composition_matrix`, without forming ``M``.

    The numeric composition ``sum_t c_t prod_j F_j^{E_tj}``.  Bit for bit the sparse product: the
    plan's image terms of one outer monomial are distinct monomials, so ``M`` has no duplicate
    entry to sum, and its canonical rows list their outer monomials in increasing order, the
    order in which :func:`numpy.bincount` adds the terms here (a sum from 0.0, one product and one
    addition per term, as the sparse matrix-vector product does).  A row whose terms all vanish
    keeps its 0.0, as in ``M @ c``.

    Parameters
    ----------
    exponents : ndarray of int, shape (terms, variables)
        The outer polynomial's exponent matrix ``E``.
    coefficients : ndarray of float, shape (terms,)
        Its coefficients ``c``.
    substitutes : sequence of Polynomial
        One numeric polynomial ``F_j`` per column of ``exponents``, over common variables.
    """
    plan, values, nonzero, alive, renumber = _live_images(exponents, substitutes)
    if renumber is None:
        return _no_terms(substitutes), np.zeros(0)
    weights = values[nonzero] * np.asarray(coefficients, dtype=float)[plan.owner[nonzero]]
    return plan.result_exponents[alive], np.bincount(renumber[plan.result_rows[nonzero]], weights=weights,
                                                     minlength=int(alive.sum()))


def affine_scaling_matrix(exponents: np.ndarray, shift, scale) -> tuple[np.ndarray, sp.csr_matrix]:
    """:func:`composition_matrix` for the separable map ``z_j = shift_j + scale_j * t_j``.

    Each monomial expands binomially,
    ``prod_j (s_j + h_j t_j)^{e_j} = sum_{k <= e} prod_j C(e_j, k_j) s_j^{e_j - k_j} h_j^{k_j} t^k``,
    so the map is built in one vectorised pass over all pairs ``k <= e``.  ``exponents`` is the
    outer polynomial's exponent matrix, ``shift`` (``s``) and ``scale`` (``h``) one number per
    variable.
    """
    from math import comb

    shift = np.asarray(shift, dtype=float)
    scale = np.asarray(scale, dtype=float)
    m, n = exponents.shape
    top = int(exponents.max(initial=0))
    candidates = monomials_up_to(n, int(exponents.sum(axis=1).max(initial=0)))
    candidates = candidates[np.all(candidates <= exponents.max(axis=0, initial=0), axis=1)]
    below = np.all(candidates[None, :, :] <= exponents[:, None, :], axis=2)  # (m, candidates)
    owner, cand = np.nonzero(below)
    e, k = exponents[owner], candidates[cand]
    binom = np.array([[comb(a, b) for b in range(top + 1)] for a in range(top + 1)], dtype=float)
    with np.errstate(invalid="ignore"):
        factors = binom[e, k] * np.where(e - k > 0, shift ** (e - k), 1.0) * scale**k
    values = factors.prod(axis=1)
    used = np.unique(cand)
    remap = -np.ones(candidates.shape[0], np.int64)
    remap[used] = np.arange(used.size)
    matrix = sp.csr_matrix((values, (remap[cand], owner)), shape=(used.size, m))
    return candidates[used], matrix

