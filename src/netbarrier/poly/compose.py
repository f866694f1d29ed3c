"""Substitution of polynomials into monomials, as a linear map on coefficients.

For an exponent matrix ``E`` (``m`` monomials in ``n`` variables) and ``n``
numeric substitutes ``F_1..F_n`` over common variables ``z``,

.. math::  \\sum_t c_t \\prod_j F_j(z)^{E_{tj}} = \\sum_u (M c)_u \\, z^{U_u}

:func:`composition_matrix` returns ``(U, M)``.  The same sparse ``M`` maps the
constant column and every decision column of a parametric polynomial, which is
how ``E[B(f(x, u, w, noise))]`` is built without symbolic algebra.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .monomials import locate_rows, monomials_up_to, unique_rows


def monomial_images(exponents: np.ndarray, substitutes) -> list:
    """``prod_j substitutes[j] ** exponents[t, j]`` for every row ``t``.

    Memoised on exponent tuples: each image costs one vectorised product of
    a previously computed image with one substitute.
    """
    from .polynomial import Polynomial

    n = exponents.shape[1]
    target_vars = substitutes[0].variables if n else ()
    one = Polynomial.constant(1.0, target_vars)
    cache: dict[tuple, Polynomial] = {(0,) * n: one}

    def image(row: tuple) -> Polynomial:
        found = cache.get(row)
        if found is not None:
            return found
        j = next(k for k, e in enumerate(row) if e)
        parent = list(row)
        parent[j] -= 1
        result = image(tuple(parent)) * substitutes[j]
        cache[row] = result
        return result

    return [image(tuple(row)) for row in exponents.tolist()]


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


def _closure(exponents: np.ndarray) -> np.ndarray:
    """The rows, the zero row and every row reached by repeatedly lowering the first nonzero exponent."""
    parts, frontier = [exponents, np.zeros((1, exponents.shape[1]), np.int64)], exponents
    while frontier.shape[0]:
        frontier = frontier[frontier.sum(axis=1) > 0].copy()
        if not frontier.shape[0]:
            break
        frontier[np.arange(frontier.shape[0]), np.argmax(frontier > 0, axis=1)] -= 1
        parts.append(frontier)
    closure, _ = unique_rows(np.vstack(parts))
    return closure


def vectorised_images(exponents: np.ndarray, substitutes):
    """:func:`monomial_images` without one polynomial product per monomial.

    Every monomial of the closure of ``exponents`` (see :func:`_closure`) is its parent times
    one substitute; all products of one degree are formed in one vectorised pass and merged
    per monomial.  Returns ``(ptr, exps, coefs)``: the image of ``exponents[t]`` is the
    (merged) terms ``ptr[t]:ptr[t + 1]`` of ``exps`` and ``coefs``.  ``substitutes`` are the
    numeric polynomials ``F_j``, one per column of ``exponents``, over common variables.
    """
    m, n = exponents.shape
    nz = substitutes[0].nvars if n else 0
    closure = _closure(exponents)
    degree = closure.sum(axis=1)
    size = closure.shape[0]
    # the substitutes' terms, concatenated
    sub_counts = np.array([s.nterms for s in substitutes], dtype=np.int64)
    sub_start = np.concatenate([[0], np.cumsum(sub_counts)[:-1]]) if n else np.zeros(0, np.int64)
    sub_exps = np.vstack([s.exponents for s in substitutes]) if n else np.zeros((0, nz), np.int64)
    sub_coefs = np.concatenate([s.coefficients for s in substitutes]) if n else np.zeros(0)
    # every image lives in one store: closure row k has terms start[k]:start[k] + count[k]
    start = np.zeros(size, dtype=np.int64)
    count = np.zeros(size, dtype=np.int64)
    store_exps, store_coefs = [np.zeros((1, nz), np.int64)], [np.ones(1)]
    zero = np.nonzero(degree == 0)[0]
    start[zero], count[zero] = 0, 1
    used = 1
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
        all_exps = np.vstack(store_exps) if len(store_exps) > 1 else store_exps[0]
        all_coefs = np.concatenate(store_coefs) if len(store_coefs) > 1 else store_coefs[0]
        store_exps, store_coefs = [all_exps], [all_coefs]
        exps = all_exps[left] + sub_exps[right]
        with np.errstate(over="ignore", invalid="ignore"):
            coefs = all_coefs[left] * sub_coefs[right]
        first, inverse = _group_rows(np.hstack([owner[:, None], exps]))
        summed = np.bincount(inverse, weights=coefs, minlength=first.size)
        keep = summed != 0.0
        group_owner, group_exps, summed = owner[first][keep], exps[first][keep], summed[keep]
        order = np.argsort(group_owner, kind="stable")
        group_owner, group_exps, summed = group_owner[order], group_exps[order], summed[order]
        bounds = np.searchsorted(group_owner, np.arange(rows.size + 1))
        start[rows] = used + bounds[:-1]
        count[rows] = np.diff(bounds)
        store_exps.append(group_exps)
        store_coefs.append(summed)
        used += summed.size
    all_exps = np.vstack(store_exps) if len(store_exps) > 1 else store_exps[0]
    all_coefs = np.concatenate(store_coefs) if len(store_coefs) > 1 else store_coefs[0]
    index = locate_rows(closure, exponents)
    counts = count[index]
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    if m == 0 or ptr[-1] == 0:
        return ptr, np.zeros((0, nz), np.int64), np.zeros(0)
    take = np.repeat(start[index], counts) + (np.arange(ptr[-1]) - np.repeat(ptr[:-1], counts))
    return ptr, all_exps[take], all_coefs[take]


def composition_matrix(exponents: np.ndarray, substitutes) -> tuple[np.ndarray, sp.csr_matrix]:
    """Exponents ``U`` of the composed polynomial and the map ``M`` (see module doc).

    ``exponents`` is the ``(m, n)`` matrix ``E`` of the outer polynomial's monomials and
    ``substitutes`` the ``n`` numeric polynomials ``F_j`` over common variables ``z``; a
    non-finite coefficient of the composition raises PolynomialError."""
    nz = substitutes[0].nvars if substitutes else 0
    ptr, stacked, values = vectorised_images(exponents, substitutes)
    if values.size == 0:
        return np.zeros((0, nz), dtype=np.int64), sp.csr_matrix((0, exponents.shape[0]))
    if not np.all(np.isfinite(values)):
        from ..errors import PolynomialError

        raise PolynomialError("polynomial coefficients overflowed to inf or NaN")
    owner = np.repeat(np.arange(exponents.shape[0]), np.diff(ptr))
    result_exponents, inverse = unique_rows(stacked)
    matrix = sp.csr_matrix(
        (values, (inverse, owner)), shape=(result_exponents.shape[0], exponents.shape[0])
    )
    return result_exponents, matrix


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

