"""Reach-avoid on the grid (SPEC 2.7, issue 30 item 2): the single-system event (reaching the target ends the
run) and the network event (reach by T and stay safe throughout) against exact truths by fine quadrature,
the simulator's events on a deterministic run, and the bad inputs."""

import json

import numpy as np
import pytest
from scipy.stats import norm

from netbarrier.analysis.simulate import simulate
from netbarrier.certificates.grid import certify_grid
from netbarrier.interfaces.cli import main
from netbarrier.interfaces.model_file import loads_model
from netbarrier.theory.events import Event, certified_event

DRIFT, SIGMA = 0.25, 0.2
X_LO, X_HI, UNSAFE_HI, TARGET_LO = -1.0, 2.0, -0.8, 1.2

MODEL = """
[model]
name = "reach_1d"
horizon = {T}
[types.cell]
states = ["x"]
inputs = []
process_noise = ["n"]
dynamics = ["x + {drift} + {sigma}*n"]
internal_output = ["x"]
[types.cell.sets]
state = {{ lower = [-1.0], upper = [2.0] }}
input = {{ lower = [], upper = [] }}
initial = {{ lower = [-0.2], upper = [0.2] }}
unsafe = [{{ lower = [-1.0], upper = [-0.8] }}]
target = {target}
[types.cell.noise]
process = {{ kind = "gaussian", std = [1.0] }}
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = {count}
topology = "none"
[certificate]
domain = "{domain}"
approaches = ["A"]
grid_max_cells = 600
{kinds}
[simulation]
runs = 4000
seed = 3
"""


def _text(count=1, T=8, target="[{ lower = [1.2], upper = [2.0] }]", domain="strict", kinds="", sigma=SIGMA):
    return MODEL.format(T=T, drift=DRIFT, sigma=sigma, target=target, count=count, domain=domain, kinds=kinds)


def _truth(x0, T, network: bool, n=1501):
    """``P(fail)`` from ``x0`` by quadrature of the transition density on a fine grid: failure is leaving
    ``X`` or entering ``X_b``; single: not reaching the target (absorbing) within T; network: not reached
    by T, or failing at any time (after reaching: must stay in ``X`` off ``X_b``)."""
    mid = np.linspace(UNSAFE_HI, TARGET_LO, n)      # neither unsafe nor target
    tgt = np.linspace(TARGET_LO, X_HI, n)           # the target (safe)

    def weights(ys):
        w = np.full(n, ys[1] - ys[0])
        w[0] = w[-1] = w[0] / 2
        return w

    def kernel(x, ys):  # trapezoid weights times the density of x+ at ys from each x
        m = np.asarray(x, float)[:, None] + DRIFT
        return norm.pdf((ys[None, :] - m) / SIGMA) / SIGMA * weights(ys)

    def out(x):
        m = np.asarray(x, float) + DRIFT
        return norm.cdf((UNSAFE_HI - m) / SIGMA) + norm.sf((X_HI - m) / SIGMA)

    k_mm, k_mt, k_tm, k_tt = kernel(mid, mid), kernel(mid, tgt), kernel(tgt, mid), kernel(tgt, tgt)
    o_mid, o_tgt = out(mid), out(tgt)
    v_mid, r_mid, r_tgt = np.ones(n), np.zeros(n), np.zeros(n)  # V_T: unreached 1, reached and safe 0
    for _ in range(T - 1):
        into_target = k_mt @ r_tgt if network else 0.0
        v_mid = o_mid + k_mm @ v_mid + into_target
        if network:  # the reached copy: stay safe until T
            r_mid, r_tgt = o_mid + k_mm @ r_mid + k_mt @ r_tgt, o_tgt + k_tm @ r_mid + k_tt @ r_tgt
    x0 = np.atleast_1d(x0)
    into_target = kernel(x0, tgt) @ r_tgt if network else 0.0
    return out(x0) + kernel(x0, mid) @ v_mid + into_target


@pytest.mark.slow
@pytest.mark.parametrize("network", [False, True], ids=["single", "network"])
def test_the_grid_bounds_the_reach_avoid_event_from_above_and_close(network):
    model = loads_model(_text(count=2 if network else 1), "reach.toml")
    assert model.reach == ("network" if network else "single")
    sub, est = model.subsystem("cell")
    result = certify_grid(sub, est, None, model.certificate, max_cells=600)
    truth = float(_truth(np.linspace(-0.2, 0.2, 21), 8, network).max())
    assert result.verified, result.reason
    assert truth <= result.bound <= 1.15 * truth, (result.bound, truth)
    if network:  # staying safe after reaching costs something: the network event is the larger
        assert truth > float(_truth(np.linspace(-0.2, 0.2, 21), 8, False).max()) + 1e-3


def test_the_events_decide_reach_avoid_from_the_first_times_by_hand():
    """Zero noise, x(0) = 0, steps of 0.25: x = 1.25 at k = 5 is the first time in G = [1.2, 2]."""
    text = _text(sigma=0.0).replace("initial = { lower = [-0.2], upper = [0.2] }", "initial = { lower = [0.0], upper = [0.0] }")
    net = loads_model(text, "reach.toml").network("A")
    for horizon, missed in ((4, True), (5, False), (8, False)):
        r = simulate(net, 3, horizon, rng=0)
        assert r.events["unsafe_or_exit_before_target"].count == (3 if missed else 0), horizon
        assert r.events["miss_or_unsafe_or_exit"].count == (3 if missed else 0), horizon
    # after reaching, the single event is over; the network event still counts leaving X (x = 2.25 at k = 9)
    r = simulate(net, 3, 9, rng=0)
    assert r.events["unsafe_or_exit_before_target"].count == 0 and r.events["miss_or_unsafe_or_exit"].count == 3
    assert certified_event("A", "assumed", False, "single") is Event.UNSAFE_OR_EXIT_BEFORE_TARGET
    assert certified_event("A", "strict", True, "network") is Event.MISS_OR_UNSAFE_OR_INPUT_OR_EXIT


@pytest.mark.slow
def test_a_reach_avoid_run_certifies_with_the_grid_and_its_monte_carlo_lies_below(tmp_path, capsys):
    path = tmp_path / "reach.toml"
    path.write_text(_text(count=2, T=6))  # T = 6: reached by k = 5, before the drift leaves X (k = 8)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "reach-avoid >= " in printed and "does not reach its target" in printed
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    sound = summary["guarantees"][0]
    assert sound["status"] == "verified" and sound["event_id"] == "miss_or_unsafe_or_exit"
    frequency = summary["monte_carlo"]["A"]["events"]["miss_or_unsafe_or_exit"]["frequency"]
    assert 0.05 < frequency <= sound["failure_probability_upper_bound"]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "the barrier kind bounds safety only, not a reach-avoid target" in report
    assert "the tube bounds safety only" in report
    assert "for a reach-avoid target, the target is reached without failing" in report
    assert "<th>reach-avoid</th>" in (tmp_path / "out" / "report.html").read_text()


@pytest.mark.parametrize("target, kinds, approaches, match", [
    ("[{ lower = [1.2], upper = [2.5] }]", "", None, "target[0]: the target box is not inside the state set X"),
    ("[{ lower = [-0.8], upper = [0.0] }]", "", None, "target[0]: the target box meets the unsafe set X_b"),
    ("[]", "", None, "target"),
    ("[{ lower = [1.2], upper = [2.0] }]", 'kinds = ["tube"]', None, "the tube bounds safety only"),
    ("[{ lower = [1.2], upper = [2.0] }]", 'kinds = ["barrier"]', None, "bounds safety only"),
])
def test_bad_reach_avoid_inputs_exit_2_with_one_line(tmp_path, capsys, target, kinds, approaches, match):
    path = tmp_path / "reach.toml"
    path.write_text(_text(target=target, kinds=kinds))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "Traceback" not in err and len(err.splitlines()) == 1, err


def test_approach_b_is_refused_for_a_target(tmp_path, capsys):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[3] / "examples" / "acc_platoon_estimated.toml").read_text()
    assert 'approaches = ["A", "B"]' in text
    unsafe = "unsafe = [                                                    # X_b"
    path = tmp_path / "reach.toml"
    path.write_text(text.replace(unsafe, "target = [{ lower = [1.5, -0.5], upper = [2.5, 0.5] }]\n" + unsafe))
    assert main(["check", str(path)]) == 2
    assert "a reach-avoid target is a set of true states" in capsys.readouterr().err


def test_grid_strategies_say_they_do_not_bound_a_reach_avoid_target():
    from netbarrier.certificates.grid.strategy import synthesize_strategy

    text = _text().replace('inputs = []', 'inputs = ["u"]').replace("x + 0.25 + 0.2*n", "x + u + 0.2*n")
    text = text.replace("input = { lower = [], upper = [] }", "input = { lower = [-0.3], upper = [0.3] }")
    model = loads_model(text + '[types.cell.controllers]\nA = ["0.25"]\n', "reach.toml")
    sub, est = model.subsystem("cell")
    result = synthesize_strategy(sub, est, model.certificate, 3)
    assert result.status.value == "unavailable" and "reach-avoid" in result.reason


def test_a_constant_law_on_the_bound_of_u_passes_the_input_check_exactly():
    """u = -1 with U = [-1, 1]: its lower constraint is the zero polynomial (the SOS program refused it,
    and the run exited 2); now compared exactly: inside on both sides; u = -1.5 is outside below."""
    from netbarrier.certificates.input_bounds import check_input_bounds

    text = _text().replace('inputs = []', 'inputs = ["u"]').replace("x + 0.25 + 0.2*n", "x + 0.1*u + 0.2*n")
    text = text.replace("input = { lower = [], upper = [] }", "input = { lower = [-1.0], upper = [1.0] }")
    for law, inside in (("-1.0", (True, True)), ("-1.5", (True, False))):
        model = loads_model(text + f'[types.cell.controllers]\nA = ["{law}"]\n', "reach.toml")
        sub, est = model.subsystem("cell")
        checks = check_input_bounds(sub, est, model.controller_of("cell", (), "A"))
        assert [c.side for c in checks] == ["upper", "lower"]
        assert tuple(c.certified for c in checks) == inside


def test_a_refinement_that_runs_out_of_entries_keeps_the_best_partition(monkeypatch):
    """The next partition above MAX_ENTRIES ended the search with an UnboundLocalError (its reason was
    never set): now the last built partition's validated bound stands, and the reason says why it stopped."""
    import importlib

    abstraction_module = importlib.import_module("netbarrier.certificates.grid.abstraction")

    model = loads_model(_text(), "reach.toml")
    sub, est = model.subsystem("cell")
    monkeypatch.setattr(abstraction_module, "MAX_ENTRIES", 60_000)
    result = certify_grid(sub, est, None, model.certificate, max_cells=600)
    assert result.verified and "the next partition could not be built" in result.stopped
    assert result.entries <= 60_000 and len(result.history) >= 2


def test_a_reach_avoid_refinement_stays_within_the_joint_budget():
    """Reach-avoid renumbers the joint rows, so its refinement may not count on a factored-only abstraction:
    with ``factored=False`` the budget is the joint entries' alone (a finer, factored-only partition made the
    next build fail and the search stop a partition early: van der Pol 0.966 instead of 0.918)."""
    from pathlib import Path

    from netbarrier.certificates.grid import grid_model, uniform_partition
    from netbarrier.certificates.grid.certify import entry_budget, estimated_entries, fits_budget
    from netbarrier.interfaces.model_file import load_model

    model = load_model(Path(__file__).resolve().parents[3] / "examples" / "arch_comp" / "van_der_pol_reach.toml")
    sub, est = model.subsystem("oscillator")
    gm = grid_model(sub, est, None)
    T = model.horizon
    seen = set()
    for slabs in range(20, 400, 20):
        p = uniform_partition(gm, [slabs, slabs])
        joint_only = fits_budget(gm, p, T, factored=False)
        assert joint_only == (estimated_entries(gm, p) <= entry_budget(T))
        assert fits_budget(gm, p, T) >= joint_only
        seen.add((joint_only, fits_budget(gm, p, T)))
    assert (False, True) in seen  # a partition only the factored budget admits


REACH_2D = """
[model]
name = "reach_2d"
horizon = 8
[types.cell]
states = ["x", "y"]
inputs = []
process_noise = ["n1", "n2"]
dynamics = ["x + 0.2 + 0.1*n1", "0.9*y + 0.1*n2"]
internal_output = ["x"]
[types.cell.sets]
state = { lower = [-1.0, -1.0], upper = [2.0, 1.0] }
input = { lower = [], upper = [] }
initial = { lower = [-0.2, -0.2], upper = [0.2, 0.2] }
unsafe = [{ lower = [-1.0, -1.0], upper = [-0.8, -0.8] }]
target = [{ lower = [1.2, -0.3], upper = [2.0, 0.3] }]
[types.cell.noise]
process = { kind = "gaussian", std = [1.0, 1.0] }
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
domain = "assumed"
approaches = ["A"]
grid_max_cells = 3000
"""


@pytest.mark.slow
def test_a_single_systems_reach_avoid_uses_the_factored_step_and_stays_above_its_monte_carlo():
    """2-D, one instance: the target cells absorbing at 0 in the factored step too (the marginals' exits count
    as failures: assumed mode is strict for reach-avoid); the validation redoes the exact nested step where it
    decided, and the worst start's Monte Carlo stays below the bound."""
    model = loads_model(REACH_2D, "reach2d.toml")
    sub, est = model.subsystem("cell")
    result = certify_grid(sub, est, None, model.certificate, max_cells=3000)
    assert result.verified and result.validation["factored_checked"] > 0, result.reason
    net = model.network("A")
    worst = max((simulate(net, 20000, 8, rng=k, start={"cell": [x, y, x, y]})
                 .events["unsafe_or_exit_before_target"].frequency, (x, y))
                for k, (x, y) in enumerate([(-0.2, -0.2), (-0.2, 0.2), (0.2, -0.2), (-0.2, 0.0)]))
    assert 0.01 < worst[0] <= result.bound <= 3 * worst[0], (worst, result.bound)
