"""Witnesses (SPEC 7.1): the statistical lower side of the bracket, and simulate(start=...)."""

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import beta, norm

from netbarrier.errors import ModelError
from netbarrier.theory.events import Event
from netbarrier.interfaces.model_file import loads_model
from netbarrier.analysis.simulate import simulate
from netbarrier.analysis.witness import Witness, _classes, _floor_sig, clopper_pearson_lower, find_witness

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


def _acc(count=3, file="acc_platoon.toml"):
    text = (EXAMPLES / file).read_text()
    assert "count = 1000" in text
    return loads_model(text.replace("count = 1000", f"count = {count}"), file).network("A")


# x+ = a x + sigma n, unsafe |x| >= c, X_a = [-1, 1]; controller 0 and a zero-gain estimator
A, SIGMA, C = 1.1, 0.2, 1.2
LINEAR = f"""
[model]
name = "linear_1d"
horizon = 1

[types.lin]
states = ["x"]
inputs = ["u"]
process_noise = ["n"]
parameters = {{ a = {A}, sigma = {SIGMA} }}
dynamics = ["a*x + 0*u + sigma*n"]
internal_output = ["x"]
measurement = ["x"]

[types.lin.sets]
state = {{ lower = [-5.0], upper = [5.0] }}
input = {{ lower = [-1.0], upper = [1.0] }}
initial = {{ lower = [-1.0], upper = [1.0] }}
unsafe = [{{ lower = [-5.0], upper = [-{C}] }}, {{ lower = [{C}], upper = [5.0] }}]

[types.lin.noise]
process = {{ kind = "gaussian", std = [1.0] }}

[types.lin.estimator]
kind = "luenberger"
gain = [[0.0]]

[types.lin.controllers]
A = ["0"]

[network]
type = "lin"
count = 1
topology = "none"
"""


def _in_pairs(pairs, x, xh, tol=1e-12):
    """Membership in I0 from the InitialPairs bounds."""
    x, xh = np.asarray(x), np.asarray(xh)
    ok = np.all(x >= pairs.state.lower - tol) and np.all(x <= pairs.state.upper + tol)
    ok &= np.all(xh >= pairs.estimate.lower - tol) and np.all(xh <= pairs.estimate.upper + tol)
    if pairs.error is not None:
        ok &= np.all(xh - x >= pairs.error.lower - tol) and np.all(xh - x <= pairs.error.upper + tol)
    return bool(ok)


def test_acc_paper_setting_strict_witness_leaves_x():
    # SPEC 8: with x_hat(0) anywhere in X_a, every affine law has an initial pair that leaves X;
    # with noise std 0.01 the worst pair fails in (nearly) every run
    net = _acc(3)  # one pair shared by the three vehicles (joint_dimension=0; the joint start is tested below)
    w = find_witness(net, 10, Event.UNSAFE_OR_EXIT, runs=1000, search_runs=200, budget=40, rng=0, joint_dimension=0)
    assert isinstance(w, Witness)
    assert w.lower_bound > 0.9 and w.lower_bound <= w.frequency
    assert w.runs == 1000 and w.count == round(w.frequency * 1000)
    assert len(w.points) == 1 and w.points[0].label == "vehicle" and len(w.points[0].instances) == 3
    pairs = net.instances[0].subsystem.initial_pairs
    assert _in_pairs(pairs, w.points[0].x0, w.points[0].xh0)
    line = w.describe()
    assert line.startswith("from (d, v, d_hat, v_hat) = (") and "P(unsafe_or_exit) >= 0.9" in line
    assert "statistical, not a guarantee" in line and "\n" not in line
    d = w.to_dict()
    assert d["event"] == "unsafe_or_exit" and d["points"][0]["x0"] == list(w.points[0].x0)
    assert d["search"]["evaluations"] == w.search_evaluations >= 1
    # the witness reproduces through simulate(start=...) on a fresh seed
    again = simulate(net, 500, 10, rng=123, start=w.start())
    assert again.events["unsafe_or_exit"].frequency > 0.9


def test_event_never_seen_has_zero_lower_bound():
    net = _acc(3)
    w = find_witness(net, 10, "unsafe_before_exit", runs=300, search_runs=50, budget=8, rng=0)
    assert w.event is Event.UNSAFE_BEFORE_EXIT
    assert w.count == 0 and w.lower_bound == 0.0
    assert "P(unsafe_before_exit) >= 0 " in w.describe()
    assert w.search_evaluations <= w.search_vertices + 8 and w.search_vertices <= 64  # max_vertices, then the budget


def test_linear_gaussian_worst_point_and_exact_probability():
    net = loads_model(LINEAR, "linear_1d").network("A")
    # T = 1: P(|a x0 + sigma n| >= c), largest at |x0| = 1 (the boundary of X_a)
    exact = norm.cdf((A - C) / SIGMA) + norm.cdf((-C - A) / SIGMA)   # ~0.3085
    w = find_witness(net, 1, Event.SOME_UNSAFE, runs=20000, search_runs=200, budget=40, rng=1)
    (point,) = w.points
    assert abs(abs(point.x0[0]) - 1.0) < 1e-12
    assert w.lower_bound <= exact
    assert w.lower_bound >= exact - 0.02          # 99.9 % CP margin at 20000 runs is ~0.010
    assert abs(w.frequency - exact) < 4 * np.sqrt(exact * (1 - exact) / 20000)


def test_clopper_pearson_lower_against_beta():
    assert clopper_pearson_lower(999, 1000, 0.999) == pytest.approx(beta.ppf(0.001, 999, 2), rel=1e-12)
    assert clopper_pearson_lower(37, 200, 0.95) == pytest.approx(beta.ppf(0.05, 37, 164), rel=1e-12)
    assert clopper_pearson_lower(0, 50) == 0.0
    # count == runs: (1 - confidence)^(1 / runs)
    assert clopper_pearson_lower(1000, 1000, 0.999) == pytest.approx(0.001 ** (1 / 1000), rel=1e-12)
    with pytest.raises(ModelError):
        clopper_pearson_lower(3, 2)
    assert _floor_sig(0.99659) == "0.996" and _floor_sig(1.234e-4) == "0.000123" and _floor_sig(0.0) == "0"
    # just below a 3-digit value: the old floor(p / 10**e + 1e-9) printed 0.268 > p (issue 19 item 1)
    for p in (0.2679999999999, 0.0012299999999999, 0.9989999999999):
        assert float(_floor_sig(p)) <= p
    assert _floor_sig(0.2679999999999) == "0.267" and _floor_sig(1.0) == "1"


def test_deterministic_for_a_seed_and_global_state_untouched():
    net = _acc(3)
    np.random.seed(7)
    state = np.random.get_state()[1].copy()
    kwargs = dict(runs=400, search_runs=60, budget=12)
    a = find_witness(net, 10, Event.UNSAFE_OR_EXIT, rng=5, **kwargs).to_dict()
    b = find_witness(net, 10, Event.UNSAFE_OR_EXIT, rng=5, **kwargs).to_dict()
    c = find_witness(net, 10, Event.UNSAFE_OR_EXIT, rng=np.random.default_rng(5), **kwargs).to_dict()
    for d in (a, b, c):
        d.pop("seconds")
    assert a == b == c
    assert np.array_equal(np.random.get_state()[1], state)


def test_parametrisation_stays_in_bounded_error_i0():
    net = _acc(2, "acc_platoon_estimated.toml")
    (cls,) = _classes(net)
    pairs = cls.pairs
    assert pairs.error is not None
    for u in np.random.default_rng(0).random((500, 4)):
        p = cls.to_point(u)
        assert _in_pairs(pairs, p[:2], p[2:])
        assert np.allclose(cls.to_point(cls.to_cube(p)), p)
    for v in pairs.vertices():
        assert np.allclose(cls.to_point(cls.to_cube(v)), v)
    w = find_witness(net, 10, Event.UNSAFE_OR_EXIT, runs=200, search_runs=40, budget=6, rng=0, max_vertices=5)
    assert w.search_vertices == 5 and w.search_evaluations <= 11
    assert _in_pairs(pairs, w.points[0].x0, w.points[0].xh0)


def test_simulate_start_option():
    net = _acc(3)
    r = simulate(net, 4, 3, rng=0, start={"vehicle": [1.2, 0.1, 1.3, -0.1], "car2": [1.0, 0.0, 1.0, 0.0]},
                 record="car2", record_runs=4)
    assert np.allclose(r.states[:, 0], [1.0, 0.0]) and np.allclose(r.estimates[:, 0], [1.0, 0.0])
    r = simulate(net, 4, 3, rng=0, start={"vehicle": [1.2, 0.1, 1.3, -0.1]}, record="car1", record_runs=4)
    assert np.allclose(r.states[:, 0], [1.2, 0.1]) and np.allclose(r.estimates[:, 0], [1.3, -0.1])
    # the noise stream does not depend on start: same seed, same draws of I0 for unnamed instances
    # (car3 is last in the chain car1 -> car2 -> car3, so car1 does not see it)
    a = simulate(net, 4, 3, rng=0, record="car1", record_runs=4)
    b = simulate(net, 4, 3, rng=0, start={"car3": [1.0, 0.0, 1.0, 0.0]}, record="car1", record_runs=4)
    assert np.array_equal(a.states, b.states)
    with pytest.raises(ModelError, match="neither instances"):
        simulate(net, 2, 2, start={"truck": [1, 0, 1, 0]})
    with pytest.raises(ModelError, match="4 finite numbers"):
        simulate(net, 2, 2, start={"vehicle": [1, 0]})


def test_local_search_finds_an_interior_worst_estimate():
    # x+ = x + u + 0.5 n with u = 0.5 - x_hat^2, unsafe x >= 1.2: the worst pair is x0 = 1 (a face)
    # and x_hat0 = 0 (interior), P = Phi(0.6) ~ 0.726, where every vertex gives at most Phi(-1.4) ~ 0.08
    text = (LINEAR.replace('parameters = { a = 1.1, sigma = 0.2 }', 'parameters = { sigma = 0.5 }')
            .replace('"a*x + 0*u + sigma*n"', '"x + u + sigma*n"')
            .replace('input = { lower = [-1.0], upper = [1.0] }', 'input = { lower = [-2.0], upper = [2.0] }')
            .replace(f'unsafe = [{{ lower = [-5.0], upper = [-{C}] }}, {{ lower = [{C}], upper = [5.0] }}]',
                     'unsafe = { lower = [1.2], upper = [5.0] }')
            .replace('A = ["0"]', 'A = ["0.5 - x_hat^2"]'))
    assert "x_hat^2" in text and "sigma = 0.5" in text and "lower = [1.2]" in text
    net = loads_model(text, "interior").network("A")
    exact = lambda x0, xh0: norm.cdf((x0 + 0.5 - xh0 ** 2 - 1.2) / 0.5)
    w = find_witness(net, 1, Event.SOME_UNSAFE, runs=20000, search_runs=200, budget=40, rng=3)
    (point,) = w.points
    assert w.search_vertices == 4 and w.search_evaluations > 4
    assert abs(point.x0[0] - 1.0) < 1e-12 and abs(point.xh0[0]) <= 0.13
    truth = exact(point.x0[0], point.xh0[0])
    assert w.lower_bound <= truth <= exact(1.0, 0.0)
    assert w.lower_bound >= exact(1.0, 0.0) - 0.03


@pytest.mark.slow
def test_approach_b_witness_searches_approach_b_event():
    # issue 21 item 5: approach B's event (unsafe, or an estimate leaves X; the true state's exits are not
    # counted) gets its own witness; it is contained in approach A's event, run for run
    text = (EXAMPLES / "acc_platoon.toml").read_text().replace("count = 1000", "count = 3")
    net = loads_model(text, "acc_platoon.toml").network("B")
    w = find_witness(net, 10, Event.UNSAFE_OR_ESTIMATE_EXIT, runs=500, search_runs=100, budget=20, rng=2)
    assert w.event is Event.UNSAFE_OR_ESTIMATE_EXIT and "P(unsafe_or_estimate_exit) >= " in w.describe()
    assert _in_pairs(net.instances[0].subsystem.initial_pairs, w.points[0].x0, w.points[0].xh0)
    again = simulate(net, 500, 10, rng=5, start=w.start())
    b_count = again.events["unsafe_or_estimate_exit"].count
    assert b_count <= again.events["unsafe_or_exit"].count
    assert w.lower_bound > 0.5 and abs(again.events["unsafe_or_estimate_exit"].frequency - w.frequency) < 0.1


def test_the_witness_search_keeps_its_stated_time_limit(monkeypatch):
    """Issue 33 item 6: "at most 30 s" and the search took 40.7 s.  On a clock that advances one second per
    simulation of ``search_runs`` runs (the final runs: ``runs / search_runs`` seconds), no evaluation starts
    that, with the final runs, would end after ``max_seconds``."""
    import netbarrier.analysis.witness as witness

    clock = [0.0]
    real = witness.simulate

    def timed(network, runs, *args, **kwargs):
        clock[0] += runs / 50
        return real(network, runs, *args, **kwargs)

    monkeypatch.setattr(witness, "simulate", timed)
    monkeypatch.setattr(witness.time, "perf_counter", lambda: clock[0])
    w = find_witness(_acc(2, "acc_platoon_estimated.toml"), 10, Event.UNSAFE_OR_EXIT, runs=100, search_runs=50,
                     budget=40, rng=0, max_seconds=9.0)
    assert w.seconds <= 9.0 and w.search_evaluations == 7  # 7 evaluations + 2 s of final runs = 9 s; an 8th: 10 s


def test_witness_finds_the_narrow_region_of_certain_failure():
    # the integrator chain (examples/peers): certain failure only in about 1 x 0.6 x 0.1 of I0 = [-10, 10]^3;
    # from the grid's hint (9.8125, 9.8125, 10.05) the coordinate search stopped on a 50 % plateau (0.484)
    net = loads_model((EXAMPLES / "peers" / "integrator_chain.toml").read_text()).network("A")
    corners = [(9.8125, 9.8125), (9.8125, 10.05), (10.05, 9.8125), (10.05, 10.05), (9.8125, 9.28125),
               (9.28125, 10.05), (10.05, 9.28125), (9.28125, 9.8125)]  # the runner's first 8 grid hints
    hint = {"chain": [np.array([a, b, 10.05, a, b, 10.05]) for a, b in corners]}
    w = find_witness(net, 5, Event.UNSAFE_BEFORE_EXIT, runs=2000, rng=[1, 0], hints=hint, max_seconds=60)
    assert w.lower_bound >= 0.9, w.describe()
    assert all(-10 <= v <= 10 for v in w.points[0].x0)


def test_a_small_ring_searches_the_joint_start_where_the_shared_one_never_fails():
    """Two vehicles in a ring, strongly coupled (tau = 0.6), velocities starting anywhere in [-0.9, 0.9]:
    from one pair shared by both the coupling cancels and no run fails; with one ahead and one behind
    (a joint start, each instance its own pair) the pair fails in every run."""
    from oracles import scaled_acc_text

    text = scaled_acc_text((EXAMPLES / "acc_platoon_estimated.toml").read_text(), 2, tau=0.6, topology="ring")
    wide = "initial = { lower = [1.0, -0.9], upper = [1.5, 0.9] }"
    net = loads_model(text.replace("initial = { lower = [1.0, -0.4], upper = [1.5, 0.4] }", wide), "ring.toml").network("A")
    kwargs = dict(runs=1000, search_runs=200, budget=60, rng=0)
    shared = find_witness(net, 10, Event.UNSAFE_OR_EXIT, joint_dimension=0, **kwargs)
    joint = find_witness(net, 10, Event.UNSAFE_OR_EXIT, **kwargs)
    assert [p.label for p in shared.points] == ["vehicle"] and shared.count <= 10
    assert [p.label for p in joint.points] == ["car1", "car2"]
    assert joint.lower_bound >= 0.9
    v1, v2 = joint.points[0].x0[1], joint.points[1].x0[1]
    assert v1 * v2 < 0  # mixed signs: one vehicle faster than its set point, the other slower
    with pytest.raises(ModelError, match="joint_dimension"):
        find_witness(net, 10, Event.UNSAFE_OR_EXIT, joint_dimension=-1, **kwargs)
