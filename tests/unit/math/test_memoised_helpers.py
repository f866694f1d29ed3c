"""Issue 23.2: the memoised helpers of re-validation equal the computation they replace."""

import numpy as np
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from netbarrier.math.monomials import MEMO_MIN_ROWS, grlex_order, monomials_up_to, unique_rows, unique_rows_uncached
from netbarrier.validate.verify import monomial_table


def exponent_matrices(top):
    shapes = st.tuples(st.integers(0, 3 * MEMO_MIN_ROWS), st.integers(1, 6))
    return shapes.flatmap(lambda s: arrays(np.int64, s, elements=st.integers(0, top)))


@settings(max_examples=150, deadline=None)
@given(st.one_of(exponent_matrices(3), exponent_matrices(300)), st.booleans())
def test_unique_rows_equals_the_uncached_computation(exponents, canonical):
    if canonical:  # the already-canonical fast path
        exponents = unique_rows_uncached(exponents)[0]
    expected_unique, expected_inverse = unique_rows_uncached(exponents.copy())
    for _ in range(2):  # a miss, then (from MEMO_MIN_ROWS rows) a hit
        got_unique, got_inverse = unique_rows(exponents.copy())
        assert got_unique.dtype == expected_unique.dtype and np.array_equal(got_unique, expected_unique)
        assert np.array_equal(got_inverse, expected_inverse)
    assert np.array_equal(got_unique[got_inverse], exponents)
    assert np.array_equal(got_unique, got_unique[grlex_order(got_unique)])
    if exponents.shape[0] >= MEMO_MIN_ROWS:
        assert not got_unique.flags.writeable and not got_inverse.flags.writeable  # shared: read-only


def test_a_memoised_result_is_never_another_matrix_s():
    a = np.array(monomials_up_to(3, 3)[::-1])
    b = a.copy()
    b[0, 0] += 256  # the same uint8 bytes as a, not the same matrix
    ua, ub = unique_rows(a)[0], unique_rows(b)[0]
    assert np.array_equal(ua, unique_rows_uncached(a)[0]) and np.array_equal(ub, unique_rows_uncached(b)[0])
    assert not np.array_equal(ua, ub)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 5), st.integers(0, 4), st.integers(1, 60))
def test_the_falsifier_table_equals_direct_evaluation_and_is_reused_only_for_equal_points(seed, n, degree, count):
    rng = np.random.default_rng(seed)
    exps = monomials_up_to(n, degree)
    exps = exps[rng.random(exps.shape[0]) < 0.6]
    pts = rng.normal(size=(count, n)) * 2
    direct = np.prod(pts[None, :, :] ** exps[:, None, :], axis=2)
    table = monomial_table(exps, pts)
    assert table.shape == direct.shape and not table.flags.writeable
    assert np.allclose(table, direct, rtol=1e-12, atol=1e-300)
    again = monomial_table(exps.copy(), pts.copy())  # a hit: the same bits
    assert np.array_equal(again, table)
    moved = pts.copy()
    moved[-1, 0] = np.nextafter(moved[-1, 0], np.inf)
    other = monomial_table(exps, moved)
    assert np.allclose(other, np.prod(moved[None, :, :] ** exps[:, None, :], axis=2), rtol=1e-12, atol=1e-300)
    assert np.array_equal(other[:, :-1], table[:, :-1])


def test_unique_rows_of_other_integer_types_is_not_confused_with_int64():
    a = np.array(monomials_up_to(2, 6)[::-1])
    for dtype in (np.int32, np.int64):
        got = unique_rows(a.astype(dtype))
        assert np.array_equal(got[0], unique_rows_uncached(a.astype(dtype))[0])
