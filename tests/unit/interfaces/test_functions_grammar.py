"""The grammar with functions (SPEC 2.5.3): every polynomial model stays as it was (each bundled polynomial
example loads to polynomials only, the two non-polynomial examples to expressions); random token strings
parse or raise one one-line error; long sums stay shallow."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from netbarrier.interfaces.expressions import ExpressionError
from netbarrier.interfaces.functions import parse_expression
from netbarrier.interfaces.model_file import load_model
from netbarrier.math import Polynomial
from netbarrier.math.enclosure import enclose
from netbarrier.math.expression import Expression

ROOT = Path(__file__).resolve().parents[3]
NONPOLYNOMIAL = {"pendulum.toml", "unicycles.toml", "patrol_robot_reach.toml"}
EXAMPLES = [pytest.param(p, id=p.name, marks=[pytest.mark.slow] if "heterogeneous" in p.name else [])
            for p in sorted((ROOT / "examples").rglob("*.toml"))]  # 1000 distinct types load in about 1.4 s


@pytest.mark.parametrize("path", EXAMPLES)
def test_a_polynomial_example_loads_to_polynomials_only(path):
    model = load_model(path)
    maps = model.nonpolynomial_maps()
    if path.name in NONPOLYNOMIAL:
        assert maps and all(" = " in m for m in maps)
    else:
        assert maps == []


TOKENS = ["x", "y", "p", "1", "0", "2.5", "1e3", "+", "-", "*", "/", "^", "**", "(", ")", ",", "sin", "cos", "log",
          "sqrt", "min", "max", "piecewise", "abs", "foo", "tan", "exp", " "]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(TOKENS), max_size=30))
def test_random_token_strings_parse_or_raise_one_expression_error(tokens):
    text = "".join(tokens)
    try:
        result = parse_expression(text, ("x", "y"), {"p": 2.0})
    except ExpressionError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(result, (Polynomial, Expression))
    if isinstance(result, Expression):  # it evaluates (nan outside a domain), encloses and prints back
        values = result.evaluate(np.array([[0.3, -0.7], [1.5, 2.0]]))
        assert values.shape == (2,)
        lo, hi = enclose(result, np.array([[0.25, -0.75]]), np.array([[0.35, -0.65]]))
        ok = np.isfinite(values[0]) and np.isfinite(lo[0]) and np.isfinite(hi[0])
        assert not ok or lo[0] - 1e-9 * (1 + abs(values[0])) <= values[0] <= hi[0] + 1e-9 * (1 + abs(values[0]))
        again = parse_expression(str(result), ("x", "y"))
        assert np.allclose(again.evaluate(np.array([[0.3, -0.7]])), values[:1], equal_nan=True, rtol=1e-12)


def test_a_long_sum_with_a_function_is_a_shallow_tree_and_deep_nesting_is_refused():
    e = parse_expression("sin(x)" + "+x" * 4000, ("x", "y"))
    assert e.evaluate(np.array([[0.5, 0.0]]))[0] == pytest.approx(np.sin(0.5) + 2000)
    with pytest.raises(ExpressionError, match="nested more than 64 deep"):
        parse_expression("sin(" * 70 + "x" + ")" * 70, ("x", "y"))


def test_the_range_check_encloses_a_non_polynomial_output_over_x():
    from netbarrier.interfaces.model_file import loads_model

    text = (ROOT / "examples" / "unicycles.toml").read_text()
    assert 'internal_output = ["y"]' in text
    inside = loads_model(text.replace('internal_output = ["y"]', 'internal_output = ["sin(y)"]'), "u.toml")
    assert inside.range_problems() == []  # sin over [-0.4, 0.4] stays in W = [-0.4, 0.4]
    outside = loads_model(text.replace('internal_output = ["y"]', 'internal_output = ["2*sin(y)"]'), "u.toml")
    problems = outside.range_problems()
    assert len(problems) == 2 and "[-0.778837, 0.778837]" in problems[0]  # 2 sin(0.4) = 0.7788...
