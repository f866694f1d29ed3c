"""Issue 23.2: the within-run verdict memo (netbarrier.validate.memo)."""

from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from netbarrier.enums import Approach
from netbarrier.validate.memo import VerdictMemo, active_memo, content_digest, remembered, verdict_memo


@dataclass(frozen=True)
class Part:
    name: str
    matrix: np.ndarray
    approach: Approach = Approach.A


CALLS = []


def verdict(part, decisions, claimed):
    """A stand-in for a re-validation: a pure function of its arguments that counts its calls."""
    CALLS.append(1)
    return (part.name, float(np.sum(decisions)), dict(claimed))


@pytest.fixture(autouse=True)
def _fresh():
    CALLS.clear()


def test_the_digest_is_exact_and_typed():
    a = np.array([1.0, 2.0])
    assert content_digest(a) == content_digest(a.copy())
    assert content_digest(0.0) != content_digest(-0.0)
    assert content_digest(1) != content_digest(1.0) != content_digest(True)
    assert content_digest(a) != content_digest(a.astype(np.float32)) != content_digest(a.reshape(2, 1))
    assert content_digest([1.0, 2.0]) != content_digest((1.0, 2.0)) != content_digest(a)
    assert content_digest({"gamma": 1.0, "psi": 2.0}) == content_digest({"psi": 2.0, "gamma": 1.0})
    assert content_digest(Part("x", a)) != content_digest(Part("x", a, Approach.B))
    with pytest.raises(TypeError):
        content_digest(lambda: 0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(allow_nan=False), min_size=1, max_size=20), st.integers(0, 19))
def test_one_changed_decision_changes_the_digest(values, k):
    changed = list(values)
    k %= len(values)
    changed[k] = float(np.nextafter(changed[k], 0.0)) if changed[k] != 0 else 5e-324  # one bit
    assert content_digest(values) == content_digest(list(values))
    assert content_digest(values) != content_digest(changed)


def test_a_hit_only_on_identical_content():
    part, d, claimed = Part("v1", np.eye(2)), np.array([0.5, 0.25]), {"gamma": 0.1, "psi": 0.0, "rho": 0.0}
    with verdict_memo() as memo:
        first = remembered(verdict, part, d, claimed)
        assert remembered(verdict, Part("v1", np.eye(2)), d.copy(), dict(claimed)) is first
        assert len(CALLS) == 1 and memo.hits == 1
        remembered(verdict, replace(part, matrix=2 * np.eye(2)), d, claimed)        # another model part
        remembered(verdict, part, np.array([0.5, np.nextafter(0.25, 1)]), claimed)  # another decision vector
        remembered(verdict, part, d, dict(claimed, gamma=0.2))                      # other claimed constants
        assert len(CALLS) == 4 and memo.misses == 4


def test_the_memo_lives_for_one_run():
    part, d = Part("v1", np.eye(2)), np.zeros(2)
    remembered(verdict, part, d, {})
    remembered(verdict, part, d, {})
    assert len(CALLS) == 2 and active_memo() is None  # no run open: always computed
    with verdict_memo() as outer:
        with verdict_memo() as inner:
            assert inner is outer  # a nested scope shares the run's memo
            remembered(verdict, part, d, {})
        remembered(verdict, part, d, {})
    assert len(CALLS) == 3 and active_memo() is None
    with verdict_memo():
        remembered(verdict, part, d, {})
    assert len(CALLS) == 4


def test_unkeyable_content_and_exceptions_are_never_held():
    def failing(x):
        CALLS.append(1)
        raise ValueError("no")

    with verdict_memo() as memo:
        for _ in range(2):
            remembered(verdict, Part("v", np.eye(1)), np.zeros(1), {"f": object()})
            with pytest.raises(ValueError):
                remembered(failing, 1.0)
        assert len(CALLS) == 4 and len(memo) == 0


def test_the_memo_is_bounded():
    memo = VerdictMemo(capacity=2)
    for key in ("a", "b", "a", "c", "b"):
        memo.get(key, lambda: CALLS.append(1) or key)
    assert len(CALLS) == 4 and len(memo) == 2  # "b" was dropped (least recently used) before it came back
