"""The nonlinear tube (issue 21 item 6): linearisation + rigorous polynomial remainder, SPEC 2.4's theorem."""

from __future__ import annotations

import numpy as np
import pytest

from netbarrier.certificates import tube
from netbarrier.errors import ModelError
from netbarrier.math import variables
from netbarrier.math.sets import Box, BoxUnion
from netbarrier.models.noise import GaussianNoise
from netbarrier.models.systems import Subsystem, exact_estimator, make_controller
from oracles import first_passage_general


def cubic(a, b, std, L, x0, X=1.0, multiplicative=False):
    """``x+ = a x - b x^3 + s`` (or ``+ x s``), fully observed, unsafe ``|x| >= L`` inside ``X = [-X, X]``."""
    x, u, s, m = variables(("x", "u", "s", "m"))
    noise = x * s if multiplicative else s
    sub = Subsystem("cubic", ("x",), ("u",), (), ("s",), ("m",), (a * x - b * x ** 3 + u + noise,), (x,), (x + m,),
                    Box(("x",), [-X], [X]), Box(("u",), [-1.0], [1.0]), None, Box(("x",), [-x0], [x0]),
                    BoxUnion((Box(("x",), [-X], [-L]), Box(("x",), [L], [X]))),
                    GaussianNoise.from_std([std]), GaussianNoise.from_std([0.0]))
    est = exact_estimator(sub)
    return sub, est, make_controller(sub, est, (0.0 * variables(est.space)[0],))


def poly2(std):
    """A 2-D polynomial loop: ``x1+ = 0.8 x1 + 0.2 x2 - 0.3 x1^3 + s1``, ``x2+ = -0.1 x1 + 0.7 x2 + 0.2 x1 x2 + s2``;
    unsafe outside ``|x1|, |x2| < 0.4``."""
    x1, x2, u, s1, s2, m = variables(("x1", "x2", "u", "s1", "s2", "m"))
    f = (0.8 * x1 + 0.2 * x2 - 0.3 * x1 ** 3 + u + s1, -0.1 * x1 + 0.7 * x2 + 0.2 * x1 * x2 + s2)
    st = ("x1", "x2")
    L = 0.4
    unsafe = BoxUnion((Box(st, [L, -1], [1, 1]), Box(st, [-1, -1], [-L, 1]), Box(st, [-1, L], [1, 1]),
                       Box(st, [-1, -1], [1, -L])))
    sub = Subsystem("poly2", st, ("u",), (), ("s1", "s2"), ("m",), f, (x1,), (x1 + m,), Box(st, [-1, -1], [1, 1]),
                    Box(("u",), [-1.0], [1.0]), None, Box(st, [-0.1, -0.1], [0.1, 0.1]), unsafe,
                    GaussianNoise.from_std([std, std]), GaussianNoise.from_std([0.0]))
    est = exact_estimator(sub)
    return sub, est, make_controller(sub, est, (0.0 * variables(est.space)[0],))


A, B, STD, L, X0, T = 0.9, 0.5, 0.04, 0.3, 0.1, 20
CAP = 3.75  # the cap certify_tube's search picks for this cubic (test_the_search_..., slow)
TIGHTNESS = 10.0  # measured: bound / Nystrom truth = 8.6


def truth():
    starts = np.linspace(-X0, X0, 21)
    return float(np.max(first_passage_general(lambda x: A * x - B * x ** 3, ("gaussian", STD), (-1.0, 1.0),
                                              [(-1.0, -L), (L, 1.0)], T, starts, True)))


def test_a_scalar_cubic_bound_lies_above_the_nystrom_truth_within_the_stated_factor():
    sub, est, ctrl = cubic(A, B, STD, L, X0)
    res = tube.validate_tube(tube.compute_tube(sub, est, ctrl, T, CAP, truncation="nonlinear"), samples=200)
    assert res.verified, res.reason
    exact = truth()
    assert exact <= res.delta <= TIGHTNESS * exact
    assert res.bound().branch.startswith("sum_k m_k erfc")
    assert res.validation["sample_escapes"] == 0 and res.validation["rational"]


@pytest.mark.slow
def test_the_search_of_the_level_cap_gives_the_smallest_tail():
    sub, est, ctrl = cubic(A, B, STD, L, X0)
    res = tube.certify_tube(sub, est, ctrl, T, truncation="nonlinear", samples=100)
    assert res.verified and res.radius == pytest.approx(CAP)
    assert truth() <= res.delta <= TIGHTNESS * truth()
    # SPEC 2.4's per-sample boxes give nothing here (the natural interval extension of the cubic is too loose)
    box = tube.certify_tube(sub, est, ctrl, T, samples=50)
    assert not box.verified or box.delta > 10 * res.delta


def test_a_remainder_that_blows_up_is_a_status_with_a_one_line_reason():
    sub, est, ctrl = cubic(0.5, -3.0, 0.01, 1.5, 0.5, X=2.0)  # x+ = 0.5 x + 3 x^3: the cubic dominates
    res = tube.compute_tube(sub, est, ctrl, 10, 3.0, truncation="nonlinear")
    assert not res.passed and res.status.value == "unverified"
    assert "remainder blows up" in res.failure and "\n" not in res.failure
    assert tube.validate_tube(res).status.value == "unverified"  # no number, no exception
    with pytest.raises(Exception):
        res.delta


def test_a_noise_that_multiplies_the_state_is_refused_naming_the_noise():
    sub, est, ctrl = cubic(A, B, STD, L, X0, multiplicative=True)
    with pytest.raises(ModelError, match="additive Gaussian noise.*'s'"):
        tube.compute_tube(sub, est, ctrl, T, 3.0, truncation="nonlinear")


def test_a_two_dimensional_polynomial_loop_is_sound_against_monte_carlo():
    std, horizon = 0.07, 10
    sub, est, ctrl = poly2(std)
    res = tube.validate_tube(tube.compute_tube(sub, est, ctrl, horizon, 3.0, truncation="nonlinear"), samples=100)
    assert res.verified, res.reason
    rng = np.random.default_rng(7)
    runs = 20000
    worst = 0.0
    for start in ((0.1, 0.1), (0.1, -0.1), (-0.1, 0.1), (-0.1, -0.1)):
        x1, x2 = np.full(runs, start[0]), np.full(runs, start[1])
        failed = np.zeros(runs, bool)
        for _ in range(horizon):
            s1, s2 = rng.standard_normal((2, runs)) * std
            x1, x2 = 0.8 * x1 + 0.2 * x2 - 0.3 * x1 ** 3 + s1, -0.1 * x1 + 0.7 * x2 + 0.2 * x1 * x2 + s2
            failed |= (np.abs(x1) >= 0.4) | (np.abs(x2) >= 0.4)
        worst = max(worst, failed.mean())
    assert 0 < worst <= res.delta + 4 * np.sqrt(res.delta / runs)  # 4 binomial standard deviations
