"""Expectation over independent noise variables, computed exactly from moments.

``expectation(p, noise_variables, moments)`` replaces every noise monomial
``s^beta`` of ``p`` by ``E[s^beta]``:

.. math::  E_s\\Big[\\sum_t c_t\\, z^{a_t} s^{\\beta_t}\\Big] = \\sum_t c_t\\, E[s^{\\beta_t}]\\, z^{a_t}

``moments`` is a callable taking an integer array of multi-indices (rows, one
column per noise variable, in the order given) and returning ``E[s^beta]`` per
row.  Works for numeric and parametric polynomials alike.
"""

from __future__ import annotations

from math import comb
from typing import Callable, Sequence

import numpy as np

from ..errors import PolynomialError
from .parametric import ParametricPolynomial
from .polynomial import Polynomial

MomentFunction = Callable[[np.ndarray], np.ndarray]


def gaussian_univariate_moment(order: int, mean: float, std: float) -> float:
    """``E[s^order]`` for ``s ~ N(mean, std^2)``.

    .. math::  E[s^k] = \\sum_{i=0}^{\\lfloor k/2 \\rfloor} \\binom{k}{2i} \\mu^{k-2i} \\sigma^{2i} (2i-1)!!
    """
    if order < 0:
        raise PolynomialError(f"moment order must be non-negative, got {order}")
    total = 0.0
    double_factorial = 1.0  # (2i-1)!!, with (-1)!! = 1
    for i in range(order // 2 + 1):
        if i > 0:
            double_factorial *= 2 * i - 1
        total += comb(order, 2 * i) * mean ** (order - 2 * i) * std ** (2 * i) * double_factorial
    return total


def independent_moments(univariate: Sequence[Callable[[int], float]]) -> MomentFunction:
    """Joint moments of independent variables from one univariate function each."""

    def moments(multi_indices: np.ndarray) -> np.ndarray:
        multi_indices = np.asarray(multi_indices, dtype=np.int64)
        if multi_indices.ndim != 2 or multi_indices.shape[1] != len(univariate):
            raise PolynomialError(
                f"moment query must have {len(univariate)} columns, got shape {multi_indices.shape}"
            )
        out = np.ones(multi_indices.shape[0])
        for j, fn in enumerate(univariate):
            column = multi_indices[:, j]
            table = np.array([fn(k) for k in range(int(column.max(initial=0)) + 1)])
            out *= table[column]
        return out

    return moments


def gaussian_moments(mean, std) -> MomentFunction:
    """Moments of independent Gaussians ``s_j ~ N(mean[j], std[j]^2)``."""
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    std = np.atleast_1d(np.asarray(std, dtype=float))
    if mean.shape != std.shape:
        raise PolynomialError(f"mean has shape {mean.shape} but std has shape {std.shape}")
    if np.any(std < 0) or not np.all(np.isfinite(std)) or not np.all(np.isfinite(mean)):
        raise PolynomialError("Gaussian standard deviations must be finite and >= 0")
    return independent_moments(
        [lambda k, m=m, s=s: gaussian_univariate_moment(k, m, s) for m, s in zip(mean, std)]
    )


def expectation(poly, noise_variables: Sequence[str], moments: MomentFunction):
    """Expectation of ``poly`` over the named noise variables (see module doc).

    ``noise_variables`` are variable names of ``poly`` (a single name is accepted), ``moments`` the
    :data:`MomentFunction` of their joint law, taking multi-indices with one column per noise
    variable in that order.  Returns a polynomial of ``poly``'s kind over its other variables."""
    if isinstance(noise_variables, str):
        noise_variables = (noise_variables,)
    noise_variables = tuple(noise_variables)
    unknown = [v for v in noise_variables if v not in poly.variables]
    if unknown:
        raise PolynomialError(f"noise variables {unknown} are not variables of the polynomial {list(poly.variables)}")
    noise_cols = [poly.variables.index(v) for v in noise_variables]
    rest_cols = [j for j in range(poly.nvars) if j not in noise_cols]
    rest_vars = tuple(poly.variables[j] for j in rest_cols)
    values = np.asarray(moments(poly.exponents[:, noise_cols]), dtype=float).reshape(-1)
    if values.shape[0] != poly.nterms or not np.all(np.isfinite(values)):
        raise PolynomialError("moment function must return one finite value per multi-index")
    exps = poly.exponents[:, rest_cols]
    if isinstance(poly, ParametricPolynomial):
        lin = poly.linear.copy()
        lin.data = lin.data * np.repeat(values, np.diff(lin.indptr))
        return ParametricPolynomial._make(rest_vars, exps, poly.constant * values, lin)
    if isinstance(poly, Polynomial):
        return Polynomial._merged(rest_vars, exps, poly.coefficients * values)
    raise PolynomialError(f"expectation needs a polynomial, got {type(poly).__name__}")
