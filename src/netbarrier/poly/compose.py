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

from .monomials import monomials_up_to, unique_rows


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


def composition_matrix(exponents: np.ndarray, substitutes) -> tuple[np.ndarray, sp.csr_matrix]:
    """Exponents ``U`` of the composed polynomial and the map ``M`` (see module doc)."""
    images = monomial_images(exponents, substitutes)
    nz = substitutes[0].nvars if substitutes else 0
    counts = np.array([img.nterms for img in images], dtype=np.int64)
    if counts.sum() == 0:
        return np.zeros((0, nz), dtype=np.int64), sp.csr_matrix((0, exponents.shape[0]))
    stacked = np.vstack([img.exponents for img in images])
    values = np.concatenate([img.coefficients for img in images])
    owner = np.repeat(np.arange(len(images)), counts)
    result_exponents, inverse = unique_rows(stacked)
    matrix = sp.csr_matrix(
        (values, (inverse, owner)), shape=(result_exponents.shape[0], exponents.shape[0])
    )
    return result_exponents, matrix


def affine_scaling_matrix(exponents: np.ndarray, shift, scale) -> tuple[np.ndarray, sp.csr_matrix]:
    """:func:`composition_matrix` for the separable map ``z_j = shift_j + scale_j * t_j``.

    Each monomial expands binomially,
    ``prod_j (s_j + h_j t_j)^{e_j} = sum_{k <= e} prod_j C(e_j, k_j) s_j^{e_j - k_j} h_j^{k_j} t^k``,
    so the map is built in one vectorised pass over all pairs ``k <= e``.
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

