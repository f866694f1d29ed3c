"""Factored transitions of the grid (SPEC 2.5.1, issue 29 item 1): the nested per-coordinate step against its
exact-rational evaluation on random factored chains, the factored value between the exact truth and the
joint value on 2-D models, and the independent check rejecting a tampered marginal and a lowered value."""

from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from oracles import first_passage_general
from netbarrier.certificates.grid import abstraction, certify_grid, grid_model, uniform_partition, validate_grid
from netbarrier.certificates.grid.certify import grid_bound, refinement_weights
from netbarrier.certificates.grid.factored import Marginals, factored_upper
from netbarrier.certificates.grid.validate import exact_factored
from netbarrier.certificates.grid.value import robust_value_iteration
from netbarrier.enums import CertificateStatus
from netbarrier.interfaces.model_file import loads_model

RELATIVE = 1e-9


def random_marginals(rng, shape, rows, strict) -> Marginals:
    """Random marginal interval sets around a random distribution per row and coordinate (so each set holds a
    distribution), some widths zero, some lower bounds zero."""
    dims = len(shape)
    longest = max(shape)
    first = np.zeros((dims, rows), np.int64)
    length = np.zeros((dims, rows), np.int64)
    lower, width = np.zeros((dims, rows, longest)), np.zeros((dims, rows, longest))
    tail, exit_lo, exit_width = np.zeros((dims, rows)), np.zeros((dims, rows)), np.zeros((dims, rows))
    for d, n in enumerate(shape):
        for r in range(rows):
            L = int(rng.integers(1, n + 1))
            first[d, r], length[d, r] = int(rng.integers(0, n - L + 1)), L
            p = rng.dirichlet(np.full(L + 2, 0.7))
            below = p * rng.uniform(0, 1, L + 2) * (rng.uniform(size=L + 2) < 0.8)
            above = rng.uniform(0, 0.3, L + 2) * (rng.uniform(size=L + 2) < 0.8)
            lo = p - below
            lower[d, r, :L], width[d, r, :L] = lo[:L], below[:L] + above[:L]
            tail[d, r] = p[L] + above[L]  # the tail's lower bound is 0
            exit_lo[d, r], exit_width[d, r] = lo[L + 1], below[L + 1] + above[L + 1]
    return Marginals(tuple(shape), first, length, lower, width, tail, exit_lo, exit_width, strict)


def random_values(rng, cells):
    """Next values over the cells, ``FAIL`` and ``STOP``: uniform, exact 0 and 1, and tiny ones near 1e-9."""
    values = rng.uniform(0, 1, cells + 2)
    kind = rng.integers(0, 4, cells)
    values[:cells][kind == 0] = 0.0
    values[:cells][kind == 1] = 1.0
    values[:cells][kind == 2] *= 1e-9
    values[cells], values[cells + 1] = 1.0, 0.0
    return values


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 5), min_size=1, max_size=3), st.integers(1, 4),
       st.booleans())
def test_the_nested_step_is_the_exact_nested_maximum_from_above(seed, shape, rows, strict):
    rng = np.random.default_rng(seed)
    m = random_marginals(rng, shape, rows, strict)
    values = random_values(rng, int(np.prod(shape)))
    padded, unpadded = factored_upper(m, values), factored_upper(m, values, pad=False)
    for r in range(rows):
        exact = exact_factored(m, r, values)
        assert Fraction(float(padded[r])) >= exact
        assert abs(unpadded[r] - float(exact)) <= RELATIVE * float(exact) + 1e-300, (unpadded[r], float(exact))


@settings(max_examples=15, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(8, 30), min_size=1, max_size=2), st.booleans())
def test_the_nested_step_on_long_windows_is_the_exact_nested_maximum_from_above(seed, shape, strict):
    # windows longer than the insertion sort's (kernel.SMALL_ROW): the weighted quickselect finds the pivot
    rng = np.random.default_rng(seed)
    m = random_marginals(rng, shape, 2, strict)
    values = random_values(rng, int(np.prod(shape)))
    padded, unpadded = factored_upper(m, values), factored_upper(m, values, pad=False)
    for r in range(2):
        exact = exact_factored(m, r, values)
        assert Fraction(float(padded[r])) >= exact
        assert abs(unpadded[r] - float(exact)) <= RELATIVE * float(exact) + 1e-300, (unpadded[r], float(exact))


def test_the_nested_step_by_hand():
    # one coordinate, two slabs with values 0.2 and 0.6, bounds [0.3, 0.5] and [0.2, 0.4], tail [0, 0.1],
    # exit [0.1, 0.2] at 0 (assumed): the greedy puts 0.1 on the tail, 0.2 on the second slab, the rest 0
    m = Marginals((2,), np.array([[0]]), np.array([[2]]), np.array([[[0.3, 0.2]]]), np.array([[[0.2, 0.2]]]),
                  np.array([[0.1]]), np.array([[0.1]]), np.array([[0.1]]), False)
    values = np.array([0.2, 0.6, 1.0, 0.0])
    # lower: 0.3*0.2 + 0.2*0.6 + 0.1*0 = 0.18; r = 0.4: tail 0.1 (value 1), slab 2 +0.2 (0.6), slab 1 +0.1 (0.2)
    expected = 0.18 + 0.1 + 0.12 + 0.02
    assert float(exact_factored(m, 0, values)) == pytest.approx(expected, rel=1e-15)
    assert expected <= factored_upper(m, values)[0] <= expected * (1 + 1e-13)


TWO_D = """
[model]
name = "two_d"
horizon = {T}
[types.cell]
states = ["x0", "x1"]
inputs = []
process_noise = ["n0", "n1"]
dynamics = ["{f0}", "{f1}"]
internal_output = ["x0"]
[types.cell.sets]
state = {{ lower = [-1.0, -1.0], upper = [1.0, 1.0] }}
input = {{ lower = [], upper = [] }}
initial = {{ lower = [-0.3, -0.3], upper = [0.3, 0.3] }}
unsafe = [{{ lower = [0.6, -1.0], upper = [1.0, 1.0] }}]
[types.cell.noise]
process = {{ kind = "gaussian", std = [{s0}, {s1}] }}
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
domain = "{domain}"
kinds = ["grid"]
grid_max_cells = 2500
"""
A0, A1, S0, S1, T = 0.9, 0.8, 0.12, 0.25, 6


def _two_d(strict=True, f0=f"{A0}*x0 + n0", f1=f"{A1}*x1 + n1"):
    model = loads_model(TWO_D.format(T=T, f0=f0, f1=f1, s0=S0, s1=S1, domain="strict" if strict else "assumed"),
                        "two_d.toml")
    sub, est = model.subsystem("cell")
    return model, (sub, est, model.controller_of("cell", (), "A"))


def _independent_truth():
    """The strict failure probability of the independent 2-D chain, largest over a grid of ``I0``: one minus
    the product of the two coordinates' 1-D survival probabilities (exact 1-D quadrature)."""
    starts = np.linspace(-0.3, 0.3, 13)
    f0 = first_passage_general(lambda x: A0 * x, ("gaussian", S0), (-1.0, 1.0), [(0.6, 1.0)], T, starts, True,
                               nodes=300)
    f1 = first_passage_general(lambda x: A1 * x, ("gaussian", S1), (-1.0, 1.0), [], T, starts, True, nodes=300)
    return float(np.max(1 - np.outer(1 - f0, 1 - f1)))


def test_the_factored_value_lies_between_the_truth_and_the_joint_value():
    model, parts = _two_d()
    gm = grid_model(*parts)
    chain = abstraction(gm, uniform_partition(gm, [30, 30]), True)
    fixed, cells = chain.terminal_values(), chain.partition.cells
    joint = robust_value_iteration(chain.rows, chain.row_states, fixed, T)
    factored = robust_value_iteration(None, chain.row_states, fixed, T, marginals=chain.marginals)
    both = grid_bound(chain, T, False)[1]
    assert np.all(factored[:cells] <= joint[:cells] * (1 + 1e-12))
    assert np.all(both[:cells] <= np.minimum(joint, factored)[:cells] * (1 + 1e-12) + 1e-300)
    truth = _independent_truth()
    bound_joint, bound_factored = joint[:cells][chain.initial].max(), factored[:cells][chain.initial].max()
    assert truth <= bound_factored <= bound_joint, (truth, bound_factored, bound_joint)
    assert grid_bound(chain, T, False)[0] == pytest.approx(bound_factored, rel=1e-12)


@pytest.mark.slow
def test_the_grid_kind_on_an_independent_2d_model_is_above_and_close_to_the_truth():
    model, parts = _two_d()
    result = certify_grid(*parts, model.certificate.for_search(kind="grid"), max_cells=2500)
    assert result.status is CertificateStatus.VERIFIED, result.reason
    truth = _independent_truth()
    assert truth <= result.bound <= 2.0 * truth, (result.bound, truth)


def _monte_carlo_assumed(n=400_000, seed=1):
    """The assumed-mode failure probability (``x0`` enters ``[0.6, 1]`` before either coordinate leaves ``X``)
    of the rotated 2-D chain, from the corner start ``(0.3, 0.3)``, and its standard error."""
    rng = np.random.default_rng(seed)
    x = np.full((n, 2), 0.3)
    alive, failed = np.ones(n, bool), np.zeros(n, bool)
    for _ in range(T):
        x = np.stack([0.85 * x[:, 0] - 0.2 * x[:, 1], 0.2 * x[:, 0] + 0.85 * x[:, 1]], axis=1)
        x += rng.normal(size=(n, 2)) * [S0, S1]
        out = np.any(np.abs(x) > 1, axis=1)
        hit = alive & ~out & (x[:, 0] >= 0.6)
        failed |= hit
        alive &= ~out & ~hit
    p = failed.mean()
    return p, np.sqrt(p * (1 - p) / n)


def test_the_factored_value_is_above_monte_carlo_on_a_coupled_2d_model_in_assumed_mode():
    model, parts = _two_d(False, "0.85*x0 - 0.2*x1 + n0", "0.2*x0 + 0.85*x1 + n1")
    gm = grid_model(*parts)
    chain = abstraction(gm, uniform_partition(gm, [30, 30]), False)
    bound, v0, _ = grid_bound(chain, T, False)
    joint = robust_value_iteration(chain.rows, chain.row_states, chain.terminal_values(), T)
    lo, hi = chain.partition.bounds()
    corner = int(np.flatnonzero(np.all((lo <= 0.3) & (hi >= 0.3) & (lo < 0.3), axis=1))[0])
    p, se = _monte_carlo_assumed()
    assert v0[corner] >= p - 4 * se and bound >= p - 4 * se
    assert bound <= joint[:chain.partition.cells][chain.initial].max()


def test_the_independent_check_rejects_a_tampered_marginal_and_a_lowered_value():
    model, parts = _two_d()
    gm = grid_model(*parts)
    chain = abstraction(gm, uniform_partition(gm, [16, 16]), True)
    opts = model.certificate.for_search(kind="grid")
    bound, v0, v1 = grid_bound(chain, T, False)
    report = validate_grid(gm, chain, bound, v0, v1, opts)
    assert report["passed"] and report["marginals_checked"] > 0 and report["factored_checked"] > 0
    # the worst initial cell's value is the factored one, below the joint step: lowered, no step holds it
    r = int(np.argmax(np.where(chain.initial[chain.row_states], v0[chain.row_states], -1.0)))
    cell = chain.row_states[r]
    lowered = v0.copy()
    lowered[cell] *= 0.97
    low = validate_grid(gm, chain, float(lowered[:chain.partition.cells][chain.initial].max()), lowered, v1, opts)
    assert not low["passed"] and "below the exact Bellman step" in low["failure"]
    # a forged, too small upper bound on the heaviest window slab of that row
    m = chain.marginals
    k = int(np.argmax(m.width[0, r]))
    m.width[0, r, k] *= 0.5
    forged = validate_grid(gm, chain, bound, v0, v1, opts)
    assert not forged["passed"] and "does not enclose" in forged["failure"]
    m.width[0, r, k] *= 2.0
    m.tail[1, r] = 0.0 if m.tail[1, r] > 0 else m.tail[1, r]
    if m.first[1, r] > 0 or m.first[1, r] + m.length[1, r] < chain.partition.shape[1]:
        tail = validate_grid(gm, chain, bound, v0, v1, opts)
        assert not tail["passed"] and "outside its window" in tail["failure"]


def test_a_factored_only_abstraction_is_iterated_refined_and_checked_without_joint_rows():
    model, parts = _two_d()
    gm = grid_model(*parts)
    partition = uniform_partition(gm, [16, 16])
    both = abstraction(gm, partition, True)
    alone = abstraction(gm, partition, True, joint=False)
    assert alone.rows is None and alone.entries == alone.marginals.entries < both.rows.entries
    opts = model.certificate.for_search(kind="grid")
    bound, v0, v1 = grid_bound(alone, T, False)
    factored = robust_value_iteration(None, both.row_states, both.terminal_values(), T, marginals=both.marginals)
    assert bound == pytest.approx(factored[:partition.cells][both.initial].max(), rel=1e-15)
    assert grid_bound(both, T, False)[0] <= bound
    report = validate_grid(gm, alone, bound, v0, v1, opts)
    assert report["passed"] and report["entries_checked"] == 0
    assert report["factored_checked"] == report["bellman_checked"] > 0
    weights = refinement_weights(alone, v0, T)
    assert [w.shape for w in weights] == [(n,) for n in partition.shape] and all(w.max() > 0 for w in weights)
    low = v0.copy()
    low[:partition.cells][alone.initial] *= 0.9
    assert not validate_grid(gm, alone, float(low[:partition.cells][alone.initial].max()), low, v1, opts)["passed"]
    # marginals built for the assumed mode (an exit worth 0) do not certify a strict bound
    flipped = replace(alone, marginals=replace(alone.marginals, strict=False))
    wrong = validate_grid(gm, flipped, bound, v0, v1, opts)
    assert not wrong["passed"] and "exit value" in wrong["failure"]
    with pytest.raises(ValueError):
        abstraction(gm, partition, True, joint=False, with_marginals=False)


def test_a_saved_partition_beyond_the_entry_budget_is_rechecked_from_the_marginals_alone(monkeypatch):
    import netbarrier.certificates.grid.certify as certify

    model, parts = _two_d()
    gm = grid_model(*parts)
    partition = uniform_partition(gm, [10, 10])
    opts = model.certificate.for_search(kind="grid")
    edges = [list(e) for e in partition.edges]
    both = certify.recheck_grid(*parts, opts, edges, 8.5, 1.0)
    monkeypatch.setattr(certify, "entry_budget", lambda horizon: 1.0)  # no joint rows fit
    alone = certify.recheck_grid(*parts, opts, edges, 8.5, 1.0)
    assert both.verified and alone.verified and "factored only" in alone.reason
    assert both.bound <= alone.bound and alone.history[0]["factored_only"]
    assert alone.bound == pytest.approx(grid_bound(abstraction(gm, partition, True, joint=False), T, False)[0],
                                        rel=1e-15)
