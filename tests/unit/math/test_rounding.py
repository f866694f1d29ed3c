"""Printed bounds are rounded in their safe direction (issue 19 item 1, SPEC section 5)."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from netbarrier.enums import BoundSide
from netbarrier.math.rounding import format_bound

PROBABILITIES = st.floats(min_value=0.0, max_value=1.0, exclude_min=True, exclude_max=True, allow_subnormal=True)


@settings(max_examples=400, deadline=None)
@given(PROBABILITIES, st.integers(min_value=1, max_value=17))
def test_safety_prints_at_most_the_value_and_failure_at_least(value, digits):
    lower, upper = format_bound(value, "lower", digits), format_bound(value, BoundSide.UPPER, digits)
    assert float(lower) <= value <= float(upper)  # both parse back, each on its side
    assert lower != "1" and upper != "0"          # below 1 never prints as 1, above 0 never as 0
    for text in (lower, upper):
        figures = text.split("e")[0].replace("-", "").replace(".", "").lstrip("0")
        assert len(figures) <= digits


def test_hand_checked_values():
    assert format_bound(0.9999998600263726, "lower", 6) == "0.999999"
    assert format_bound(0.9999998600263726, "lower", 8) == "0.99999986"
    assert format_bound(1.3997362740809007e-07, "upper", 6) == "1.39974e-07"
    assert format_bound(1.3997362740809007e-07, "lower", 3) == "1.39e-07"
    assert format_bound(0.12876, "upper", 4) == "0.1288" and format_bound(0.12876, "lower", 4) == "0.1287"
    assert format_bound(0.5, "upper", 6) == "0.5" and format_bound(0.25, "lower", 1) == "0.2"
    assert format_bound(1 - 1e-16, "lower", 17) == "0.99999999999999988"  # 0.999999999999999888977...; floor
    assert format_bound(1e-300, "lower", 2) == "1e-300" and format_bound(1e-300, "upper", 2) == "1.1e-300"  # 1e-300 is 1.00000000000000002e-300
    assert format_bound(123456.0, "upper", 3) == "1.24e+05"
    assert format_bound(0.0, "upper") == "0" and format_bound(1.0, "lower") == "1"
    assert format_bound(math.inf, "upper") == "inf"


@pytest.mark.parametrize("bad", [0, 18, 2.0, True])
def test_a_bad_digit_count_is_refused(bad):
    with pytest.raises(ValueError, match="digits"):
        format_bound(0.5, "upper", bad)


def test_a_bad_side_is_refused():
    with pytest.raises(ValueError, match="side"):
        format_bound(0.5, "up")
