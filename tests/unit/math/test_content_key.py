"""Issue 23: exact content keys (math.memo.content_key) and the numeric composition without a sparse map."""

import enum
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from netbarrier.math.compose import composed_coefficients, composition_matrix
from netbarrier.math.memo import BoundedMemo, Unkeyable, content_key, nbytes
from netbarrier.math.polynomial import Polynomial


class Colour(enum.Enum):
    RED = "red"
    BLUE = "blue"


@dataclass(frozen=True)
class Pair:
    left: object
    right: object


def _same(a, b) -> bool:
    """Equal content, type and bits (the relation content_key must decide)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, float):
        return np.float64(a).tobytes() == np.float64(b).tobytes()
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, Pair):
        return _same(a.left, b.left) and _same(a.right, b.right)
    return a == b


atoms = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.floats(allow_nan=False, width=64),
                  st.sampled_from([0.0, -0.0, 1.0]), st.text(max_size=3), st.sampled_from(list(Colour)),
                  arrays(st.sampled_from([np.int64, np.float64, np.float32, np.uint8]),
                         st.sampled_from([(0,), (2,), (1, 2), (2, 1), (2, 2)]), elements=st.integers(0, 2)))
content = st.recursive(atoms, lambda inner: st.one_of(st.tuples(inner, inner), st.lists(inner, max_size=3),
                                                      st.builds(Pair, inner, inner)), max_leaves=6)


@settings(max_examples=100, deadline=None)
@given(content, content)
def test_equal_keys_exactly_for_equal_content(a, b):
    assert (content_key(a) == content_key(b)) == _same(a, b)
    assert content_key(a) == content_key(a)


def test_keys_separate_what_equality_would_merge():
    assert content_key(0.0) != content_key(-0.0)
    assert content_key(1) != content_key(1.0) != content_key(True)
    assert content_key(("ab", "c")) != content_key(("a", "bc"))
    x = np.arange(6, dtype=np.int64)
    assert content_key(x.reshape(2, 3)) != content_key(x.reshape(3, 2))
    assert content_key(x.astype(np.int32)) != content_key(x)
    m = sp.csr_matrix(np.array([[1.0, 0.0], [3.0, 2.0]]))
    n = m.copy()
    n.data[1] = np.nextafter(2.0, 3.0)
    assert content_key(m) == content_key(m.copy()) and content_key(m) != content_key(n)
    assert content_key(m) != content_key(sp.csr_matrix(m.toarray().T))
    for bad in (object(), np.array([None]), lambda: 0, sp.coo_matrix(m)):
        with pytest.raises(Unkeyable):
            content_key(bad)


def test_nbytes_counts_sparse_matrices_and_the_memo_builds_once():
    m = sp.csr_matrix(np.eye(3))
    assert nbytes(m) == m.data.nbytes + m.indices.nbytes + m.indptr.nbytes
    memo, calls = BoundedMemo(2**20), []
    for _ in range(3):
        assert memo.get(content_key((1, 2.0)), lambda: calls.append(1) or "v") == "v"
    assert calls == [1]


def _substitutes(draw_rng, n, nz):
    names = tuple(f"z{i}" for i in range(nz))
    subs = []
    for _ in range(n):
        k = int(draw_rng.integers(0, 5))
        coefs = draw_rng.standard_normal(k) * draw_rng.choice([1e-3, 1.0, 1e3], k)
        subs.append(Polynomial(names, draw_rng.integers(0, 3, size=(k, nz)), coefs))
    return subs


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 4), st.integers(1, 3))
def test_composed_coefficients_are_the_sparse_product_bit_for_bit(seed, n, nz):
    rng = np.random.default_rng(seed)
    outer = np.unique(rng.integers(0, 4, size=(int(rng.integers(1, 30)), n)), axis=0)
    coefs = rng.standard_normal(outer.shape[0]) * rng.choice([1e-8, 1.0, 1e8], outer.shape[0])
    subs = _substitutes(rng, n, nz)
    exps, matrix = composition_matrix(outer, subs)
    got_exps, got = composed_coefficients(outer, coefs, subs)
    assert np.array_equal(got_exps, exps) and got.tobytes() == (matrix @ coefs).tobytes()
