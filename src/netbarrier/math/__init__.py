"""Polynomial algebra: numeric and parametric polynomials, composition, expectation.

This layer imports no solver.  See :mod:`netbarrier.math.monomials` for the
canonical order and :mod:`netbarrier.math.compose` for substitution.
"""

from .monomials import monomials_up_to
from .moments import expectation, gaussian_moments, gaussian_univariate_moment, independent_moments
from .parametric import ParametricPolynomial
from .polynomial import Polynomial, variables

__all__ = [
    "Polynomial",
    "ParametricPolynomial",
    "variables",
    "monomials_up_to",
    "expectation",
    "gaussian_moments",
    "gaussian_univariate_moment",
    "independent_moments",
]
