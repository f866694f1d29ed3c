"""The benchmarks' row logic (issue 19): a failed peer or a failed case is a row with its status."""

import importlib.util
import math
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def load(name):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def row(name="acc_approach_A_degree4", build=0.5, solve=1.5):
    return {"name": name, "build_s": build, "solve_s": solve, "objective": 0.25, "target": True, "backends": {}}


def test_a_failed_peer_is_a_row_with_its_status_and_no_ratio():
    sos_core = load("sos_core")
    for sent in ({"error": "ZeroDivisionError: float division by zero"}, ZeroDivisionError("float division by zero"),
                 (0.1, 0.2, None), (0.1, 0.2, math.nan)):
        outcome = sos_core.peer_outcome(sent)
        assert outcome["status"] == "failed" and outcome["reason"]
        r = row()
        sos_core.apply_peer(r, outcome, 600.0)
        assert r["peer_status"] == "failed" and r["peer_total_s"] is None and r["peer_objective"] is None
        assert "peer failed: " + outcome["reason"] in sos_core.row_line(r)
        assert sos_core.acc_speedup([r]) == (None, False)  # no ratio against a failed peer


def test_solved_and_timed_out_peers_give_their_ratios():
    sos_core = load("sos_core")
    solved = row()
    sos_core.apply_peer(solved, sos_core.peer_outcome((1.0, 7.0, 0.25)), 600.0)
    assert solved["peer_status"] == "solved" and solved["peer_total_s"] == 8.0
    assert sos_core.acc_speedup([solved]) == (4.0, False) and "ratio    4.0x" in sos_core.row_line(solved)
    late = row()
    sos_core.apply_peer(late, {"status": "timeout"}, 600.0)
    assert sos_core.acc_speedup([late]) == (300.0, True) and "did not finish in 600s" in sos_core.row_line(late)
    zero = row(build=0.0, solve=0.0)  # a zero time divides nothing
    sos_core.apply_peer(zero, sos_core.peer_outcome((1.0, 1.0, 0.25)), 600.0)
    assert sos_core.acc_speedup([zero]) == (None, False) and "ratio" not in sos_core.row_line(zero)


@pytest.mark.slow
def test_the_controlled_van_der_pol_strategy_is_certified_below_a_percent_and_its_runs_stay_below():
    """Issue 31's nonlinear target: the grid strategy of the controlled van der Pol row (where the input held at 0
    gives no useful bound) is certified <= 0.01 and the Monte Carlo of its written table stays below the bound."""
    from netbarrier.interfaces.model_file import loads_model
    from netbarrier.orchestration.strategies import judge_strategies, synthesize_strategies

    bench = load("grid_strategies")
    model = loads_model(bench.VAN_DER_POL, "vdp.toml")
    results = synthesize_strategies(model, 4)
    report = judge_strategies(model, results, 2000)
    assert report.bound is not None and report.bound <= 0.01
    assert report.frequency.frequency <= report.bound and not report.contradicted
