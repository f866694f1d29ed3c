"""Design against the judging certificate (SPEC 6.4, issue 22): netbarrier.analysis.design."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from netbarrier.analysis import design
from netbarrier.errors import ModelError
from netbarrier.interfaces.model_file import loads_model

ROOT = Path(__file__).resolve().parents[3]
ESTIMATED = (ROOT / "examples" / "acc_platoon_estimated.toml").read_text()

# x+ = a x + u + b_w w + n, y2 = x + m: a scalar plant, open-loop unstable for a > 1
SCALAR = """
[model]
name = "scalar"
horizon = 10

[types.plant]
states = ["x"]
inputs = ["u"]
internal_inputs = ["w"]
process_noise = ["n"]
measurement_noise = ["m"]
parameters = {{ a = {a}, bw = {bw} }}
dynamics = ["a*x + u + bw*w + n"]
internal_output = ["x"]
measurement = ["x + m"]

[types.plant.sets]
state = {{ lower = [-2.0], upper = [2.0] }}
input = {{ lower = [-1.0], upper = [1.0] }}
internal_input = {{ lower = [-2.0], upper = [2.0] }}
initial = {{ lower = [-0.1], upper = [0.1] }}
initial_error = {{ lower = [-0.01], upper = [0.01] }}
unsafe = [{{ lower = [1.9], upper = [2.0] }}]

[types.plant.noise]
process = {{ kind = "gaussian", std = [{std}] }}
measurement = {{ kind = "gaussian", std = [{std}] }}

[types.plant.estimator]
kind = "luenberger"
gain = [[0.8]]

[types.plant.controllers]
P = ["{law}"]

[network]
type = "plant"
count = {count}
prefix = "p"
topology = "chain"
connection = {{ output = 0, input = 0 }}

[certificate]
approaches = ["A"]
kinds = ["tube"]
domain = "strict"

[simulation]
runs = 100
seed = 1
"""


def scalar_model(a=1.2, bw=0.0, std=0.02, law="-0.5*x_hat", count=2):
    return loads_model(SCALAR.format(a=a, bw=bw, std=std, law=law, count=count))


def scalar_dare(a, b, q, r):
    """The stabilising root of ``P = q + a^2 P - (a b P)^2 / (r + b^2 P)``, by hand:
    ``b^2 P^2 + (r - q b^2 - a^2 r) P - q r = 0``."""
    B2 = b * b
    lin = r - q * B2 - a * a * r
    P = (-lin + math.sqrt(lin * lin + 4 * B2 * q * r)) / (2 * B2)
    return P, -a * b * P / (r + B2 * P)


@pytest.mark.parametrize("a, b, q, r", [(1.2, 1.0, 1.0, 1.0), (0.5, 2.0, 0.25, 3.0), (-1.5, 0.7, 2.0, 0.1)])
def test_lqr_gain_is_the_hand_solved_scalar_riccati_solution(a, b, q, r):
    P, k = scalar_dare(a, b, q, r)
    assert abs(P - (q + a * a * P - (a * b * P) ** 2 / (r + b * b * P))) < 1e-12  # the hand solution solves it
    F = design.lqr_gain([[a]], [[b]], [[q]], [[r]])
    assert F.shape == (1, 1) and F[0, 0] == pytest.approx(k, rel=1e-10)
    assert abs(a + b * F[0, 0]) < 1  # the closed loop is stable


def test_convex_stage_reproduces_the_hand_solved_one_dimensional_design():
    # design point xs = 0 (centre of X_a), margin to X = 2, room to U = 1: Q = 1/4, R = r
    model = scalar_model(a=1.2, bw=0.5)
    sub, est = model.subsystem("plant", ())
    weights = (0.25, 4.0)
    laws = design.convex_candidates(sub, est, input_weights=weights)
    for r, law in zip(weights, laws):
        _, k = scalar_dare(1.2, 1.0, 0.25, r)
        # u = F xh + F_w wh + constant: F the scalar LQR gain, F_w = -0.5 cancels the coupling's stationary
        # shift (I - A - B F)^-1 (B F_w + A_w) = 0, constant u* - F xs = 0
        assert law == pytest.approx(np.array([[k, -0.5, 0.0]]), abs=1e-10)


def test_lqr_refuses_an_unstabilisable_pair():
    with pytest.raises(ModelError, match="stabilis"):
        design.lqr_gain([[1.5]], [[0.0]], [[1.0]], [[1.0]])


def test_law_coefficients_round_trip_and_refuse_nonlinear_laws():
    model = loads_model(ESTIMATED.replace("count = 1000", "count = 2"))
    sub, _ = model.subsystem("vehicle", ())
    coeffs = design.law_coefficients(sub, model.controller_of("vehicle", (), "A"))
    assert coeffs.tolist() == [[0.06, -0.7, 0.02, -0.07]]
    quad = loads_model(ESTIMATED.replace("count = 1000", "count = 2").replace('A = ["0.06*d_hat', 'A = ["0.06*d_hat^2'))
    assert design.law_coefficients(sub, quad.controller_of("vehicle", (), "A")) is None


def test_the_judge_certifies_inputs_in_U_and_refuses_a_law_that_leaves_it():
    model = scalar_model()
    good = design.score_network(model.network("P"), model.horizon)
    assert good.verified and good.bound < 1e-6 and good.radius > 5
    # u = -1.5 xh + 1.05 keeps x inside X (it settles at 0.81) but gives u = 1.05 > 1 at xh = 0, step 0
    bad = scalar_model(law="-1.5*x_hat + 1.05")
    unchecked = design.score_network(bad.network("P"), bad.horizon, input_bounds=False)
    assert unchecked.verified  # the states alone are certified ...
    judged = design.score_network(bad.network("P"), bad.horizon)
    assert not judged.verified and judged.bound is None and judged.log_bound >= design.FAILED_SCORE  # ... not U
    assert "u" in judged.reason and "step 0" in judged.reason


def test_design_obstacle_names_what_the_tube_design_needs():
    assert design.design_obstacle(scalar_model()) is None
    poly = loads_model(SCALAR.format(a=1.2, bw=0.0, std=0.02, law="-0.5*x_hat", count=2)
                       .replace('"a*x + u + bw*w + n"', '"a*x - 0.1*x^3 + u + bw*w + n"'))
    assert "not affine" in design.design_obstacle(poly)


def test_designed_law_of_an_unstable_plant_is_certified_and_no_worse_than_the_given_one():
    # a = 1.3: open-loop unstable; the given law -0.2 x_hat leaves the closed loop unstable (1.1)
    model = scalar_model(a=1.3, std=0.05, law="-0.2*x_hat", count=2)
    result = design.design_network(model, "P", budget=3, seconds_per_type=10, lmi=False, input_weights=(0.3, 3.0))
    given = result.published
    assert given.verified and given.bound > 1e-5
    assert result.final.verified and result.final.bound < given.bound / 10
    (t,) = result.designs
    assert [c.stage for c in t.candidates] == ["published", "convex", "local"]
    assert t.best.score.log_bound == min(c.score.log_bound for c in t.candidates)
    # every returned law is certified with u in U on the tube (checked, not assumed)
    for g in result.final.result.groups:
        assert g.input_bounds and g.verified
        assert np.all(g.input_ranges[..., 0] >= -1.0) and np.all(g.input_ranges[..., 1] <= 1.0)
    ctrl = result.controllers[("plant", ())]
    assert ctrl.synthesized and ctrl.name == design.DESIGNED


def test_representatives_keep_each_parameters_extremes():
    keys = [("v", (("sigma", s), ("tau", t))) for s, t in [(0.01, 0.1), (0.012, 0.05), (0.008, 0.2), (0.011, 0.15),
                                                             (0.009, 0.12), (0.0105, 0.07), (0.0101, 0.09)]]
    # sigma's extremes are keys 2 (0.008) and 1 (0.012), which are also tau's (0.2 and 0.05)
    assert design.representatives(keys, limit=6) == [keys[2], keys[1]]
    shifted = keys[:6] + [("v", (("sigma", 0.0101), ("tau", 0.3)))]
    assert design.representatives(shifted, limit=6) == [keys[2], keys[1], shifted[6]]  # tau's max added
    assert design.representatives(keys[:3]) == keys[:3]  # few keys: all of them


def test_with_parameters_moves_instances_onto_representatives():
    text = SCALAR.format(a=1.2, bw=0.0, std='"s"', law="-0.5*x_hat", count=4).replace(
        "parameters = { a = 1.2, bw = 0.0 }", "parameters = { a = 1.2, bw = 0.0, s = 0.02 }") + \
        '\n[network.overrides.p2]\nparameters = { s = 0.03 }\n[network.overrides.p3]\nparameters = { s = 0.04 }\n'
    model = loads_model(text)
    assert len(model.distinct_keys()) == 3
    key3 = next(k for k in model.distinct_keys() if dict(k[1]).get("s") == 0.04)
    moved = model.with_parameters({"p2": key3})
    assert len(moved.distinct_keys()) == 2 and len(moved.instances) == 4 and moved.edges == model.edges
    assert [p for n, _, p in moved.instances if n == "p2"] == [key3[1]]
    with pytest.raises(ModelError, match="cannot take"):
        model.with_parameters({"p2": ("other", ())})


@pytest.mark.slow
def test_heterogeneous_network_gets_one_law_per_type_and_the_network_is_rechecked():
    # two types along one chain: "weak" has half the actuation and a given law that leaves X
    text = SCALAR.format(a=1.2, bw=0.05, std=0.02, law="-0.5*x_hat", count=2)
    weak = text[text.index("[types.plant]"):text.index("[network]")].replace("types.plant", "types.weak") \
        .replace('"a*x + u + bw*w + n"', '"a*x + 0.5*u + bw*w + n"').replace('P = ["-0.5*x_hat"]', 'P = ["-0.1*x_hat + 0.3"]')
    network = ('[network]\ninstances = [{ name = "p1", type = "plant" }, { name = "q1", type = "weak" }, '
               '{ name = "p2", type = "plant" }, { name = "q2", type = "weak" }]\ntopology = "chain"\n'
               'connection = { output = 0, input = 0 }\n\n')
    model = loads_model(text[:text.index("[network]")] + weak + network + text[text.index("[certificate]"):])
    result = design.design_network(model, "P", budget=3, seconds_per_type=15, lmi=False)
    assert [t.type_name for t in result.designs] == ["plant", "weak"]
    assert not result.published.verified or result.published.bound >= 1
    assert result.final.verified and result.final.bound < 1e-3
    assert len(result.final.result.groups) == 2  # the whole network, every chosen law in place
    laws = {key[0]: ctrl.law[0] for key, ctrl in result.controllers.items()}
    assert not laws["plant"].equals(laws["weak"])  # designed per type
