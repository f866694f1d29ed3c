"""Models: noise, sets, subsystems, networks, Monte Carlo, figures (issue 3)."""

from pathlib import Path

import numpy as np
import pytest
from scipy import integrate
from scipy.stats import norm

from netbarrier.errors import ModelError
from netbarrier.interfaces.model_file import load_model
from netbarrier.models.network import (Edge, Instance, Network, check_internal_input_ranges, network_matrices,
    ring_edges)
from netbarrier.models.noise import GaussianNoise, MomentTableNoise, UniformNoise
from netbarrier.math import variables
from netbarrier.math.sets import Box, BoxUnion, inflate
from netbarrier.analysis.simulate import clopper_pearson_interval, simulate
from netbarrier.models.systems import (Subsystem, kalman_gain, linearize, luenberger, make_controller,
    place_observer_gain)

ROOT = Path(__file__).resolve().parents[3]
ACC = ROOT / "examples" / "acc_platoon.toml"


def test_gaussian_full_covariance_moments_isserlis():
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    g = GaussianNoise([0.5, -1.0], cov)
    m = g.moments([[1, 0], [1, 1], [2, 0], [2, 2]])
    # E[s1] = 0.5; E[s1 s2] = cov12 + mu1 mu2; E[s1^2] = cov11 + mu1^2
    assert m[0] == pytest.approx(0.5)
    assert m[1] == pytest.approx(0.6 + 0.5 * -1.0)
    assert m[2] == pytest.approx(2.0 + 0.25)
    z = GaussianNoise([0.0, 0.0], cov).moments([[2, 2]])[0]
    assert z == pytest.approx(2.0 * 1.0 + 2 * 0.6**2)  # Isserlis
    samples = g.sample(200_000, rng=3)
    np.testing.assert_allclose(np.cov(samples.T), cov, atol=0.02)


def test_uniform_and_table_moments():
    u = UniformNoise([-1.0, 2.0], [3.0, 2.0])
    m = u.moments([[2, 0], [1, 3]])
    assert m[0] == pytest.approx((27 + 1) / (3 * 4))
    assert m[1] == pytest.approx(1.0 * 8.0)
    t = MomentTableNoise({(2,): 0.25}, 1)
    assert t.moments([[0], [2]]).tolist() == [1.0, 0.25]
    with pytest.raises(ModelError, match="no entry"):
        t.moments([[4]])


def test_noise_validation():
    with pytest.raises(ModelError, match="positive semidefinite"):
        GaussianNoise([0, 0], [[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ModelError, match=">= 0"):
        GaussianNoise.from_std([-0.1])
    with pytest.raises(ModelError, match="empty"):
        UniformNoise([1.0], [0.0])


def test_sets_inflation_and_union():
    box = Box(("d", "v"), [0.0, -2.0], [0.5, -1.5])
    grown = inflate(box, 0.1, within=Box(("d", "v"), [0.0, -2.0], [3.5, 3.0]))
    assert grown.lower.tolist() == [0.0, -2.0] and grown.upper.tolist() == pytest.approx([0.6, -1.4])
    union = BoxUnion((box, Box(("d", "v"), [3, 2.5], [3.5, 3])))
    assert union.contains([[0.2, -1.8], [1.0, 0.0], [3.2, 2.7]]).tolist() == [True, False, True]


def test_acc_file_dynamics_match_spec_matrices():
    model = load_model(ACC)
    small = Network(model.network("A").instances[:3], tuple(e for e in model.edges[:2]))
    A_bar, B_bar, C_bar = network_matrices(small)
    A = np.array([[1.0, -1.0], [0.0, 1.0]])
    Aw = np.array([[0.0, 0.01], [0.0, 0.0]])
    expected = np.zeros((6, 6))
    for i in range(3):
        expected[2 * i:2 * i + 2, 2 * i:2 * i + 2] = A
        if i:
            expected[2 * i:2 * i + 2, 2 * i - 2:2 * i] = Aw
    np.testing.assert_allclose(A_bar, expected, atol=1e-15)
    np.testing.assert_allclose(B_bar, np.kron(np.eye(3), [[0.0], [1.0]]))
    np.testing.assert_allclose(C_bar, np.kron(np.eye(3), [[1.0, 0.0]]))
    est = small.instances[0].estimator
    np.testing.assert_allclose(est.gain, [[1.7], [-0.72]])


def scalar_system(a=0.9, std=0.5, c=1.0, x0=0.3, q=0.0):
    space = ("x", "u", "s", "m")
    x, u, s, m = variables(space)
    return Subsystem("scalar", ("x",), ("u",), (), ("s",), ("m",), (a * x + q * u + s,), (x,), (x + m,),
                     Box(("x",), [-10.0], [10.0]), Box(("u",), [-1.0], [1.0]), None, Box(("x",), [x0], [x0]),
                     BoxUnion((Box(("x",), [-10.0], [-c]), Box(("x",), [c], [10.0]))),
                     GaussianNoise.from_std([std]), GaussianNoise.from_std([0.1]))


def test_monte_carlo_matches_exact_probability_1d():
    a, std, c, x0 = 0.9, 0.5, 1.0, 0.3
    sub = scalar_system(a, std, c, x0)
    est = luenberger(sub, [[0.0]])
    ctrl = make_controller(sub, est, (variables(est.space)[0] * 0.0,))
    net = Network((Instance("s", sub, est, ctrl),), ())

    def tail(mean):
        return norm.cdf((-c - mean) / std) + norm.sf((c - mean) / std)

    first = tail(a * x0)
    second = integrate.quad(lambda x1: norm.pdf(x1, a * x0, std) * tail(a * x1), -c, c)[0]
    exact = first + second
    runs = 40_000
    result = simulate(net, runs, 2, rng=11)
    lo, hi = clopper_pearson_interval(result.events["some_unsafe"].count, runs, 0.999)
    assert lo <= exact <= hi, (lo, exact, hi)


def test_noise_free_simulation_equals_hand_loop(tmp_path):
    text = ACC.read_text().replace("std = [0.01, 0.01]", "std = [0.0, 0.0]").replace("std = [0.01]", "std = [0.0]")
    text = text.replace("count = 1000", "count = 3")
    path = tmp_path / "acc3_noise_free.toml"
    path.write_text(text)
    model = load_model(path)
    net = model.network("A")
    result = simulate(net, 20, 10, rng=0, initial="corners", record="car3", record_runs=20)
    # the vertices of I0 = X_a x X_a (the paper's independent estimate): 4 per component, 16 pairs
    vertices = net.instances[0].subsystem.initial_pairs.vertices()
    assert vertices.shape == (16, 4)
    assert {tuple(v) for v in vertices} == {(d, v, dh, vh) for d in (1.0, 1.5) for v in (-0.4, 0.4)
                                            for dh in (1.0, 1.5) for vh in (-0.4, 0.4)}
    for run in range(20):
        x = np.tile(vertices[run % 16, :2], (3, 1))
        xh = np.tile(vertices[run % 16, 2:], (3, 1))
        traj = [x[2].copy()]
        for _ in range(10):
            v_prev = np.concatenate([[0.0], x[:-1, 1]])
            vh_prev = np.concatenate([[0.0], xh[:-1, 1]])
            u = 0.06 * xh[:, 0] - 0.7 * xh[:, 1] + 0.02 * vh_prev - 0.07
            y = x[:, 0]
            x_new = np.stack([x[:, 0] - x[:, 1] + 0.01 * v_prev, x[:, 1] + u], axis=1)
            innov = y - xh[:, 0]
            xh = np.stack([xh[:, 0] - xh[:, 1] + 0.01 * vh_prev + 1.7 * innov, xh[:, 1] + u - 0.72 * innov], axis=1)
            x = x_new
            traj.append(x[2].copy())
        np.testing.assert_allclose(result.states[run], np.array(traj), atol=1e-12, rtol=0)


def test_kalman_gain_matches_scalar_riccati_closed_form():
    a, q, r = 0.9, 0.5**2, 0.1**2
    sub = scalar_system(a=a, std=0.5)
    gain = kalman_gain(sub)
    b = r - a * a * r - q
    p = (-b + np.sqrt(b * b + 4 * q * r)) / 2
    assert gain[0, 0] == pytest.approx(a * p / (p + r), rel=1e-10)


def test_pole_placement_places_poles():
    model = load_model(ACC)
    sub = model.network().instances[0].subsystem
    gain = place_observer_gain(sub, [0.2, 0.1])
    A, _, _, C, _ = linearize(sub)
    assert sorted(np.linalg.eigvals(A - gain @ C).real) == pytest.approx([0.1, 0.2])


def test_internal_input_range_check_names_the_edge():
    model = load_model(ACC)
    assert model.range_problems() == []
    sub = model.network().instances[0].subsystem
    narrow = Subsystem(sub.name, sub.states, sub.inputs, sub.internal_inputs, sub.process_noise,
                       sub.measurement_noise, sub.dynamics, sub.internal_output, sub.measurement, sub.state_set,
                       sub.input_set, Box(("w",), [-1.0], [1.0]), sub.initial_set, sub.unsafe_set,
                       sub.process_noise_model, sub.measurement_noise_model)
    est = model.network().instances[0].estimator
    names = ["a", "b", "c"]
    net = Network(tuple(Instance(n, narrow, est) for n in names), tuple(ring_edges(names)))
    problems = check_internal_input_ranges(net)
    assert len(problems) == 3 and "edge a -> b" in problems[0] and "[-2, 3]" in problems[0]


def test_network_errors():
    model = load_model(ACC)
    inst = model.network().instances[0]
    with pytest.raises(ModelError, match="unknown instance"):
        Network((inst,), (Edge(inst.name, "ghost"),))
    with pytest.raises(ModelError, match="at least one"):
        Network((), ())


@pytest.mark.slow
def test_figure_is_written(tmp_path):
    from netbarrier.interfaces.figures import plot_trajectories

    model = load_model(ACC)
    net = Network(model.network("B").instances[:5], model.edges[:4])
    result = simulate(net, 10, model.horizon, rng=5, record="car5")
    out = plot_trajectories(result, net.instances[4].subsystem, tmp_path / "fig2.png")
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"


# ------------------------------------------------- issue 19: nothing per instance that is per class
def test_a_model_builds_each_network_once_and_a_copy_starts_afresh():
    model = load_model(ACC)
    a = model.network("A")
    assert model.network("A") is a and model.network("B") is not a and model.network() is model.network(None)
    designed = model.with_controllers("X", {k: model.controller_of(*k, "A") for k in model.distinct_keys()})
    assert designed.network("X").instances[0].controller is model.controller_of("vehicle", (), "A")
    assert designed.network("A") is not a  # the copy builds its own


def test_the_wiring_is_the_network_as_arrays():
    model = load_model(ACC)
    x = model.network("A").instances[0]
    other = Instance("odd", x.subsystem, x.estimator, None)  # another controller: another class
    names = ["c1", "c2", "odd", "c3"]
    insts = [Instance(n, x.subsystem, x.estimator, x.controller) if n != "odd" else other for n in names]
    net = Network(tuple(insts), tuple(ring_edges(names)))
    w = net.wiring()
    assert net.wiring() is w and w.classes.tolist() == [0, 0, 1, 0] and w.representatives.tolist() == [0, 2]
    assert [m.tolist() for m in w.members] == [[0, 1, 3], [2]]
    assert w.source.tolist() == [0, 1, 2, 3] and w.target.tolist() == [1, 2, 3, 0]
    assert w.output_offsets.tolist() == [0, 1, 2, 3] and w.output_width == 4
    assert sorted(w.edges_into([0, 2]).tolist()) == [1, 3] and w.edges_into([]).size == 0
    assert net.has("odd") and not net.has("car1")
