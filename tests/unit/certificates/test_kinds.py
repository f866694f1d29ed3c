"""Certificate kinds beyond the static barrier, fully observed subsystems, and the library run()."""

import sys
from pathlib import Path

import numpy as np
import pytest

from netbarrier.certificates.barrier import synthesize_local_barrier
from netbarrier.options import CertificationOptions
from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.analysis.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
from oracles import first_passage_1d, scalar_exact_text  # noqa: E402

def scalar(a=0.9, sigma=0.1, T=10, x0=0.5, kinds='["barrier"]'):
    return loads_model(scalar_exact_text(a, sigma, 1.0, T, x0, kinds=kinds), "scalar.toml")


def exact_worst(a, sigma, T, x0):
    return max(first_passage_1d(a, sigma, 0.999, T, z) for z in np.linspace(0, x0, 5))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["barrier", "time-varying"])
def test_fully_observed_bound_is_above_the_exact_probability(kind):
    model = scalar()
    sub, est = model.subsystem("cell")
    assert est.exact and sub.measurement == ()
    r = synthesize_local_barrier(sub, est, model.controller_of("cell", (), "A"), "A",
                                 CertificationOptions(degree=6, domain="strict", horizon=10, kappa=1.0, alpha=0.0,
                                                      kinds=(kind,)))
    assert r.verified, r.reason
    truth = exact_worst(0.9, 0.1, 10, 0.5)
    assert truth <= r.delta().value < 1  # a ratio below 1 would be a soundness bug


@pytest.mark.slow
def test_time_varying_is_tighter_than_static_on_the_horizon():
    model = scalar()
    sub, est = model.subsystem("cell")
    ctrl = model.controller_of("cell", (), "A")
    opts = CertificationOptions(degree=8, domain="strict", horizon=10, kappa=1.0, alpha=0.0)
    static = synthesize_local_barrier(sub, est, ctrl, "A", opts)
    varying = synthesize_local_barrier(sub, est, ctrl, "A", opts.for_search(kind="time-varying"))
    assert varying.delta().value < static.delta().value
    assert varying.constants.decay_sum == 1.0  # no decay of one polynomial is claimed: no max form


def test_the_best_verified_kind_is_used_and_alternatives_are_listed():
    from netbarrier.orchestration.pipeline import certify_approach

    model = scalar(kinds='["barrier", "time-varying"]')
    report = certify_approach(model, "A")
    kinds = {a["kind"]: a["delta_i"] for a in report.alternatives}
    assert set(kinds) == {"barrier", "time-varying"}
    (_, _, _, best), = report.locals
    assert best.options.kind == min(kinds, key=kinds.get)
    assert report.guarantees[0].delta == pytest.approx(min(kinds.values()))
    assert report.guarantees[1].status == "not-applicable"  # paper-max needs a static barrier


def test_fully_observed_simulation_keeps_estimate_equal_to_state():
    mc = simulate(scalar().network("A"), 50, 10, rng=3, record="x1", record_runs=5)
    np.testing.assert_array_equal(mc.states, mc.estimates)
    assert mc.inputs.shape == (5, 10, 0)  # verification only: no inputs


def test_exact_kind_refuses_approach_b_and_estimator_data():
    text = scalar_exact_text(0.9, 0.1, 1.0, 10, 0.5)
    with pytest.raises(ValueError, match="approach B"):
        loads_model(text.replace('kinds = ["barrier"]', 'kinds = ["barrier"]\napproaches = ["A", "B"]'), "s.toml")
    with pytest.raises(ValueError, match="estimator.gain"):
        loads_model(text.replace('kind = "exact"', 'kind = "exact"\ngain = [[1.0]]'), "s.toml")
    with pytest.raises(ValueError, match="certificate.kinds"):
        loads_model(text.replace('kinds = ["barrier"]', 'kinds = ["barrier", "sometimes"]'), "s.toml")


@pytest.mark.slow
def test_tube_kind_certifies_the_estimated_platoon(tmp_path):
    """SPEC 8's realistic initial estimate: the network tube certifies the strict event."""
    from netbarrier.orchestration.pipeline import certify_approach

    text = (ROOT.parent / "examples" / "acc_platoon_estimated.toml").read_text()
    model = loads_model(text.replace("count = 1000", "count = 3").replace('kinds = ["barrier", "tube"]',
                                                                          'kinds = ["tube"]'), "est3.toml")
    report = certify_approach(model, "A")
    sound = report.guarantees[0]
    assert sound.status == "verified" and sound.constants["kind"] == "tube"
    assert sound.event_id == "unsafe_or_exit" and 0 < sound.delta < 1e-8
    mc = simulate(model.network("A"), 300, model.horizon, rng=1)
    assert mc.events["unsafe_or_exit"].count == 0


@pytest.mark.slow
def test_cli_run_prints_progress_and_paths(tmp_path, capsys):
    path = tmp_path / "scalar.toml"
    path.write_text(scalar_exact_text(0.9, 0.1, 1.0, 5, 0.5))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--runs", "200"]) == 0
    captured = capsys.readouterr()
    phases = [line.split("] ", 1)[1].split(":")[0] for line in captured.err.splitlines() if line.startswith("[")]
    assert phases[:2] == ["model", "local problems"] and "Monte Carlo" in phases and "witnesses" in phases
    assert phases[-1] == "report"
    assert f"report: {tmp_path / 'out' / 'report.html'}" in captured.out
    assert main(["run", str(path), "--runs", "50", "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_library_run_result():
    import netbarrier as nb

    from netbarrier.interfaces.report import summary_card

    result = nb.run(scalar(T=5), nb.RunOptions(runs=100, witnesses=False))
    assert result.exit_status == 0 and "RunResult(model='scalar'" in repr(result)
    card = summary_card(result)  # what a notebook shows: IPython.display.HTML(summary_card(result))
    assert "nb-card" in card and "0.949802" in card  # the certified safety of the sound union


@pytest.mark.slow
def test_check_and_simulate_summaries(tmp_path, capsys):
    hetero = ROOT.parent / "examples" / "platoon_heterogeneous.toml"
    assert main(["check", str(hetero)]) == 0
    out = capsys.readouterr().out
    assert "the first 5 of 1000 distinct subsystems" in out and len(out.splitlines()) < 40
    path = tmp_path / "scalar.toml"
    path.write_text(scalar_exact_text(0.9, 0.1, 1.0, 5, 0.5))
    assert main(["simulate", str(path), "--runs", "20", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "unsafe_or_exit" in out and "frequency" in out
    assert main(["simulate", str(path), "--runs", "20", "--quiet", "--json"]) == 0
    assert capsys.readouterr().out.startswith("{")
