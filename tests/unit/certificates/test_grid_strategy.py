"""Grid strategies (SPEC 6.5, issue 31): the robust dynamic programme on a hand-solved two-cell, two-input chain,
Storm's robust optimum (minimised over the actions, the uncertainty maximised) on the same interval MDP, the
written table's closed-loop certificate, the table law's cell lookup, and tampered tables refused."""

import os
import tempfile
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from netbarrier.certificates.grid import IntervalRows, Partition, abstraction, grid_model
from netbarrier.certificates.grid.abstraction import Abstraction
from netbarrier.certificates.grid.strategy import (
    certainty_cells, certify_table_law, closed_loop_values, constant_controller, observed_cells, optimal_strategy,
    partition_obstacle, strategy_input_set, synthesize_strategy, validate_strategy)
from netbarrier.enums import CertificateStatus
from netbarrier.interfaces.model_file import loads_model
from netbarrier.models.table_law import TableLaw, cell_of

UNIT = 2.0 ** -53

SCALAR = """
[model]
name = "scalar_input"
horizon = 6
[types.cell]
states = ["x"]
inputs = ["u"]
process_noise = ["n"]
dynamics = ["1.1*x + u + n"]
internal_output = ["x"]
[types.cell.sets]
state = { lower = [-1.0], upper = [1.0] }
input = { lower = [-0.5], upper = [0.5] }
initial = { lower = [-0.3], upper = [0.3] }
unsafe = [{ lower = [-1.0], upper = [-0.8] }, { lower = [0.8], upper = [1.0] }]
[types.cell.noise]
process = { kind = "gaussian", std = [0.2] }
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
domain = "strict"
grid_max_cells = 400
"""


def _two_cell_chains():
    """Cells A = 0 and B = 1, FAIL = 2, STOP = 3; input 0: A -> FAIL [0.1, 0.2], A -> A [0.8, 0.9];
    B -> FAIL [0, 0.01], B -> A [0.99, 1]; input 1: A -> FAIL [0, 0.05], A -> B [0.95, 1]; B -> FAIL
    [0.02, 0.1], B -> B [0.9, 0.98].  A is the initial cell."""
    partition = Partition((np.array([0.0, 1.0, 2.0]),))

    def chain(rows):
        indptr = np.array([0, 2, 4])
        indices = np.array([t for row in rows for t, _, _ in row])
        lower = np.array([lo for row in rows for _, lo, _ in row])
        width = np.array([hi - lo for row in rows for _, lo, hi in row])
        return Abstraction(partition, IntervalRows(indptr, indices, lower, width, 4), np.array([0, 1]),
                           np.array([False, False]), np.array([False, False]), np.array([True, False]),
                           np.zeros((2, 1)), np.zeros((2, 1)))

    return [chain([[(2, 0.1, 0.2), (0, 0.8, 0.9)], [(2, 0.0, 0.01), (0, 0.99, 1.0)]]),
            chain([[(2, 0.0, 0.05), (1, 0.95, 1.0)], [(2, 0.02, 0.1), (1, 0.9, 0.98)]])]


def test_the_two_cell_two_input_example_is_solved_as_by_hand():
    """By hand, T = 2: one step before T, A takes input 1 (0.05 < 0.2) and B input 0 (0.01 < 0.1); at step 0,
    A: input 0 gives 0.2 + 0.8 * 0.05 = 0.24, input 1 gives 0.05 + 0.95 * 0.01 = 0.0595; B: input 0 gives
    0.01 + 0.99 * 0.05 = 0.0595, input 1 gives 0.1 + 0.9 * 0.01 = 0.109."""
    chains = _two_cell_chains()
    observed = observed_cells(chains[0].partition, 1)
    choice, values = optimal_strategy(chains, observed, 2, True)
    assert choice.tolist() == [[1, 0], [1, 0]]
    for got, exact in zip(values, (Fraction(595, 10000), Fraction(595, 10000), 1, 0)):
        assert Fraction(float(got)) >= exact and float(got) <= float(exact) + 1e-14
    steps = closed_loop_values(chains, observed, choice)
    assert np.array_equal(steps[0], values)  # the written strategy's value is the programme's
    assert Fraction(float(steps[1][0])) >= Fraction(5, 100) and Fraction(float(steps[1][1])) >= Fraction(1, 100)
    # a constant strategy is worse: input 0 everywhere gives V_0(A) = 0.2 + 0.8 * 0.2 = 0.36
    fixed = closed_loop_values(chains, observed, np.zeros((2, 2), np.int64))
    assert abs(fixed[0][0] - 0.36) < 1e-14


def _scalar(text=SCALAR):
    model = loads_model(text, "scalar.toml")
    sub, est = model.subsystem("cell")
    return model, sub, est


def storm_min_values(chains, horizon):
    """Storm's ``Pmin=? [F<=T "unsafe"]`` of every state of the interval MDP whose action ``a`` in a cell is its
    row in ``chains[a]``, the uncertainty maximised, in exact rationals (the stored floats taken exactly)."""
    stormpy = pytest.importorskip("stormpy", minversion="2.0")
    first = chains[0]
    states = first.partition.cells + 2
    row_of = {int(s): r for r, s in enumerate(first.row_states)}
    fixed = first.terminal_values()
    exact = lambda q: f"{q.numerator}/{q.denominator}"  # noqa: E731
    choices = sum(len(chains) if s in row_of else 1 for s in range(states))
    lines = ["@type: MDP", "@parameters", "", "@reward_models", "", "@nr_states", str(states), "@nr_choices",
             str(choices), "@model"]
    for s in range(states):
        lines.append(f"state {s}" + (" init" if s == 0 else "") + (" unsafe" if s not in row_of and fixed[s] else ""))
        if s not in row_of:
            lines += ["\taction 0", f"\t\t{s} : [1, 1]"]
            continue
        for a, chain in enumerate(chains):
            lines.append(f"\taction {a}")
            rows, r = chain.rows, row_of[s]
            for k in range(int(rows.indptr[r]), int(rows.indptr[r + 1])):
                lo = Fraction(float(rows.lower[k]))
                hi = lo + Fraction(float(rows.width[k]))
                if hi > 0:
                    lines.append(f"\t\t{int(rows.indices[k])} : [{exact(lo)}, {exact(hi)}]")
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "imdp.drn")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        model = stormpy.build_model_from_drn[stormpy.RationalInterval](path)
    prop = stormpy.parse_properties(f'Pmin=? [F<={horizon} "unsafe"]')[0]
    result = stormpy.model_checking(model, prop, uncertainty_resolution_mode=stormpy.UncertaintyResolutionMode.MAXIMIZE)
    return [Fraction(str(result.get_value(s))) for s in range(states)]


def _chains_of(sub, est, inputs, edges, strict=True):
    partition = Partition(tuple(np.asarray(e, float) for e in edges))
    return [abstraction(grid_model(sub, est, constant_controller(sub, est, u)), partition, strict) for u in inputs]


@pytest.mark.slow
def test_the_optimum_is_storms_and_the_written_strategy_certifies_it():
    """Fully observed: the programme's optimum equals Storm's robust optimum on the same interval MDP (from above,
    to 1e-9 relative plus the float padding), at every state; the written table's validated bound is that optimum."""
    model, sub, est = _scalar()
    result = synthesize_strategy(sub, est, model.certificate, 3, max_cells=120)
    assert result.status is CertificateStatus.VERIFIED and result.validation["passed"]
    assert result.bound == result.optimum and 0 < result.bound < 1
    inputs = strategy_input_set(sub, 3)
    chains = _chains_of(sub, est, inputs, result.edges)
    observed = observed_cells(chains[0].partition, 1)
    _, values = optimal_strategy(chains, observed, model.horizon, True)
    truth = storm_min_values(chains, model.horizon)
    slack = model.horizon * 4.0 * (max(np.diff(c.rows.indptr).max() for c in chains) + 3) * UNIT
    for got, exact in zip(values, truth):
        assert Fraction(float(got)) >= exact
        assert float(got) <= float(exact) * (1 + 1e-9) + slack
    start = max(truth[s] for s in np.flatnonzero(chains[0].initial))
    assert abs(result.bound - float(start)) <= 1e-9 * float(start) + slack
    # the constant input 0 (a strategy of U_f too) is no better than the optimum
    assert strategy_input_set(sub, 1).tolist() == [[0.0]]
    constant = synthesize_strategy(sub, est, model.certificate, 1, max_cells=120)
    assert constant.bound >= result.bound


ESTIMATED = SCALAR.replace('process_noise = ["n"]', 'process_noise = ["n"]\nmeasurement_noise = ["m"]\n'
                                                     'measurement = ["x + m"]') \
    .replace('kind = "exact"', 'kind = "luenberger"\ngain = [[0.8]]') \
    .replace('process = { kind = "gaussian", std = [0.2] }',
             'process = { kind = "gaussian", std = [0.2] }\nmeasurement = { kind = "gaussian", std = [0.05] }') \
    .replace('initial = { lower = [-0.3], upper = [0.3] }',
             'initial = { lower = [-0.3], upper = [0.3] }\ninitial_error = { lower = [-0.05], upper = [0.05] }') \
    .replace("grid_max_cells = 400", "grid_max_cells = 800\ngrid_time_budget_s = 1.0")


@pytest.mark.slow
def test_a_partially_observed_strategy_sees_the_estimate_only_and_is_never_below_storms_optimum():
    """With an estimator every grid cell of one x̂ cell takes one input (the table is over x̂); the written
    strategy's validated bound is at least Storm's optimum over full-state strategies on the same chains."""
    model, sub, est = _scalar(ESTIMATED)
    result = synthesize_strategy(sub, est, model.certificate, 3, max_cells=300)
    assert result.status is CertificateStatus.VERIFIED and result.observed == ("x_hat",)
    assert result.law.inputs.shape == (model.horizon, len(result.edges[1]) - 1, 1)
    chains = _chains_of(sub, est, strategy_input_set(sub, 3), result.edges)
    truth = storm_min_values(chains, model.horizon)
    start = max(truth[s] for s in np.flatnonzero(chains[0].initial))
    assert result.bound >= float(start)
    # certainty cells: the x cell holding each x̂ cell's centre
    partition = chains[0].partition
    certain = certainty_cells(partition, 1)
    assert np.all(observed_cells(partition, 1)[certain] == np.arange(len(result.edges[1]) - 1))


def test_the_table_law_looks_up_the_cell_and_applies_outside_nowhere_else():
    law = TableLaw((np.array([-1.0, 0.0, 1.0]),), np.array([[[0.1], [0.2]], [[0.3], [0.4]]]), np.array([9.0]))
    points = np.array([-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, np.nan])
    assert cell_of(law.edges, [points]).tolist() == [0, 0, 1, 1, 1, -1, -1]
    assert law.lookup(0, [points])[0].tolist() == [0.1, 0.1, 0.2, 0.2, 0.2, 9.0, 9.0]
    assert law.lookup(1, [points])[0].tolist() == [0.3, 0.3, 0.4, 0.4, 0.4, 9.0, 9.0]
    grid = (np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0, 3.0]))
    assert cell_of(grid, [np.array([1.5, 0.5]), np.array([2.5, 0.0])]).tolist() == [5, 0]


def test_a_table_that_does_not_fit_or_leaves_u_is_not_certified():
    model, sub, est = _scalar()
    result = synthesize_strategy(sub, est, model.certificate, 2, max_cells=60)
    law = result.law
    outside = replace(law, inputs=np.where(law.inputs > 0, 0.75, law.inputs))
    assert certify_table_law(sub, est, outside, result.edges, model.certificate).status is CertificateStatus.UNVERIFIED
    short = replace(law, inputs=law.inputs[:-1])
    assert "shape" in certify_table_law(sub, est, short, result.edges, model.certificate).reason
    gm = grid_model(sub, est, constant_controller(sub, est, [0.0]))
    cut = [np.array([e for e in result.edges[0] if e != 0.8])]
    assert "faces" in partition_obstacle(gm, cut)
    assert "not over X" in partition_obstacle(gm, [np.array([-1.0, 0.5])])
    # a tampered step inside U is certified as written: its bound is recomputed, not the programme's
    worse = replace(law, inputs=np.full_like(law.inputs, 0.5))
    recomputed = certify_table_law(sub, est, worse, result.edges, model.certificate)
    assert recomputed.verified and recomputed.bound > result.bound


def test_validation_rejects_a_value_below_the_exact_bellman_step_and_a_low_claim():
    model, sub, est = _scalar()
    inputs = strategy_input_set(sub, 2)
    result = synthesize_strategy(sub, est, model.certificate, 2, max_cells=60)
    models = [grid_model(sub, est, constant_controller(sub, est, u)) for u in inputs]
    chains = _chains_of(sub, est, inputs, result.edges)
    observed = observed_cells(chains[0].partition, 1)
    choice, _ = optimal_strategy(chains, observed, model.horizon, True)
    values = closed_loop_values(chains, observed, choice)
    bound = float(values[0][:chains[0].partition.cells][chains[0].initial].max())
    assert validate_strategy(models, chains, observed, choice, values, bound, True)["passed"]
    assert not validate_strategy(models, chains, observed, choice, values, bound * 0.99, True)["passed"]
    tampered = [v.copy() for v in values]
    initial = np.flatnonzero(chains[0].initial)
    tampered[0][initial] *= 0.5  # every initial cell's value halved, and the halved maximum claimed
    report = validate_strategy(models, chains, observed, choice, tampered, bound * 0.5, True)
    assert not report["passed"] and "exact Bellman step" in report["failure"]


def test_a_saved_grid_partition_that_cuts_through_the_unsafe_set_is_refused():
    """A cell straddling a face of X_b is not an unsafe cell (its value would start at 0): a forged partition
    with no cut at 0.8 gave a "verified" 0.0013 below the honest grid's 0.0024 before recheck_grid checked it."""
    import numpy as np

    from netbarrier.certificates.grid.certify import recheck_grid

    text = SCALAR.replace('inputs = ["u"]', "inputs = []").replace("1.1*x + u + n", "0.9*x + n") \
        .replace("input = { lower = [-0.5], upper = [0.5] }", "input = { lower = [], upper = [] }") \
        .replace("std = [0.2]", "std = [0.1]")
    model = loads_model(text, "free.toml")
    sub, est = model.subsystem("cell")
    cuts = sorted(set(np.round(np.linspace(-0.79, 0.79, 159), 6).tolist()) | {-1.0, 1.0, -0.3, 0.3})
    forged = recheck_grid(sub, est, None, model.certificate, [cuts], 8.5, 1.0)
    assert forged.status is CertificateStatus.UNVERIFIED and "straddle" in forged.reason
    honest = recheck_grid(sub, est, None, model.certificate, [sorted(set(cuts) | {-0.8, 0.8})], 8.5, 1.0)
    assert honest.verified
