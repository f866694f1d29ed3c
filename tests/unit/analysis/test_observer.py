"""Estimator design (issue 22 item 2): Kalman candidates and the exact error-contraction certificate."""

from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from netbarrier.analysis import design, observer
from netbarrier.errors import ModelError
from netbarrier.interfaces.model_file import loads_model
from netbarrier.validate.exact import is_positive_definite

ROOT = Path(__file__).resolve().parents[3]
ESTIMATED = (ROOT / "examples" / "acc_platoon_estimated.toml").read_text().replace("count = 1000", "count = 2")

# x+ = a x + u + n, y2 = c x + m: a scalar plant with a Luenberger estimator (gain 0.8)
SCALAR = """
[model]
name = "scalar"
horizon = 10

[types.plant]
states = ["x"]
inputs = ["u"]
process_noise = ["n"]
measurement_noise = ["m"]
parameters = {{ a = {a}, c = {c} }}
dynamics = ["a*x + u + n"]
internal_output = ["x"]
measurement = ["c*x + m"]

[types.plant.sets]
state = {{ lower = [-2.0], upper = [2.0] }}
input = {{ lower = [-1.0], upper = [1.0] }}
initial = {{ lower = [-0.1], upper = [0.1] }}
initial_error = {{ lower = [-0.05], upper = [0.05] }}
unsafe = [{{ lower = [1.9], upper = [2.0] }}]

[types.plant.noise]
process = {{ kind = "gaussian", std = [{sp}] }}
measurement = {{ kind = "gaussian", std = [{sm}] }}

[types.plant.estimator]
kind = "luenberger"
gain = [[0.8]]

[types.plant.controllers]
P = ["-0.5*x_hat"]

[network]
type = "plant"
count = 2
prefix = "p"
topology = "none"

[certificate]
approaches = ["A"]
kinds = ["tube"]
domain = "strict"

[simulation]
runs = 100
seed = 1
"""


def scalar_model(a=1.2, c=1.0, sp=0.02, sm=0.02):
    return loads_model(SCALAR.format(a=a, c=c, sp=sp, sm=sm))


def scalar_kalman(a, c, q, r):
    """By hand: the dual Riccati equation ``P = a^2 P + q - (a c P)^2 / (c^2 P + r)`` is the quadratic
    ``c^2 P^2 + (r - a^2 r - q c^2) P - q r = 0``; its positive root is the steady-state prediction error
    variance and the predictor gain is ``K = a c P / (c^2 P + r)``."""
    lin = r - a * a * r - q * c * c
    P = (-lin + math.sqrt(lin * lin + 4 * c * c * q * r)) / (2 * c * c)
    return P, a * c * P / (c * c * P + r)


@pytest.mark.parametrize("a, c, q, r", [(1.2, 1.0, 4e-4, 4e-4), (0.5, 2.0, 1.0, 3.0), (-1.5, 0.7, 2.0, 0.1),
                                        (1.0, 1.0, 1.0, 1.0)])
def test_scalar_kalman_gain_is_the_closed_form(a, c, q, r):
    P, K = scalar_kalman(a, c, q, r)
    assert abs(P - (a * a * P + q - (a * c * P) ** 2 / (c * c * P + r))) < 1e-12 * max(1.0, P)  # it solves it
    gain = observer.kalman_observer_gain([[a]], [[c]], [[q]], [[r]])
    assert gain.shape == (1, 1) and gain[0, 0] == pytest.approx(K, rel=1e-9)
    assert abs(a - gain[0, 0] * c) < 1  # the error dynamics of the Kalman gain are stable
    # a = c = q = r = 1: P = golden ratio, K = 1/golden ratio
    if (a, c, q, r) == (1.0, 1.0, 1.0, 1.0):
        assert gain[0, 0] == pytest.approx(2 / (1 + math.sqrt(5)), rel=1e-12)


def test_candidates_of_the_model_are_the_weighted_closed_forms():
    sub, _ = scalar_model(a=1.2, c=2.0, sp=0.02, sm=0.03).subsystem("plant", ())
    gains = observer.observer_candidates(sub, weights=(0.1, 1.0, 10.0))
    assert len(gains) == 3
    for w, gain in zip((0.1, 1.0, 10.0), gains):  # process covariance weighted by w, measurement kept
        assert gain[0, 0] == pytest.approx(scalar_kalman(1.2, 2.0, w * 0.02 ** 2, 0.03 ** 2)[1], rel=1e-9)
    # trusting the process model less moves the gain towards the deadbeat a / c = 0.6
    assert abs(gains[2][0, 0] - 0.6) < abs(gains[0][0, 0] - 0.6)


def test_error_matrix_is_exact_and_refuses_what_it_cannot_certify():
    sub, est = scalar_model(a=1.2).subsystem("plant", ())
    (row,) = observer.error_matrix(sub, est.gain)
    assert row == [Fraction(1.2) - Fraction(0.8)]  # the floats as the rationals they are, no rounding
    with pytest.raises(ModelError, match="1x1"):
        observer.error_matrix(sub, [[0.8, 0.1]])
    with pytest.raises(ModelError, match="non-finite"):
        observer.error_matrix(sub, [[math.nan]])
    cubic = loads_model(SCALAR.format(a=1.2, c=1.0, sp=0.02, sm=0.02).replace('"a*x + u + n"', '"a*x - 0.1*x^3 + u + n"'))
    refused = observer.observer_contraction(cubic.subsystem("plant", ())[0], [[0.8]])
    assert not refused.verified and "not linear" in refused.reason


def _leading_minors_positive(S) -> bool:
    """Sylvester's criterion for a 2x2 or 1x1 rational matrix, computed here independently."""
    if len(S) == 1:
        return S[0][0] > 0
    return S[0][0] > 0 and S[0][0] * S[1][1] - S[0][1] * S[1][0] > 0 and S[0][1] == S[1][0]


def test_the_exact_check_accepts_a_stable_nonnormal_matrix_with_a_valid_certificate():
    # spectral radius 1/2, but the 2-norm is about 10: a contraction only in a weighted norm
    M = [[Fraction(1, 2), Fraction(10)], [Fraction(0), Fraction(1, 2)]]
    result = observer.certify_error_contraction(M)
    assert result.verified and 0.5 < result.factor < 1 and result.spectral_radius == pytest.approx(0.5)
    P = [list(row) for row in result.lyapunov]
    t = Fraction(str(result.factor))  # the certified decimal
    MPM = [[sum(M[k][i] * P[k][l] * M[l][j] for k in range(2) for l in range(2)) for j in range(2)] for i in range(2)]
    assert _leading_minors_positive(P)
    assert _leading_minors_positive([[t * t * P[i][j] - MPM[i][j] for j in range(2)] for i in range(2)])


@pytest.mark.parametrize("matrix, words", [
    ([[Fraction(1)]], "not stable"),  # a marginal integrator
    ([[Fraction(-101, 100)]], "not stable"),
    ([[Fraction(0), Fraction(-1)], [Fraction(1), Fraction(0)]], "not stable"),  # a rotation: |lambda| = 1
    ([[Fraction(1, 2), Fraction(0)], [Fraction(3), Fraction(11, 10)]], "not stable"),
])
def test_the_exact_check_rejects_unstable_error_dynamics(matrix, words):
    result = observer.certify_error_contraction(matrix)
    assert not result.verified and words in result.reason and result.factor is None


def test_an_almost_marginal_matrix_is_certified_just_below_one():
    result = observer.certify_error_contraction([[Fraction(999999, 1000000)]])
    assert result.verified and 0.999999 < result.factor < 1


def test_positive_definiteness_is_decided_exactly():
    assert is_positive_definite([[2, 1], [1, 2]])
    assert not is_positive_definite([[1, 2], [2, 1]])  # indefinite
    assert not is_positive_definite([[1, 0], [0, 0]])  # only semidefinite
    assert not is_positive_definite([[2, 1], [Fraction(1) + Fraction(1, 10**30), 2]])  # not symmetric exactly
    eps = Fraction(1, 10**40)
    assert is_positive_definite([[1, 1], [1, 1 + eps]]) and not is_positive_definite([[1, 1], [1, 1 - eps]])


def test_the_published_platoon_gain_is_certified_and_bad_gains_are_rejected():
    model = loads_model(ESTIMATED)
    sub, est = model.subsystem("vehicle", ())
    good = observer.observer_contraction(sub, est.gain)
    # A - K C = [[-0.7, -1], [0.72, 1]]: trace 0.3, determinant 0.02, eigenvalues 0.1 and 0.2
    assert good.verified and good.spectral_radius == pytest.approx(0.2) and 0.2 < good.factor < 1
    for gain in ([[0.0], [0.0]], [[3.0], [0.0]]):  # open loop (a double eigenvalue 1) and an overshooting gain
        bad = observer.observer_contraction(sub, gain)
        assert not bad.verified and "not stable" in bad.reason
    # the design's judge rejects an unstable gain before any tube, with the reason
    estimators, contraction = design.estimators_with_gain(model, model.distinct_keys(), [[0.0], [0.0]])
    assert estimators == {} and not contraction.verified
    estimators, contraction = design.estimators_with_gain(model, model.distinct_keys(), [[1.5], [-0.5]])
    (est2,) = estimators.values()
    assert contraction.verified and est2.gain.tolist() == [[1.5], [-0.5]] and est2.measurements == est.measurements


@pytest.mark.slow
def test_design_with_the_estimator_certifies_every_gain_it_returns():
    model = scalar_model(a=1.2, sp=0.05, sm=0.05)
    result = design.design_network(model, "P", budget=4, seconds_per_type=10, lmi=False, input_weights=(0.3, 3.0),
                                   estimator=True)
    (t,) = result.designs
    assert [c.stage for c in t.candidates] == ["published", "convex", "kalman", "local"]
    assert t.model_gain.tolist() == [[0.8]]
    assert all(c.estimator_gain is not None for c in t.candidates)
    assert t.candidates[0].estimator_gain.tolist() == [[0.8]]  # the non-estimator stages keep the model's gain
    assert t.best.score.log_bound == min(c.score.log_bound for c in t.candidates)
    (key,) = model.distinct_keys()
    chosen = result.estimators[key]
    assert np.array_equal(chosen.gain, t.best.estimator_gain) and result.contractions[key].verified
    assert abs(1.2 - chosen.gain[0, 0]) < result.contractions[key].factor < 1  # |a - K| below the factor
    assert result.final.verified
    # without the estimator, nothing about it is recorded
    plain = design.design_network(model, "P", budget=2, seconds_per_type=5, lmi=False, input_weights=(0.3,))
    assert plain.estimators == {} and plain.designs[0].model_gain is None
    assert all(c.estimator_gain is None for c in plain.designs[0].candidates)
    assert "estimators" not in plain.to_dict()
