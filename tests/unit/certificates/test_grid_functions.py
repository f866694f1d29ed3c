"""The grid kind on non-polynomial models (SPEC 2.5.3): bounds above and close to the numerical truth of the
scalar chain (Nyström quadrature of the kernel), the arb re-check of the mean, and the kinds that say they do
not apply."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from oracles import first_passage_general, scalar_case_text
from netbarrier.certificates.grid import abstraction, certify_grid, grid_model, uniform_partition, validate_grid
from netbarrier.certificates.grid.certify import grid_bound
from netbarrier.enums import CertificateStatus
from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.math.expression import Expression
from netbarrier.options import CertificationOptions

SLOW = pytest.mark.slow  # over ~1.5 s each (the refinement to 600 cells)
CASES = [  # (dynamics, law, oracle mean, noise std); measured bound / truth: 1.11, 1.13, 1.007, 1.009, 1.10
    pytest.param(("0.5*sin(2*x) + 0.1*n", None, lambda x: 0.5 * np.sin(2 * x), 0.1), marks=SLOW),
    pytest.param(("0.9*tanh(1.2*x) + 0.1*n", None, lambda x: 0.9 * np.tanh(1.2 * x), 0.1), marks=SLOW),
    ("max(-0.5, min(0.5, 1.3*x)) + 0.1*n", None, lambda x: np.clip(1.3 * x, -0.5, 0.5), 0.1),
    pytest.param(("1.2*x + u + 0.25*n", "-0.6*atan(2*x_hat)", lambda x: 1.2 * x - 0.6 * np.arctan(2 * x), 0.25),
                 marks=SLOW),
    pytest.param(("piecewise(x, 0.8*x, 0.6*x) + exp(-4*x^2)*0.05 + 0.1*n", None,
                  lambda x: np.where(x >= 0, 0.8 * x, 0.6 * x) + 0.05 * np.exp(-4 * x ** 2), 0.1), marks=SLOW),
]


def _model(dynamics, law, T=10):
    return loads_model(scalar_case_text(dynamics, ("gaussian", 1.0), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)],
                                        (-0.3, 0.3), T, True, law), "functions.toml")


def _parts(model):
    sub, est = model.subsystem("cell")
    return sub, est, model.controller_of("cell", (), "A")


@pytest.mark.parametrize("case", CASES, ids=["sin", "tanh", "saturation", "atan-law", "piecewise-exp"])
def test_the_grid_bound_of_a_non_polynomial_chain_is_above_and_close_to_the_truth(case):
    dynamics, law, mean, std = case
    model = _model(dynamics, law)
    result = certify_grid(*_parts(model), model.certificate.for_search(kind="grid"), max_cells=600,
                          time_budget_s=120.0)
    assert result.status is CertificateStatus.VERIFIED, result.reason
    truth = first_passage_general(mean, ("gaussian", std), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)], 10,
                                  np.linspace(-0.3, 0.3, 13), True, nodes=500).max()
    assert truth > 1e-6  # a probability the grid must resolve, not its tail floor
    assert truth * (1 - 1e-3) <= result.bound <= 1.3 * truth, (result.bound, truth)
    assert result.validation["passed"] and result.validation["bellman_checked"] > 0


def test_the_arb_recheck_rejects_a_mean_enclosure_that_misses_the_exact_one():
    model = _model("0.5*sin(2*x) + 0.1*n", None, T=5)
    gm = grid_model(*_parts(model))
    assert isinstance(gm.mean[0], Expression)
    chain = abstraction(gm, uniform_partition(gm, [60]), True)
    bound, v0, v1 = grid_bound(chain, 5, False)
    opts = CertificationOptions(horizon=5)
    assert validate_grid(gm, chain, bound, v0, v1, opts)["passed"]
    chain.mean_hi[:] = chain.mean_lo  # every enclosure shrunk to its lower end: wrong wherever sin varies
    report = validate_grid(gm, chain, bound, v0, v1, opts)
    assert not report["passed"] and "misses the exact one" in report["failure"]


def test_the_sos_kinds_named_for_a_non_polynomial_model_exit_2_with_one_line(tmp_path, capsys):
    text = scalar_case_text("0.5*sin(2*x) + 0.1*n", ("gaussian", 1.0), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)],
                            (-0.3, 0.3), 5, True, None, kinds='["barrier"]')
    path = tmp_path / "sin.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the SOS kinds need polynomial maps" in err and "sin(2.0*x)" in err
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "not polynomial (cell.dynamics[0] = 0.5*sin(2.0*x) + 0.1*n)" in out and "do not apply" in out
    path.write_text(text.replace('kinds = ["barrier"]', 'kinds = ["tube"]'))
    assert main(["run", str(path), "--out", str(tmp_path / "out2"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the tube kinds need polynomial maps" in err


@pytest.mark.slow
def test_a_non_polynomial_grid_certificate_round_trips_through_the_cache_and_the_certificate_file(tmp_path,
                                                                                                  capsys):
    path = tmp_path / "sin.toml"
    path.write_text(scalar_case_text("0.5*sin(2*x) + 0.3*n", ("gaussian", 1.0), (-1.0, 1.0),
                                     [(-1.0, -0.9), (0.9, 1.0)], (-0.3, 0.3), 5, True, None,
                                     certificate="grid_max_cells = 300"))
    cache = tmp_path / "cache"
    for k in range(2):  # solved, then read back from the cache and re-checked on its saved partition
        assert main(["run", str(path), "--out", str(tmp_path / f"out{k}"), "--cache", str(cache), "--json",
                     "--quiet"]) == 0
    first, second = (line for line in capsys.readouterr().out.strip().splitlines() if line.startswith("{"))
    import json

    bounds = [json.loads(t)["guarantees"][0]["failure_probability_upper_bound"] for t in (first, second)]
    assert bounds[0] == bounds[1] and 0 < bounds[0] < 1
    assert main(["synthesize", "--no-design", str(path), "--out", str(tmp_path / "saved"), "--quiet"]) == 0
    assert main(["verify", str(tmp_path / "saved" / "certificates.json"), str(path)]) == 0
    assert "grid" in capsys.readouterr().out


def test_a_saved_certificate_with_a_saturated_law_verifies_and_refuses_another_law(tmp_path, capsys):
    law = "max(-0.8, min(0.8, -0.6*x_hat))"
    text = scalar_case_text("1.2*x + u + 0.3*n", ("gaussian", 1.0), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)],
                            (-0.3, 0.3), 5, True, law, certificate="grid_max_cells = 300\ninput_bounds = true")
    path, other = tmp_path / "sat.toml", tmp_path / "other.toml"
    path.write_text(text)
    other.write_text(text.replace("-0.6*x_hat", "-0.5*x_hat"))
    assert main(["synthesize", "--no-design", str(path), "--out", str(tmp_path / "saved"), "--quiet"]) == 0
    saved = tmp_path / "saved" / "certificates.json"
    assert main(["verify", str(saved), str(path)]) == 0
    assert main(["verify", str(saved), str(other)]) == 1
    assert "differs from the model's law" in capsys.readouterr().out


@pytest.mark.slow
@settings(max_examples=6, deadline=None)
@given(a=st.floats(0.2, 0.9), b=st.floats(0.5, 3.0), c=st.floats(-0.4, 0.4), s=st.floats(0.5, 1.2),
       std=st.floats(0.08, 0.25))
def test_no_false_guarantee_on_random_non_polynomial_chains(a, b, c, s, std):
    """The grid bound is never below the quadrature truth (soundness on a family of random means)."""
    a, b, c, s, std = (round(v, 3) for v in (a, b, c, s, std))
    dynamics = f"{a}*sin({b}*x) + {c}*tanh(x) + max(-{s}, min({s}, 0.3*x)) - 0.3*x + {std}*n"

    def mean(x):
        return a * np.sin(b * x) + c * np.tanh(x) + np.clip(0.3 * x, -s, s) - 0.3 * x

    model = _model(dynamics, None, T=6)
    result = certify_grid(*_parts(model), model.certificate.for_search(kind="grid"), max_cells=300,
                          time_budget_s=120.0)
    assert result.status is CertificateStatus.VERIFIED, result.reason
    truth = first_passage_general(mean, ("gaussian", std), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)], 6,
                                  np.linspace(-0.3, 0.3, 25), True, nodes=500).max()
    assert result.bound >= truth * (1 - 1e-3), (dynamics, result.bound, truth)
