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

from .monomials import unique_rows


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
