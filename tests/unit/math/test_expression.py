"""Expression trees and their enclosures (SPEC 2.5.3): every function's enclosure holds the value at random
points of random boxes (near the domain edges too), the exact (validation) enclosure lies inside the float
one, the float evaluation, composition, derivatives and the printed text round-trip."""

import math

import numpy as np
import pytest
from flint import arb, ctx
from hypothesis import given, settings, strategies as st

from netbarrier.interfaces.functions import parse_expression
from netbarrier.math import Polynomial
from netbarrier.math.enclosure import domain_violation, enclose, enclose_exact
from netbarrier.math.expression import Expression, as_expression, call

X = Expression(("x", "y"), ("var", 0))
Y = Expression(("x", "y"), ("var", 1))
ONE_ARG = ["sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "atan", "abs"]
ARB = {"sin": arb.sin, "cos": arb.cos, "tan": arb.tan, "exp": arb.exp, "log": arb.log, "sqrt": arb.sqrt,
       "tanh": arb.tanh, "atan": arb.atan, "abs": abs}


def _box(name, draw_lo, width):
    """A box for ``name`` near its domain edge when it has one."""
    if name in ("log", "sqrt"):
        return draw_lo, draw_lo + width
    if name == "exp":
        return draw_lo * 50, draw_lo * 50 + width
    return draw_lo * 20, draw_lo * 20 + width


@settings(max_examples=300, deadline=None)
@given(name=st.sampled_from(ONE_ARG),
       lo=st.one_of(st.floats(0, 10), st.sampled_from([0.0, 5e-324, 1e-300, 1e-12, math.pi / 2, -math.pi / 2,
                                                       math.pi, 1.5707963267948966])),
       width=st.one_of(st.floats(0, 8), st.sampled_from([0.0, 1e-15, math.pi, 2 * math.pi])),
       sign=st.sampled_from([1, -1]), u=st.lists(st.floats(0, 1), min_size=8, max_size=8))
def test_each_function_encloses_its_values_on_random_boxes(name, lo, width, sign, u):
    a, b = _box(name, lo, width)
    if sign < 0 and name not in ("log", "sqrt"):
        a, b = -b, -a
    e = Expression(("x",), ("call", name, (("var", 0),)))
    e_lo, e_hi = enclose(e, np.array([[a]]), np.array([[b]]))
    points = np.clip(np.array([a, b] + [a + t * (b - a) for t in u]), a, b)  # inside the box
    values = e.evaluate(points.reshape(-1, 1))
    exact = enclose_exact(e, [(a, b)])
    if np.isnan(e_lo[0]):  # outside the domain (log at 0, tan across a pole): so says the exact one
        assert exact is None or name == "tan"
        return
    assert exact is not None and e_lo[0] <= exact[0] and exact[1] <= e_hi[0]  # the validation's premise
    ctx.prec = 128
    for p, v in zip(points, values):
        true = ARB[name](arb(float(p)))
        assert e_lo[0] <= float(true.mid()) <= e_hi[0], (name, a, b, p)
        if np.isfinite(v):  # the float value, within its own rounding (a few ulps)
            slack = 4 * np.spacing(abs(v)) + 1e-300
            assert e_lo[0] - slack <= v <= e_hi[0] + slack


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(["min", "max", "piecewise"]), box=st.lists(st.floats(-5, 5), min_size=4, max_size=4),
       u=st.lists(st.floats(0, 1), min_size=12, max_size=12))
def test_min_max_piecewise_enclose_their_values(name, box, u):
    xl, xh = sorted(box[:2])
    yl, yh = sorted(box[2:])
    args = (("var", 0), ("var", 1)) if name != "piecewise" else \
        (("add", ("var", 0), ("neg", ("var", 1))), ("call", "sin", (("var", 0),)), ("pow", ("var", 1), 2))
    e = Expression(("x", "y"), ("call", name, args))
    lo, hi = enclose(e, np.array([[xl, yl]]), np.array([[xh, yh]]))
    exact = enclose_exact(e, [(xl, xh), (yl, yh)])
    assert lo[0] <= exact[0] and exact[1] <= hi[0]
    pts = np.clip(np.array([[xl + s * (xh - xl), yl + t * (yh - yl)] for s, t in zip(u[::2], u[1::2])]), [xl, yl],
                  [xh, yh])
    values = e.evaluate(pts)
    slack = 4 * np.spacing(np.abs(values)) + 1e-300
    assert np.all(lo[0] - slack <= values) and np.all(values <= hi[0] + slack)


LEAVES = st.sampled_from([("var", 0), ("var", 1), ("const", 0.5), ("const", -1.25), ("const", 3.0)])


def _grow(children):
    unary = st.tuples(st.sampled_from(["sin", "cos", "tanh", "atan", "abs", "exp"]), children).map(
        lambda t: ("call", t[0], (t[1],)))
    binary = st.tuples(st.sampled_from(["add", "mul"]), children, children).map(lambda t: t)
    minmax = st.tuples(st.sampled_from(["min", "max"]), children, children).map(lambda t: ("call", t[0], t[1:]))
    safe = children.map(lambda c: ("call", "sqrt", (("add", ("pow", c, 2), ("const", 0.25)),)))
    logs = children.map(lambda c: ("call", "log", (("add", ("call", "exp", (c,)), ("const", 1.0)),)))
    return st.one_of(unary, binary, minmax, safe, logs, children.map(lambda c: ("neg", c)),
                     children.map(lambda c: ("pow", c, 3)),
                     st.tuples(children, children, children).map(lambda t: ("call", "piecewise", t)))


TREES = st.recursive(LEAVES, _grow, max_leaves=8)


@settings(max_examples=150, deadline=None)
@given(tree=TREES, box=st.lists(st.floats(-2, 2), min_size=4, max_size=4),
       u=st.lists(st.floats(0, 1), min_size=16, max_size=16))
def test_random_trees_enclose_their_values(tree, box, u):
    e = Expression(("x", "y"), tree)
    xl, xh = sorted(box[:2])
    yl, yh = sorted(box[2:])
    lo, hi = enclose(e, np.array([[xl, yl]]), np.array([[xh, yh]]))
    if not np.isfinite(lo[0]) or not np.isfinite(hi[0]):
        return  # an overflow: (-inf, inf) is an enclosure too
    exact = enclose_exact(e, [(xl, xh), (yl, yh)])
    assert exact is not None and lo[0] <= exact[0] and exact[1] <= hi[0]
    pts = np.clip(np.array([[xl + s * (xh - xl), yl + t * (yh - yl)] for s, t in zip(u[::2], u[1::2])]), [xl, yl],
                  [xh, yh])
    values = e.evaluate(pts)
    slack = 1e-9 * (1 + np.abs(values))  # the float evaluation's own rounding through the tree
    assert np.all(lo[0] - slack <= values) and np.all(values <= hi[0] + slack)


def test_vectorised_enclosure_of_ten_thousand_cells_is_fast_and_tight():
    import time

    e = parse_expression("0.5*sin(x + 0.1*y) + cos(y)*max(-1, min(1, x))", ("x", "y"))
    edges = np.linspace(-3, 3, 101)
    lo = np.array([[a, b] for a in edges[:-1] for b in edges[:-1]])
    hi = lo + 0.06
    start = time.perf_counter()
    e_lo, e_hi = enclose(e, lo, hi)
    assert time.perf_counter() - start < 2.0
    centre = e.evaluate((lo + hi) / 2)
    assert np.all(e_lo <= centre) and np.all(centre <= e_hi)
    assert np.max(e_hi - e_lo) < 0.25  # a cell of width 0.06: the extension is not much wider


def test_sin_over_a_period_is_minus_one_to_one_and_tan_across_a_pole_is_undefined():
    s = parse_expression("sin(x)", ("x",))
    lo, hi = enclose(s, np.array([[0.0], [1.0], [3.0]]), np.array([[2 * math.pi], [2.0], [3.5]]))
    assert (lo[0], hi[0]) == (-1.0, 1.0)
    assert hi[1] == 1.0 and lo[1] == pytest.approx(math.sin(1.0)) and lo[1] <= math.sin(1.0)
    assert lo[2] <= math.sin(3.5) and hi[2] >= math.sin(3.0) and hi[2] < 0.15
    t = parse_expression("tan(x)", ("x",))
    assert np.isnan(enclose(t, np.array([[1.0]]), np.array([[2.0]]))[0][0])
    assert "pole" in domain_violation(t, [1.0], [2.0])


def test_expressions_compose_differentiate_and_print_back():
    e = parse_expression("sin(x)*y + piecewise(x - 1, x^2, -x) + sqrt(y^2 + 1) + abs(x)^1.5", ("x", "y"))
    pts = np.array([[0.3, -1.2], [1.7, 0.4], [-2.0, 2.5]])
    x, y = pts[:, 0], pts[:, 1]
    expected = np.sin(x) * y + np.where(x >= 1, x ** 2, -x) + np.sqrt(y ** 2 + 1) + np.abs(x) ** 1.5
    assert np.allclose(e.evaluate(pts), expected, rtol=1e-14)
    again = parse_expression(str(e), ("x", "y"))  # the printed text parses back to the same function
    assert np.allclose(again.evaluate(pts), expected, rtol=1e-14)
    h = 1e-6
    for j, name in enumerate(("x", "y")):
        step = np.zeros(2)
        step[j] = h
        numeric = (e.evaluate(pts + step) - e.evaluate(pts - step)) / (2 * h)
        assert np.allclose(e.diff(name).evaluate(pts), numeric, rtol=1e-6, atol=1e-6)
    # composition with polynomials: x -> x + y, y -> 2
    p = Polynomial.variable("x", ("x", "y")) + Polynomial.variable("y", ("x", "y"))
    c = e.compose({"x": p, "y": Polynomial.constant(2.0, ("x", "y"))})
    assert np.allclose(c.evaluate(pts), e.evaluate(np.stack([x + y, np.full(3, 2.0)], axis=1)), rtol=1e-14)
    assert np.allclose(as_expression(p, ("x", "y")).evaluate(pts), x + y)


def test_polynomial_text_parses_to_the_polynomial_bit_for_bit():
    from netbarrier.interfaces.expressions import parse_polynomial

    for text in ["x - y + 0.1*x*y", "(x + 2*y)^3/7", "-x^2 + 1e-3", "2*(x - 0.5)*(y + 0.25)", "x/(2/3)", "y/2^2"]:
        a, b = parse_expression(text, ("x", "y")), parse_polynomial(text, ("x", "y"))
        assert isinstance(a, Polynomial) and a.equals(b) and np.array_equal(a.coefficients, b.coefficients)
    assert isinstance(parse_expression("x/y", ("x", "y")), Expression)
    assert isinstance(parse_expression("max(x, y)", ("x", "y")), Expression)
    assert call("sin", ("var", 0)) == ("call", "sin", (("var", 0),))
