"""Regression tests of the soundness review (issue 11): each test encodes one way a false
guarantee used to be printed, with a model written from the review's description."""

import json
from pathlib import Path

import numpy as np
import pytest

from netbarrier.interfaces.cli import main
from netbarrier.theory.composition import Guarantee
from netbarrier.theory.events import FIRST_TIMES, Event, certified_event
from netbarrier.interfaces.model_file import loads_model
from netbarrier.orchestration.pipeline import check_contradictions, neighbour_deviation
from netbarrier.math.sets import Box, InitialPairs
from netbarrier.analysis.simulate import simulate
from netbarrier.certificates.spsf import deviation_bounds, quadratic_spsf

ROOT = Path(__file__).resolve().parents[2]
ACC_TEXT = (ROOT / "examples" / "acc_platoon.toml").read_text()

# a chain of scalar cells whose internal input lives in W = [9, 10] (the neighbour's x + 9.5)
CELLS = """
[model]
name = "cells"
horizon = 5
[types.cell]
states = ["x"]
inputs = ["u"]
internal_inputs = ["w"]
process_noise = ["n"]
measurement_noise = ["m"]
dynamics = ["0.5*x + 0.1*(w - 9.5) + u + n"]
internal_output = ["x + 9.5"]
measurement = ["x + m"]
{unfed}
[types.cell.sets]
state = {{ lower = [-0.5], upper = [0.5] }}
input = {{ lower = [-1.0], upper = [1.0] }}
internal_input = {{ lower = [9.0], upper = [10.0] }}
initial = {{ lower = [-0.1], upper = [0.1] }}
unsafe = {{ lower = [0.45], upper = [0.5] }}
[types.cell.noise]
process = {{ kind = "gaussian", std = [{std}] }}
measurement = {{ kind = "gaussian", std = [{std}] }}
[types.cell.estimator]
kind = "luenberger"
gain = [[0.5]]
[types.cell.controllers]
A = ["0"]
[network]
type = "cell"
count = 2
prefix = "cell"
"""


def cells(unfed="", std="0.01"):
    return loads_model(CELLS.format(unfed=unfed, std=std), "cells.toml")


# ---------------------------------------------------------------- 1. unfed internal inputs
def test_unfed_input_outside_w_is_refused_naming_instance_and_input(tmp_path, capsys):
    path = tmp_path / "cells.toml"
    path.write_text(CELLS.format(unfed="", std="0.01"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "'cell1'" in err and "'w'" in err and "unfed_inputs" in err
    assert "W = [9, 10]" in err


def test_unfed_value_drives_the_simulator():
    model = cells(unfed="unfed_inputs = [9.5]", std="0.0")
    result = simulate(model.network("A"), 3, 5, rng=0, initial="corners", record="cell1", record_runs=3)
    # noise free, u = 0, w = 9.5: x+ = 0.5 x exactly for the leader
    for run in range(3):
        x = result.states[run][:, 0]
        np.testing.assert_allclose(x[1:], 0.5 * x[:-1], rtol=0, atol=1e-15)


def test_unfed_value_count_is_checked():
    with pytest.raises(ValueError, match="unfed_inputs"):
        cells(unfed="unfed_inputs = [9.5, 9.5]")


# ---------------------------------------------------------------- 2. approach B: the neighbour's deviation
def test_deviation_of_a_linear_output_is_its_row_norm_times_epsilon():
    text = CELLS.format(unfed="unfed_inputs = [9.5]", std="0.01").replace(
        'internal_output = ["x + 9.5"]', 'internal_output = ["50000*x + 9.5"]').replace(
        "internal_input = { lower = [9.0], upper = [10.0] }", "internal_input = { lower = [-30000], upper = [30000] }")
    model = loads_model(text, "steep.toml")
    sub, _ = model.subsystem("cell")
    lo, hi = deviation_bounds(sub, 0.01, 0)
    assert lo <= -500.0 and hi >= 500.0 and (lo, hi) == pytest.approx((-500.0, 500.0), rel=1e-9)  # outward
    network = model.network("A")
    box = neighbour_deviation(network, ["cell2"], 0.01)
    assert box.lower[0] == pytest.approx(-500.0) and box.upper[0] == pytest.approx(500.0)
    assert neighbour_deviation(network, ["cell1"], 0.01).upper[0] == 0.0  # unfed: w = wh = w0


def test_polynomial_output_deviation_is_an_outer_bound():
    text = CELLS.format(unfed="unfed_inputs = [9.5]", std="0.01").replace(
        'internal_output = ["x + 9.5"]', 'internal_output = ["x^3 + 9.5"]')
    sub, _ = loads_model(text, "cubic.toml").subsystem("cell")
    lo, hi = deviation_bounds(sub, 0.05, 0)
    xh = np.linspace(-0.5, 0.5, 401)[:, None]
    e = np.linspace(-0.05, 0.05, 41)[None, :]
    diff = (xh + e) ** 3 - xh**3  # float samples: 1e-15 covers their own rounding
    assert lo <= diff.min() + 1e-15 and diff.max() - 1e-15 <= hi
    assert hi <= 2 * diff.max()  # and not absurdly loose


@pytest.mark.slow
def test_a_steep_neighbour_output_inflates_theta():
    model = loads_model(ACC_TEXT, "acc.toml")
    sub, est = model.subsystem("vehicle")
    import dataclasses

    sub = dataclasses.replace(sub, initial_error_set=Box(sub.states, [-1e-3, -1e-3], [1e-3, 1e-3]))
    narrow = quadratic_spsf(sub, est, 0.1, 10, Box(("w",), [-0.1], [0.1]))
    wide = quadratic_spsf(sub, est, 0.1, 10, Box(("w",), [-500.0], [500.0]))
    assert narrow.status == "verified" and narrow.theta.value < 1
    assert wide.status == "verified" and wide.theta.value == 1.0


# ---------------------------------------------------------------- 3. theta and A2 from I0
@pytest.mark.slow
def test_spsf_phi0_is_the_maximum_over_the_initial_errors():
    model = loads_model(ACC_TEXT, "acc.toml")
    sub, est = model.subsystem("vehicle")
    import dataclasses

    assert quadratic_spsf(sub, est, 0.1, 10).status == "no-useful-bound"  # the paper's I0 reaches epsilon
    sub = dataclasses.replace(sub, initial_error_set=Box(sub.states, [-0.002, -0.001], [0.002, 0.001]))
    spsf = quadratic_spsf(sub, est, 0.1, 10)
    assert spsf.status == "verified"
    corners = np.array([[a, b] for a in (-0.002, 0.002) for b in (-0.001, 0.001)])
    phi0 = max(float(c @ spsf.matrix @ c) for c in corners)
    assert spsf.initial_value == pytest.approx(phi0, rel=1e-8) and spsf.initial_value >= phi0


def test_initial_pairs_geometry():
    xa = Box(("d", "v"), [1.0, -0.4], [1.5, 0.4])
    pairs = InitialPairs(xa, xa, Box(("d", "v"), [-0.05, -0.05], [0.05, 0.05]))
    np.testing.assert_allclose(pairs.error_box().upper, [0.05, 0.05])
    np.testing.assert_allclose(pairs.estimate_box().lower, [1.0, -0.4])
    rng = np.random.default_rng(1)
    x, xh = pairs.sample((2000,), rng)
    for j in range(2):
        assert np.all(np.abs(xh[j] - x[j]) <= 0.05 + 1e-15)
        assert np.all((xa.lower[j] <= xh[j]) & (xh[j] <= xa.upper[j]))
    vertices = pairs.vertices()
    assert np.all(np.abs(vertices[:, 2:] - vertices[:, :2]) <= 0.05 + 1e-12)
    assert InitialPairs(xa, xa).vertices().shape == (16, 4)
    with pytest.raises(ValueError, match="empty"):
        InitialPairs(xa, Box(("d", "v"), [1.4, -0.4], [1.5, 0.4]), Box(("d", "v"), [-0.5, -0.5], [-0.45, 0.5]))


def test_initial_error_key_shrinks_the_initial_level():
    from netbarrier.certificates.barrier import synthesize_local_barrier
    from netbarrier.options import CertificationOptions

    model = loads_model(ACC_TEXT, "acc.toml")
    estimated = loads_model((ROOT / "examples" / "acc_platoon_estimated.toml").read_text(), "est.toml")
    opts = CertificationOptions(degree=2, domain="assumed")
    wide = synthesize_local_barrier(*model.subsystem("vehicle"), model.controller_of("vehicle", (), "A"), "A", opts)
    tight = synthesize_local_barrier(*estimated.subsystem("vehicle"), estimated.controller_of("vehicle", (), "A"),
                                     "A", opts)
    assert wide.verified and tight.verified
    assert tight.constants.initial_level < wide.constants.initial_level


def test_bad_initial_error_box_is_refused():
    text = ACC_TEXT.replace("initial = { lower = [1.0, -0.4], upper = [1.5, 0.4] }",
                            "initial = { lower = [1.0, -0.4], upper = [1.5, 0.4] }\n"
                            "initial_estimate = { lower = [1.4, -0.4], upper = [1.5, 0.4] }\n"
                            "initial_error = { lower = [-0.5, -0.5], upper = [-0.45, 0.5] }")
    with pytest.raises(ValueError, match="initial_error"):
        loads_model(text, "bad.toml")


# ---------------------------------------------------------------- 5. verify checks the model, not the file
@pytest.fixture(scope="module")
def saved_certificates(tmp_path_factory):
    base = tmp_path_factory.mktemp("verify")
    model = base / "acc2.toml"
    model.write_text(ACC_TEXT.replace("count = 1000", "count = 2").replace('domain = "strict"', 'domain = "assumed"')
                     .replace("degree = 4", "degree = 2").replace("kappa = 0.95", "kappa = [0.9, 1.0]"))
    # the local certificate verifies, but 2 vehicles x delta_i 0.725 >= 1: no guarantee, exit 1 (file written)
    assert main(["synthesize", "--no-design", str(model), "--out", str(base), "--approach", "A", "--quiet", "--no-cache"]) == 1
    saved = json.loads((base / "certificates.json").read_text())
    assert [e["status"] for e in saved["certificates"]] == ["verified"]
    return base, model


def test_kappa_grid_certificate_verifies(saved_certificates, capsys):
    base, model = saved_certificates
    saved = json.loads((base / "certificates.json").read_text())
    assert saved["certificates"][0]["options"]["kappa"] in (0.9, 1.0)
    capsys.readouterr()
    assert main(["verify", str(base / "certificates.json"), str(model)]) == 0
    assert "vehicle A: verified" in capsys.readouterr().out


def test_verify_refuses_another_law_or_other_options(saved_certificates, tmp_path, capsys):
    base, model = saved_certificates
    other_law = tmp_path / "other_law.toml"
    other_law.write_text(model.read_text().replace("0.06*d_hat", "0.07*d_hat"))
    capsys.readouterr()
    assert main(["verify", str(base / "certificates.json"), str(other_law)]) == 1
    assert "another law" in capsys.readouterr().out
    strict = tmp_path / "strict.toml"
    strict.write_text(model.read_text().replace('domain = "assumed"', 'domain = "strict"'))
    assert main(["verify", str(base / "certificates.json"), str(strict)]) == 1
    assert "domain: certificate 'assumed', model 'strict'" in capsys.readouterr().out
    other_grid = tmp_path / "grid.toml"
    other_grid.write_text(model.read_text().replace("kappa = [0.9, 1.0]", "kappa = 0.5"))
    assert main(["verify", str(base / "certificates.json"), str(other_grid)]) == 1
    assert "kappa: certificate" in capsys.readouterr().out


def test_verify_refuses_a_synthesized_law_unless_asked(saved_certificates, tmp_path, capsys):
    base, model = saved_certificates
    saved = json.loads((base / "certificates.json").read_text())
    saved["certificates"][0]["controller"]["synthesized"] = True
    saved["certificates"][0]["options"]["input_bounds"] = True
    path = tmp_path / "synth.json"
    path.write_text(json.dumps(saved))
    capsys.readouterr()
    assert main(["verify", str(path), str(model)]) == 1
    assert "--saved-controller" in capsys.readouterr().out


# ---------------------------------------------------------------- 6. a contradiction withdraws the guarantee
class _FakeMonteCarlo:
    def __init__(self, count, runs, event):
        from netbarrier.analysis.simulate import EventFrequency

        self.events = {event: EventFrequency(event, "", count, runs, 0.95)}


def test_contradicted_guarantee_hands_out_no_number():
    g = Guarantee("sound-union", "e", "verified", 0.01, None, 0.99, "union bound", event_id="unsafe_or_exit")
    checked, records = check_contradictions([g], _FakeMonteCarlo(100, 1000, "unsafe_or_exit"))
    assert checked[0].status == "contradicted" and records[0]["contradicted"]
    d = checked[0].to_dict()
    assert d["safety_probability_lower_bound"] is None and d["failure_probability_upper_bound"] is None
    ok, _ = check_contradictions([g], _FakeMonteCarlo(12, 1000, "unsafe_or_exit"))  # 1.2 %: within sampling error
    assert ok[0].status == "verified"


def test_cli_exits_3_on_a_contradiction(tmp_path, monkeypatch, capsys):
    import netbarrier.orchestration.pipeline as pipeline

    def wrong(*args, **kwargs):  # a deliberately false bound: the Monte Carlo must catch it
        return Guarantee("sound-union", Event.UNSAFE_OR_EXIT.description, "verified", 1e-6, None, 1 - 1e-6,
                         "union bound", event_id=Event.UNSAFE_OR_EXIT.value)

    monkeypatch.setattr(pipeline, "_sound", wrong)
    path = tmp_path / "acc3.toml"  # the paper's I0: every run leaves X (SPEC 8), far above 1e-6
    path.write_text(ACC_TEXT.replace("count = 1000", "count = 3").replace("degree = 4", "degree = 2")
                    .replace('domain = "strict"', 'domain = "assumed"'))
    code = main(["run", str(path), "--approach", "A", "--runs", "200", "--quiet", "--no-cache"])
    err = capsys.readouterr().err.strip()
    assert code == 3 and err.count("\n") == 0 and "contradicts" in err
    out = capsys.readouterr().out
    assert "safety >=" not in out


# ---------------------------------------------------------------- 7. the "paper" measurement model
def test_paper_measurement_model_refuses_gaussian_noise():
    text = ACC_TEXT.replace("epsilon = 0.01", 'epsilon = 0.01\nmeasurement_model = "paper"')
    with pytest.raises(ValueError, match="measurement_model.*bounded"):
        loads_model(text, "paper.toml")


def test_paper_measurement_box_is_the_noise_support():
    from netbarrier.certificates.barrier import _measurement_box

    text = ACC_TEXT.replace('measurement = { kind = "gaussian", std = [0.01] }',
                            'measurement = { kind = "uniform", lower = [-0.02], upper = [0.03] }')
    text = text.replace("epsilon = 0.01", 'epsilon = 0.01\nmeasurement_model = "paper"')
    sub, _ = loads_model(text, "paper.toml").subsystem("vehicle")
    box = _measurement_box(sub, ("y",))
    assert box.lower[0] <= -0.02 and box.upper[0] >= 3.53  # outward-rounded interval bound
    np.testing.assert_allclose([box.lower[0], box.upper[0]], [-0.02, 3.53], rtol=0, atol=1e-9)


# ---------------------------------------------------------------- 8. assumed mode: unsafe before any exit
def test_event_table_against_hand_cases():
    T = 10
    never = T + 1
    first = {k: np.array([never] * 4) for k in FIRST_TIMES}
    first["unsafe"] = np.array([3, 5, 5, never])
    first["state_exit"] = np.array([never, 2, 5, never])
    first["input"] = np.array([never, never, never, 4])
    assert Event.SOME_UNSAFE.occurred(first, T).tolist() == [True, True, True, False]
    assert Event.UNSAFE_BEFORE_EXIT.occurred(first, T).tolist() == [True, False, False, False]
    assert Event.UNSAFE_OR_EXIT.occurred(first, T).tolist() == [True, True, True, False]
    assert Event.UNSAFE_OR_INPUT_BEFORE_EXIT.occurred(first, T).tolist() == [True, False, False, True]
    assert Event.UNSAFE_BEFORE_ESTIMATE_EXIT.occurred(first, T).tolist() == [True, True, True, False]
    assert certified_event("A", "assumed", False) is Event.UNSAFE_BEFORE_EXIT
    assert certified_event("B", "strict", False) is Event.UNSAFE_OR_ESTIMATE_EXIT
    assert certified_event("A", "strict", True) is Event.UNSAFE_OR_INPUT_OR_EXIT  # item 10: inputs count


def test_monte_carlo_counts_unsafe_before_exit():
    # noise free, every run leaves X at step 1 (x+ = 2x + 0.4 from x(0) >= 0.1 goes past 0.5) and is unsafe
    # afterwards only outside X: an exit first, so never "unsafe before exit"
    text = CELLS.format(unfed="unfed_inputs = [9.5]", std="0.0").replace(
        '"0.5*x + 0.1*(w - 9.5) + u + n"', '"2*x + 0.4 + 0.0*w + u + n"').replace(
        "unsafe = { lower = [0.45], upper = [0.5] }", "unsafe = { lower = [0.3], upper = [0.5] }")
    model = loads_model(text, "cells.toml")
    mc = simulate(model.network("A"), 50, 5, rng=0)
    assert mc.events["domain_exit"].count == 50
    assert mc.events["unsafe_before_exit"].count <= mc.events["some_unsafe"].count
    x0 = mc  # x(0) in [-0.1, 0.1]: x(1) = 2 x(0) + 0.4 in [0.2, 0.6]: unsafe (in [0.3, 0.5]) or already out
    assert 0 < x0.events["unsafe_before_exit"].count < 50


# ---------------------------------------------------------------- 9. labels
def test_paper_max_never_under_a_lower_bound_key():
    g = Guarantee("paper-max", "all unsafe", "computed-unsound", 0.1288, None, 0.8712, "Theorems 5.2/5.3")
    d = g.to_dict()
    assert "safety_probability_lower_bound" not in d and d["paper_formula_safety"] == 0.8712
    from netbarrier.analysis.published import check_published

    assert "safety_probability_lower_bound" not in json.dumps(check_published())
    assert '"useful"' not in json.dumps(check_published())


@pytest.mark.slow
def test_paper_numbers_only_for_the_paper_model():
    from netbarrier.analysis.published import is_paper_case_study

    assert is_paper_case_study(loads_model(ACC_TEXT, "acc.toml").network())
    ring = loads_model((ROOT / "examples" / "ring_road.toml").read_text(), "ring.toml")
    assert not is_paper_case_study(ring.network())
    assert not is_paper_case_study(cells(unfed="unfed_inputs = [9.5]").network())


def test_verify_ignores_how_a_certificate_was_searched(saved_certificates, tmp_path, capsys):
    base, model = saved_certificates
    saved = json.loads((base / "certificates.json").read_text())
    saved["certificates"][0]["options"]["solver_tolerance"] = 1e-7  # searched with looser solver settings
    path = tmp_path / "loose.json"
    path.write_text(json.dumps(saved))
    capsys.readouterr()
    assert main(["verify", str(path), str(model)]) == 0
