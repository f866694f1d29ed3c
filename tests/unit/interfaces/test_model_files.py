"""Malformed model files: each error names the file, the TOML key and what was expected."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from netbarrier.interfaces.cli import main
from netbarrier.errors import NetbarrierError
from netbarrier.interfaces.model_file import ModelFileError, load_model, loads_model

ROOT = Path(__file__).resolve().parents[3]
ACC_TEXT = (ROOT / "examples" / "acc_platoon.toml").read_text()
SMALL = ACC_TEXT.replace("count = 1000", "count = 3")


def replace(old, new):
    def edit(text):
        assert old in text, old
        return text.replace(old, new, 1)
    return edit


def append(extra):
    return lambda text: text + "\n" + extra + "\n"


CASES = [
    ("unknown-top-key", append("[bogus]\nx = 1"), "bogus", "one of model, types, network"),
    ("unknown-type-key", replace('states = ["d", "v"]', 'states = ["d", "v"]\ncolour = "red"'),
     "types.vehicle.colour", "one of states, inputs"),
    ("gain-dimension", replace("gain = [[1.7], [-0.72]]", "gain = [[1.7, 0.1], [-0.72, 0.2]]"),
     "types.vehicle.estimator.gain", "a 2x1 matrix"),
    ("unknown-variable", replace('"d - v + tau*w + n1"', '"d - q + tau*w + n1"'),
     "types.vehicle.dynamics[0]", "unknown name 'q'"),
    ("unknown-function", replace('"d - v + tau*w + n1"', '"sinh(d) + n1"'), "types.vehicle.dynamics[0]",
     "unknown function 'sinh'"),
    ("wrong-arity", replace('"d - v + tau*w + n1"', '"atan(d, v) + n1"'), "types.vehicle.dynamics[0]",
     "atan takes 1 argument, got 2"),
    ("division-by-variable-reaching-zero", replace('"v + u + n2"', '"v / d + u + n2"'), "types.vehicle.dynamics[1]",
     "holds 0 on the set"),
    ("fractional-power-of-negative", replace('"v + u + n2"', '"v^0.5 + u + n2"'), "types.vehicle.dynamics[1]",
     "non-integer power of a base whose range [-2, 3] reaches below 0"),
    ("log-of-set-reaching-zero", replace('"v + u + n2"', '"log(d) + u + n2"'), "types.vehicle.dynamics[1]",
     "log(d): its argument's range [0, 3.5] reaches 0 or below on the set d in [0, 3.5]"),
    ("sqrt-of-negative-set", replace('"v + u + n2"', '"sqrt(v - 4) + u + n2"'), "types.vehicle.dynamics[1]",
     "sqrt(v - 4.0): its argument's range [-6, -1] reaches below 0"),
    ("log-in-a-law", replace('A = ["0.06*d_hat', 'A = ["log(v_hat + 2) + 0.06*d_hat'), "types.vehicle.controllers.A[0]",
     "reaches 0 or below on the set d_hat in [0, 3.5], v_hat in [-2, 3]"),
    ("inverted-box", replace("state = { lower = [0.0, -2.0], upper = [3.5, 3.0] }",
                             "state = { lower = [4.0, -2.0], upper = [3.5, 3.0] }"),
     "types.vehicle.sets.state", "lower <= upper"),
    ("initial-outside-state", replace("initial = { lower = [1.0, -0.4], upper = [1.5, 0.4] }",
                                      "initial = { lower = [1.0, -0.4], upper = [4.0, 0.4] }"),
     "types.vehicle.sets.initial", "within the state bounds"),
    ("initial-meets-unsafe", replace("{ lower = [0.0, -2.0], upper = [0.5, -1.5] }",
                                     "{ lower = [0.0, -2.0], upper = [1.2, 0.0] }"),
     "types.vehicle.sets.unsafe", "disjoint from X_a"),
    ("negative-std", replace("std = [0.01, 0.01]", "std = [-0.01, 0.01]"),
     "types.vehicle.noise.process.std", ">= 0"),
    ("non-psd-covariance", replace('process = { kind = "gaussian", std = [0.01, 0.01] }',
                                   'process = { kind = "gaussian", covariance = [[1.0, 2.0], [2.0, 1.0]] }'),
     "types.vehicle.noise.process.covariance", "positive semidefinite"),
    ("edge-to-unknown-instance", replace('topology = "chain"',
                                         'topology = "edges"\nedges = [{ source = "car1", target = "ghost" }]'),
     "network.edges[0].target", "the name of an instance"),
    ("edge-output-out-of-range", replace("connection = { output = 0, input = 0 }",
                                         "connection = { output = 1, input = 0 }"),
     "network", "output index 1 out of range"),
    ("zero-instances", replace("count = 3", "count = 0"), "network.count", ">= 1"),
    ("zero-horizon", replace("horizon = 10 ", "horizon = 0 "), "model.horizon", ">= 1"),
    ("horizon-not-integer", replace("horizon = 10 ", 'horizon = "ten" '), "model.horizon", "an integer"),
    ("duplicate-instance-names", lambda text: text.replace(
        "[network]\n", '[network]\ninstances = [{ name = "a", type = "vehicle" }, { name = "a", type = "vehicle" }]\n'
    ).replace('type = "vehicle"\ncount', "#count").replace('prefix = "car"', ""),
     "network.instances", "distinct names"),
    ("toml-syntax", replace("gain = [[1.7], [-0.72]]", "gain = [[1.7], [-0.72]"), "<top level>",
     "valid TOML"),
    ("missing-model", replace("[model]\nname = \"acc_platoon\"\nhorizon = 10 ", "[junk_placeholder]"),
     "junk_placeholder", "one of model"),
    ("dynamics-count", replace('dynamics = ["d - v + tau*w + n1", "v + u + n2"]', 'dynamics = ["d - v"]'),
     "types.vehicle.dynamics", "one per state"),
    ("unknown-network-type", replace('type = "vehicle"', 'type = "truck"'), "network.type", "one of vehicle"),
    ("unknown-topology", replace('topology = "chain"', 'topology = "mesh"'), "network.topology", "one of chain"),
    ("bound-length", replace("input = { lower = [-1.0], upper = [1.0] }", "input = { lower = [-1.0, 0.0], "
                                                                          "upper = [1.0] }"),
     "types.vehicle.sets.input.lower", "one per u"),
    ("controller-law-count", replace('A = ["0.06*d_hat - 0.7*v_hat + 0.02*w_hat - 0.07"]', 'A = ["0.1", "0.2"]'),
     "types.vehicle.controllers.A", "one per input"),
    ("controller-uses-true-state", replace('A = ["0.06*d_hat', 'A = ["0.06*d'), "types.vehicle.controllers.A[0]",
     "the estimates d_hat"),
    ("unknown-noise-kind", replace('process = { kind = "gaussian"', 'process = { kind = "cauchy"'),
     "types.vehicle.noise.process.kind", "one of gaussian, uniform, moments"),
    ("unknown-certificate-key", replace("degree = 4", "degree = 4\nfoo = 1"), "certificate.foo",
     "one of approaches"),
    ("odd-degree", replace("degree = 4", "degree = 3"), "certificate.degree", "an even integer"),
    ("bad-approach", replace('approaches = ["A", "B"]', 'approaches = ["C"]'), "certificate.approaches",
     '"A" and/or "B"'),
    ("zero-runs", replace("runs = 1000", "runs = 0"), "simulation.runs", ">= 1"),
    ("unknown-estimator", replace('kind = "luenberger"', 'kind = "particle"'), "types.vehicle.estimator.kind",
     "one of luenberger"),
    ("override-undeclared-parameter", append("[network.overrides.car2]\nparameters = { mass = 2.0 }"),
     "types.vehicle.parameters", "parameters declared"),
    ("override-unknown-instance", append("[network.overrides.car9]\nparameters = { tau = 0.02 }"),
     "network.overrides.car9", "the name of an instance"),
    ("grid-mismatch", replace('topology = "chain"', 'topology = "grid"\ngrid = { rows = 2, cols = 2 }'),
     "network.grid", "rows * cols = N"),
    ("duplicate-variables", replace('inputs = ["u"]', 'inputs = ["d"]'), "types.vehicle",
     "distinct names"),
    ("measurement-uses-process-noise", replace('measurement = ["d + m"]', 'measurement = ["d + n1"]'),
     "types.vehicle.measurement[0]", "an expression in d, v, m"),
]


@pytest.mark.parametrize("name,edit,key,expected", CASES, ids=[c[0] for c in CASES])
def test_malformed_model_file(tmp_path, name, edit, key, expected, capsys):
    path = tmp_path / f"{name}.toml"
    path.write_text(edit(SMALL))
    with pytest.raises(ModelFileError) as info:
        load_model(path)
    message = str(info.value)
    assert str(path) in message
    assert f": {key}:" in message, message
    assert expected in message, message
    assert info.value.key == key or key == "<top level>"
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and key in err


def test_file_level_errors(tmp_path):
    (tmp_path / "bytes.toml").write_bytes(b"\xff\xfe[model]")
    for path, expected in ((tmp_path / "missing.toml", "file not found"), (tmp_path / "model.yaml", ".toml"),
                           (tmp_path / "bytes.toml", "UTF-8")):
        with pytest.raises(ModelFileError, match=expected):
            load_model(path)
    with pytest.raises(ModelFileError, match=r"line \d+"):
        loads_model("[model\nname = 1", "inline.toml")


def test_at_least_thirty_cases():
    assert len(CASES) >= 30


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_random_bytes_raise_only_package_errors(data):
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return
    try:
        loads_model(text, "fuzz.toml")
    except NetbarrierError:
        pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(SMALL) - 1), st.sampled_from(["delete", "insert", "replace"]),
                          st.sampled_from(list("[]{}=,.\"'0123456789-+*^/ abcdvwuxyz_\n#"))), min_size=1, max_size=4))
def test_mutated_acc_file_raises_only_package_errors(edits):
    text = SMALL
    for pos, op, ch in edits:
        pos = min(pos, len(text) - 1)
        if op == "delete":
            text = text[:pos] + text[pos + 1:]
        elif op == "insert":
            text = text[:pos] + ch + text[pos:]
        else:
            text = text[:pos] + ch + text[pos + 1:]
    try:
        loads_model(text, "mutated.toml")
    except NetbarrierError:
        pass


@settings(max_examples=40, deadline=None)
@given(st.floats(-3, 3, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-100),  # no product underflows:
       st.floats(0.1, 3, allow_nan=False),  # a term whose coefficient rounds to 0 is dropped by one parse only
       st.sampled_from(["(1 - 2*a)*x + a*b*y^2", "a*(x + b)^2 - b", "x*y/2 + a^3*y", "-(a - b)*x + 4"]))
def test_parameters_bound_after_a_symbolic_parse_match_a_numeric_parse(a, b, text):
    from netbarrier.interfaces.expressions import _Parser, parse_polynomial

    bound = parse_polynomial(text, ("x", "y"), {"a": a, "b": b})
    direct = _Parser(text, ("x", "y"), {"a": a, "b": b}).parse()
    assert bound.variables == direct.variables and np.array_equal(bound.exponents, direct.exponents)
    assert np.allclose(bound.coefficients, direct.coefficients, rtol=1e-13, atol=1e-13)


def test_a_parameter_in_a_denominator_still_parses():
    from netbarrier.interfaces.expressions import parse_polynomial

    assert parse_polynomial("x / tau", ("x",), {"tau": 4.0}).terms() == {(1,): 0.25}
