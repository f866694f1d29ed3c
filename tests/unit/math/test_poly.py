"""Polynomial algebra against sympy as an oracle, plus bad input."""

import numpy as np
import pytest
import sympy
from hypothesis import given, settings, strategies as st

from netbarrier import Polynomial, PolynomialError, VariableMismatchError, variables
from netbarrier.errors import PolynomialTypeError
from netbarrier.math import monomials_up_to

NAMES = ("x", "y", "z")
SYMS = sympy.symbols(NAMES)


def to_sympy(p: Polynomial):
    syms = sympy.symbols(p.variables)
    return sympy.expand(sum(sympy.Rational(c) * sympy.Mul(*[s**e for s, e in zip(syms, row)])
                            for row, c in p.terms().items()))


def from_sympy(expr, names=NAMES):
    poly = sympy.Poly(sympy.expand(expr), *sympy.symbols(names))
    return {tuple(m): float(c) for m, c in zip(poly.monoms(), poly.coeffs())}


def same(p: Polynomial, expr, rtol=1e-9):
    ref = {k: v for k, v in from_sympy(expr, p.variables).items() if v != 0}
    got = p.terms()
    assert set(k for k, v in ref.items() if v != 0) == set(got), (ref, got)
    for k, v in ref.items():
        assert got[k] == pytest.approx(v, rel=rtol, abs=1e-9)


small_ints = st.integers(min_value=-5, max_value=5)
terms = st.dictionaries(st.tuples(*[st.integers(0, 3)] * 3), small_ints, max_size=6)


@st.composite
def polys(draw):
    return Polynomial.from_terms(NAMES, {k: float(v) for k, v in draw(terms).items()})


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(polys(), polys())
def test_add_mul_match_sympy(p, q):
    same(p + q, to_sympy(p) + to_sympy(q))
    same(p - q, to_sympy(p) - to_sympy(q))
    same(p * q, to_sympy(p) * to_sympy(q))
    same(2.5 * p - 1, 2.5 * to_sympy(p) - 1)


@settings(max_examples=30, deadline=None)
@given(polys(), st.integers(0, 4))
def test_power_matches_sympy(p, k):
    same(p**k, to_sympy(p) ** k)


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(polys(), polys(), polys(), polys())
def test_composition_matches_sympy(p, a, b, c):
    composed = p.compose([a, b, c])
    expr = to_sympy(p).subs({SYMS[0]: to_sympy(a), SYMS[1]: to_sympy(b), SYMS[2]: to_sympy(c)}, simultaneous=True)
    same(composed, expr, rtol=1e-8)


@settings(max_examples=40, deadline=None)
@given(polys(), st.lists(st.sampled_from(("x", "y", "z", "w", None)), min_size=3, max_size=3))
def test_renaming_composition_matches_sympy(p, images):
    """Substitutes that are single variables or zero take the renaming fast path; sympy is the oracle."""
    space = ("x", "y", "z", "w")
    subs = [Polynomial.zero(space) if v is None else Polynomial.variable(v, space) for v in images]
    composed = p.compose(subs)
    mapping = {SYMS[k]: 0 if v is None else sympy.Symbol(v) for k, v in enumerate(images)}
    same(composed, to_sympy(p).subs(mapping, simultaneous=True), rtol=0)


@settings(max_examples=40, deadline=None)
@given(polys(), st.floats(-1e6, 1e6, allow_nan=False))
def test_json_round_trip_is_exact(p, scale):
    import json

    q = scale * p + 1.0 / 3.0
    back = Polynomial.from_json(json.loads(json.dumps(q.to_json())))
    assert back.variables == q.variables and np.array_equal(back.exponents, q.exponents)
    assert np.array_equal(back.coefficients, q.coefficients)  # bit for bit, not approximately


@settings(max_examples=40, deadline=None)
@given(polys())
def test_derivative_matches_sympy(p):
    for name, sym in zip(NAMES, SYMS):
        same(p.diff(name), sympy.diff(to_sympy(p), sym))


def test_canonical_order_is_graded_lex():
    x, y = variables(("x", "y"))
    p = y**2 + x**2 + x * y + x + y + 1
    assert p.exponents.tolist() == [[0, 0], [0, 1], [1, 0], [0, 2], [1, 1], [2, 0]]
    assert (x + y - x).terms() == {(0, 1): 1.0}  # zero terms are dropped


def test_evaluation_against_direct_formula(rng):
    x, y, z = variables(NAMES)
    p = 3 * x**2 * y - 2 * z**3 + x * y * z + 0.5
    pts = rng.normal(size=(50, 3))
    direct = 3 * pts[:, 0] ** 2 * pts[:, 1] - 2 * pts[:, 2] ** 3 + pts[:, 0] * pts[:, 1] * pts[:, 2] + 0.5
    np.testing.assert_allclose(p.evaluate(pts), direct, rtol=1e-13)
    assert p.evaluate({"x": 1.0, "y": 2.0, "z": 0.0}) == pytest.approx(6.5)
    assert p(np.array([1.0, 2.0, 0.0])) == pytest.approx(6.5)


def test_embed_rename_and_degree():
    x, y = variables(("x", "y"))
    p = x**3 * y + y
    q = p.embed(("w", "y", "x"))
    assert q.variables == ("w", "y", "x")
    assert q.evaluate([[7.0, 2.0, 1.0]])[0] == pytest.approx(p.evaluate([[1.0, 2.0]])[0])
    assert p.degree == 4 and p.degree_in("x") == 3 and Polynomial.zero(("x",)).degree == -1
    assert p.rename({"x": "a"}).variables == ("a", "y")


def test_monomial_count():
    assert monomials_up_to(4, 4).shape == (70, 4)
    assert monomials_up_to(6, 2, 2).shape == (21, 6)


def test_bad_input_is_reported():
    x, y = variables(("x", "y"))
    (w,) = variables(("w",))
    with pytest.raises(VariableMismatchError, match="embed"):
        x + w
    with pytest.raises(PolynomialError, match="negative"):
        Polynomial(("x",), [[-1]], [1.0])
    with pytest.raises(PolynomialError, match="non-integer"):
        Polynomial(("x",), np.array([[1.5]]), [1.0])
    with pytest.raises(PolynomialError, match="finite"):
        Polynomial(("x",), [[1]], [np.nan])
    with pytest.raises(PolynomialError, match="distinct"):
        Polynomial(("x", "x"), [[1, 0]], [1.0])
    with pytest.raises(PolynomialError, match="non-negative integer"):
        monomials_up_to(2, -1)
    with pytest.raises(PolynomialError, match="non-negative integers"):
        x ** -1
    with pytest.raises(PolynomialError, match="2 substitutes"):
        (x * y).compose([x])
    with pytest.raises(PolynomialTypeError):
        x / y
    with pytest.raises(PolynomialError, match="shape"):
        x.evaluate(np.zeros((3, 5)))
    assert isinstance(VariableMismatchError("m"), ValueError)


@settings(max_examples=40, deadline=None)
@given(polys(), st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.lists(st.floats(0.1, 3), min_size=3, max_size=3))
def test_rescale_equals_composition(p, shift, scale):
    subs = [s + h * v for s, h, v in zip(shift, scale, variables(NAMES))]
    assert p.rescale(shift, scale).equals(p.compose(subs), atol=1e-9, rtol=1e-12)
