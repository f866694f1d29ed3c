"""The sound union is summed exactly and rounded up: the bound handed out is never below the exact sum."""

from fractions import Fraction

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from netbarrier.theory.composition import LocalConstants, compose_sound_union


def constants(gamma, psi, lam=1.0):
    return LocalConstants(initial_level=gamma, unsafe_level=lam, decay_sum=1.0, gain_sum=0.0, offset_sum=psi,
                          alpha=0.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 1e-2), st.floats(0, 1e-4), st.floats(0.5, 2.0), st.integers(1, 10_000)),
                min_size=1, max_size=6), st.integers(1, 100))
def test_the_union_is_at_least_the_exact_sum_and_safety_at_most_its_complement(locals_, horizon):
    g = compose_sound_union([(constants(a, b, c), n) for a, b, c, n in locals_], horizon)
    exact = sum((n * (Fraction(a) + Fraction(b) * horizon) / Fraction(c) for a, b, c, n in locals_), Fraction(0))
    assert Fraction(g.delta) >= min(exact, Fraction(1))
    ulp = Fraction(g.delta) * Fraction(1, 2**51) + Fraction(5e-324)  # relative, or one subnormal step
    assert Fraction(g.delta) - min(exact, Fraction(1)) <= ulp  # rounded up by one ulp at most
    assert (g.status.value == "verified") == (exact < 1)
    if exact < 1:
        assert Fraction(g.safety_probability_lower_bound) <= 1 - exact


def test_a_sum_just_below_one_in_floats_is_not_verified():
    # ten certificates of 0.1: the float sum in order gives 0.9999999999999999 < 1, the exact sum is above 1
    g = compose_sound_union([(constants(0.1, 0.0), 1)] * 10, 1)
    assert sum([0.1] * 10) < 1 and g.status.value == "no-useful-bound" and g.delta == 1.0


def test_beyond_the_exact_rows_the_directed_float_sum_is_still_above_the_exact_sum(monkeypatch):
    from netbarrier.theory import composition

    rng = __import__("numpy").random.default_rng(3)
    locals_ = [(constants(float(a), float(b)), int(n)) for a, b, n in
               zip(rng.uniform(0, 1e-4, 50), rng.uniform(0, 1e-6, 50), rng.integers(1, 100, 50))]
    exact = compose_sound_union(locals_, 10)
    monkeypatch.setattr(composition, "EXACT_UNION_ROWS", 10)  # 50 distinct rows: the float path
    directed = compose_sound_union(locals_, 10)
    truth = sum((n * (Fraction(c.initial_level) + Fraction(c.offset_sum) * 10) for c, n in locals_), Fraction(0))
    assert Fraction(exact.delta) >= truth and Fraction(directed.delta) >= Fraction(exact.delta)
    assert directed.delta - exact.delta <= 1e-15 * exact.delta + 1e-300
