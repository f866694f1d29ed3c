"""Parametric polynomials and exact Gaussian expectations."""

from math import comb

import numpy as np
import pytest

from netbarrier import ParametricPolynomial, expectation, gaussian_moments, variables
from netbarrier.errors import PolynomialTypeError
from netbarrier.math import monomials_up_to


def double_factorial(n):
    return 1 if n <= 0 else n * double_factorial(n - 2)


@pytest.mark.parametrize("k", range(0, 9))
@pytest.mark.parametrize("a,sigma", [(0.0, 1.0), (0.7, 0.3), (-1.5, 2.0)])
def test_gaussian_expectation_closed_form(k, a, sigma):
    (s,) = variables(("s",))
    value = expectation((a + s) ** k, ("s",), gaussian_moments([0.0], [sigma]))
    closed = sum(comb(k, j) * a ** (k - j) * sigma**j * double_factorial(j - 1) for j in range(0, k + 1, 2))
    assert value.constant_term() == pytest.approx(closed, rel=1e-12, abs=1e-12)
    # an independent oracle: Gauss-Hermite quadrature is exact for these degrees
    nodes, weights = np.polynomial.hermite_e.hermegauss(10)
    quad = np.sum(weights * (a + sigma * nodes) ** k) / np.sqrt(2 * np.pi)
    assert value.constant_term() == pytest.approx(quad, rel=1e-10, abs=1e-10)


def test_expectation_keeps_other_variables_and_mean():
    x, s, t = variables(("x", "s", "t"))
    p = (x + s) ** 2 * t + 3 * s * x
    e = expectation(p, ("s", "t"), gaussian_moments([0.5, 2.0], [0.1, 0.2]))
    # E[(x+s)^2] = x^2 + 2*0.5*x + (0.25 + 0.01); E[t] = 2; E[3 s x] = 1.5 x
    ref = 2 * (x**2 + x + 0.26) + 1.5 * x
    assert e.variables == ("x",)
    assert e.equals(ref.embed(("x",)), atol=1e-12)


def test_parametric_composition_matches_numeric(rng):
    space = ("x", "y")
    basis = monomials_up_to(2, 3)
    b = ParametricPolynomial.decision_combination(basis, space, 0)
    x, y = variables(space)
    f = [x - 0.5 * y + 1, 0.3 * x * y + y]
    values = rng.normal(size=basis.shape[0])
    via_param = b.compose(f).with_decisions(values)
    numeric = b.with_decisions(values).compose(f)
    assert via_param.equals(numeric, atol=1e-12)
    times = (b * (x + 2)).with_decisions(values)
    assert times.equals(b.with_decisions(values) * (x + 2), atol=1e-12)
    with pytest.raises(PolynomialTypeError, match="not affine"):
        b * b


def test_parametric_expectation_matches_numeric(rng):
    space = ("x", "s")
    b = ParametricPolynomial.decision_combination(monomials_up_to(2, 4), space, 3)
    values = rng.normal(size=3 + 15)
    moments = gaussian_moments([0.0], [0.4])
    lhs = expectation(b, ("s",), moments).with_decisions(values)
    rhs = expectation(b.with_decisions(values), ("s",), moments)
    assert lhs.equals(rhs, atol=1e-12)
