"""The grid's robust value iteration against the exact one (issue 29): the sort order the greedy uses is exact
at every step (a stale order was reused while values near 1e-9 were out of place), the in-row prefix
sums restart at every row (a running sum over all entries lost the crossing of a row after a large
offset), and random small interval chains give the exact rational values from above, to 1e-9."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from oracles import exact_interval_values
from netbarrier.certificates.grid import IntervalRows, bellman_upper, kernel, robust_value_iteration

RELATIVE = 1e-9
"""How far from the exact value the unpadded value may be, and the padded one above it (besides its padding)."""
UNIT = 2.0 ** -53


def _exact(rows, row_states, fixed, horizon):
    return exact_interval_values(rows.indptr, rows.indices, rows.lower, rows.width, row_states, fixed, horizon)


def unpadded_values(rows, row_states, fixed, horizon):
    """The value iteration without the float padding (``value._dual`` at the greedy's pivot, clipped to
    ``[0, 1]``): what the sort and the pivots decide, compared with the exact values to 1e-9."""
    from netbarrier.certificates.grid.value import _dual

    values = np.asarray(fixed, float).copy()
    for _ in range(horizon):
        updated = np.asarray(fixed, float).copy()
        updated[row_states] = np.clip(_dual(rows, values, None)[0], 0.0, 1.0)
        values = updated
    return values


def _assert_above_and_close(rows, row_states, fixed, horizon):
    """The padded values are never below the exact ones and above them by at most 1e-9 relative plus the
    padding's absolute part (``2 (m + 2) u`` per step, ``m`` the longest row); the unpadded ones are within
    1e-9 relative of the exact ones."""
    got = robust_value_iteration(rows, row_states, fixed, horizon)
    plain = unpadded_values(rows, row_states, fixed, horizon)
    exact = _exact(rows, row_states, fixed, horizon)
    slack = horizon * 4.0 * (np.diff(rows.indptr).max() + 3) * UNIT
    for state, (g, q, e) in enumerate(zip(got, plain, exact)):
        assert Fraction(float(g)) >= e, (state, float(g), float(e))   # sound: never below the truth
        assert float(g) <= float(e) * (1 + RELATIVE) + slack, (state, float(g), float(e))
        assert abs(float(q) - float(e)) <= RELATIVE * float(e) + 1e-300, (state, float(q), float(e))
    return got, exact


def _flipping_chain(fillers: int = 0):
    """States a = 0, c = 1, probe p = 2, stop d = 3 (value 0), FAIL = 4 (value 1), then ``fillers`` cells
    that go to d.  V(a) = 3e-9 at every step; V(c) is 1e-9 one step before T and 3.7e-9 two steps
    before (c reaches a), so a and c swap places near 1e-9 while the largest value is 1.  The probe may
    put all its free mass 1/2 on either: its exact value two steps before is V(c) / 2, and a pivot at
    a's value gives V(c) - V(a) / 2 (19 % more)."""
    a, c, p, d, fail = range(5)
    rows = [[(fail, 0.0, 3e-9), (d, 1 - 3e-9, 1.0)],
            [(fail, 0.0, 1e-9), (a, 0.0, 0.9), (d, 0.1, 1.0)],
            [(a, 0.0, 1.0), (c, 0.0, 1.0), (d, 0.5, 0.5)]] + [[(d, 1.0, 1.0)]] * fillers
    indptr = np.cumsum([0] + [len(r) for r in rows])
    indices = np.array([j for r in rows for j, _, _ in r])
    lower = np.array([lo for r in rows for _, lo, _ in r])
    upper = np.array([hi for r in rows for _, _, hi in r])
    states = 5 + fillers
    row_states = np.array([a, c, p] + list(range(5, states)))
    fixed = np.zeros(states)
    fixed[fail] = 1.0
    return IntervalRows(indptr, indices, lower, upper - lower, states), row_states, fixed


@pytest.mark.parametrize("fillers", [0, 30], ids=["all-rows-sorted-again", "stale-rows-sorted-again"])
def test_values_near_1e9_that_swap_places_are_sorted_again(fillers):
    """The old rule reused a sort while no value rose by more than 1e-6 of the largest (1, a failure
    state): the probe got 2.2e-9 for the exact 1.85e-9."""
    rows, row_states, fixed = _flipping_chain(fillers)
    got, exact = _assert_above_and_close(rows, row_states, fixed, 3)
    assert float(exact[2]) == pytest.approx(0.5 * (1e-9 + (0.9 - 1e-9) * 3e-9), rel=1e-12)
    assert got[2] <= float(exact[2]) * (1 + RELATIVE)


def _long_offset_rows(filler_rows: int = 100, filler_entries: int = 1000):
    """``filler_rows`` rows of ``filler_entries`` entries of width 0.1 (a running sum of 10^4 before the
    last row, whose spacing is 1.8e-12), then a row with ``r = 1e-12`` to place on widths of 3e-13 at
    the values 1, 1/2, 1/4, ... (below the running sum's spacing: the old prefix sums never reached r)."""
    values_last = 0.5 ** np.arange(6)
    n_fill = filler_entries
    columns = n_fill + values_last.size + 1           # filler targets (value 0), the last row's, its stop
    fill_idx = np.tile(np.arange(n_fill), filler_rows)
    last_idx = np.concatenate([n_fill + np.arange(values_last.size), [columns - 1]])
    indices = np.concatenate([fill_idx, last_idx])
    lower = np.concatenate([np.zeros(fill_idx.size), np.zeros(values_last.size), [1 - 1e-12]])
    width = np.concatenate([np.full(fill_idx.size, 0.1), np.full(values_last.size, 3e-13), [0.0]])
    indptr = np.concatenate([np.arange(filler_rows + 1) * n_fill, [indices.size]])
    values = np.zeros(columns)
    values[n_fill:n_fill + values_last.size] = values_last
    return IntervalRows(indptr, indices, lower, width, columns), values


def test_a_row_after_a_large_running_sum_finds_its_crossing():
    """The old pivots took one float running sum over all entries: after 10^5 entries summing to 10^4
    the last row's widths vanished in it, no crossing was found and the pivot fell back to the row's
    smallest value (0), 9.9 % above the exact greedy value."""
    rows, values = _long_offset_rows()
    got = bellman_upper(rows, values)[-1]
    start, stop = rows.indptr[-2], rows.indptr[-1]
    # the last row alone, as the state after the targets (its own value does not enter one step)
    exact = exact_interval_values([0, stop - start], rows.indices[start:stop], rows.lower[start:stop],
                                  rows.width[start:stop], [rows.columns], np.r_[values, 0.0], 1)[rows.columns]
    assert float(exact) == pytest.approx(3e-13 * 1.75 + (float(1 - Fraction(1 - 1e-12)) - 9e-13) * 0.125,
                                         rel=1e-9)
    assert Fraction(float(got)) >= exact
    assert float(got) <= float(exact) * (1 + 1e-3)  # the padding 2 (m + 2) u lambda is 2e-4 of 5.4e-13 here


@st.composite
def _chains(draw):
    """A small interval chain: ``n`` states with rows, a stop (value 0) and FAIL (value 1); every row's
    intervals hold a distribution, some of its masses as small as 1e-12 (values spanning 1e-12..1)."""
    n = draw(st.integers(1, 6))
    states = n + 2
    indptr, indices, lower, width = [0], [], [], []
    for _ in range(n):
        targets = draw(st.lists(st.integers(0, states - 1), min_size=1, max_size=states, unique=True))
        weights = np.array([draw(st.floats(0.0, 1.0)) * 10.0 ** -draw(st.sampled_from([0, 0, 3, 9, 12]))
                            for _ in targets])
        weights = weights / weights.sum() if weights.sum() > 0 else np.full(len(targets), 1.0 / len(targets))
        below = np.array([draw(st.floats(0.0, 1.0)) for _ in targets])
        above = np.array([draw(st.floats(0.0, 1.0)) * draw(st.sampled_from([1.0, 1e-3, 1e-9])) for _ in targets])
        lo = weights * below
        hi = np.minimum(1.0, weights + above)
        # the intervals of a distribution in exact arithmetic (the abstraction's rows are: outward rounded)
        if sum(map(Fraction, lo)) > 1:
            lo = lo * 0.5
        w = hi - lo
        if sum(map(Fraction, lo)) + sum(map(Fraction, w)) < 1:  # as stored: lower and width
            w[np.argmax(weights)] = 1.0
        indices += targets
        lower += list(lo)
        width += list(w)
        indptr.append(len(indices))
    fixed = np.zeros(states)
    fixed[n + 1] = 1.0
    horizon = draw(st.integers(1, 6))
    rows = IntervalRows(np.array(indptr), np.array(indices, dtype=np.int64), np.array(lower), np.array(width),
                        states)
    return rows, np.arange(n), fixed, horizon


@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_chains())
def test_random_interval_chains_give_the_exact_value_from_above(chain):
    _assert_above_and_close(*chain)


# --- Storm (stormpy >= 2.0) as the oracle: its exact rational bounded reachability with the uncertainty
# resolved by the maximising nature, P=? [F<=T "unsafe"], on the same interval chain.

def storm_values(rows, row_states, fixed, horizon) -> list:
    """Storm's ``P=? [F<=horizon "unsafe"]`` of every state, maximised over the intervals, in exact rationals
    (``RationalInterval``, the stored floats taken exactly): the states without a row are absorbing,
    labelled unsafe where ``fixed`` is 1 (``fixed`` must be 0 or 1)."""
    import os
    import tempfile

    stormpy = pytest.importorskip("stormpy", minversion="2.0")
    fixed = np.asarray(fixed, float)
    assert np.all((fixed == 0) | (fixed == 1))
    row_of = {int(s): r for r, s in enumerate(row_states)}
    exact = lambda q: f"{q.numerator}/{q.denominator}"  # noqa: E731
    lines = ["@type: DTMC", "@parameters", "", "@reward_models", "", "@nr_states", str(fixed.size),
             "@nr_choices", str(fixed.size), "@model"]
    for s in range(fixed.size):
        lines.append(f"state {s}" + (" init" if s == 0 else "") + (" unsafe" if s not in row_of and fixed[s] else ""))
        lines.append("\taction 0")
        if s not in row_of:
            lines.append(f"\t\t{s} : [1, 1]")
            continue
        r = row_of[s]
        ks = range(int(rows.indptr[r]), int(rows.indptr[r + 1]))
        assert len({int(rows.indices[k]) for k in ks}) == len(ks)  # one entry per target
        for k in ks:
            lo, hi = Fraction(float(rows.lower[k])), Fraction(float(rows.lower[k])) + Fraction(float(rows.width[k]))
            if hi > 0:
                lines.append(f"\t\t{int(rows.indices[k])} : [{exact(lo)}, {exact(hi)}]")
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "chain.drn")
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
        model = stormpy.build_model_from_drn[stormpy.RationalInterval](path)
    prop = stormpy.parse_properties(f'P=? [F<={horizon} "unsafe"]')[0]
    result = stormpy.model_checking(model, prop, uncertainty_resolution_mode=stormpy.UncertaintyResolutionMode.MAXIMIZE)
    return [Fraction(str(result.get_value(s))) for s in range(fixed.size)]


def _assert_as_storm(rows, row_states, fixed, horizon):
    """Storm's exact values: the padded values never below them, the unpadded ones within 1e-9 relative."""
    truth = storm_values(rows, row_states, fixed, horizon)
    got = robust_value_iteration(rows, row_states, fixed, horizon)
    plain = unpadded_values(rows, row_states, fixed, horizon)
    for state, (g, q, e) in enumerate(zip(got, plain, truth)):
        assert Fraction(float(g)) >= e, (state, float(g), float(e))
        assert abs(float(q) - float(e)) <= RELATIVE * float(e) + 1e-300, (state, float(q), float(e))
    return truth


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_chains())
def test_random_interval_chains_give_storms_value(chain):
    truth = _assert_as_storm(*chain)
    assert truth == _exact(*chain)  # Storm and the rational greedy agree exactly


GRID_2D = """
[model]
name = "grid_2d"
horizon = 6
[types.cell]
states = ["x0", "x1"]
inputs = []
process_noise = ["n0", "n1"]
dynamics = ["0.85*x0 - 0.2*x1 + n0", "0.2*x0 + 0.85*x1 + n1"]
internal_output = ["x0"]
[types.cell.sets]
state = { lower = [-1.0, -1.0], upper = [1.0, 1.0] }
input = { lower = [], upper = [] }
initial = { lower = [-0.3, -0.3], upper = [0.3, 0.3] }
unsafe = [{ lower = [0.9, -1.0], upper = [1.0, 1.0] }]
[types.cell.noise]
process = { kind = "gaussian", std = [0.1, 0.1] }
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
domain = "DOMAIN"
kinds = ["grid"]
"""


def _grid_chain(dimension: int, strict: bool):
    from oracles import scalar_case_text
    from netbarrier.certificates.grid import abstraction, grid_model, uniform_partition
    from netbarrier.interfaces.model_file import loads_model

    if dimension == 1:
        text = scalar_case_text("0.9*x + 0.1*n", ("gaussian", 1.0), (-1.0, 1.0), [(-1.0, -0.9), (0.9, 1.0)],
                                (-0.3, 0.3), 6, strict)
        slabs = [40]
    else:
        text = GRID_2D.replace("DOMAIN", "strict" if strict else "assumed")
        slabs = [8, 8]
    model = loads_model(text, "case.toml")
    sub, est = model.subsystem("cell")
    gm = grid_model(sub, est, model.controller_of("cell", (), "A"))
    chain = abstraction(gm, uniform_partition(gm, slabs), strict)
    return chain.rows, chain.row_states, chain.terminal_values(), model.horizon


@pytest.mark.parametrize("dimension", [1, 2])
@pytest.mark.parametrize("strict", [True, False], ids=["strict", "assumed"])
def test_the_grids_own_abstractions_give_storms_value(dimension, strict):
    rows, row_states, fixed, horizon = _grid_chain(dimension, strict)
    truth = _assert_as_storm(rows, row_states, fixed, horizon)
    assert 0 < max(truth[s] for s in row_states) < 1


# --- the compiled kernel (numba) against the numpy path: the same pivot and the same dual, bit for bit

def _both_paths(rows, values, pivot=None):
    from netbarrier.certificates.grid.value import _dual

    return _dual(rows, values, pivot, compiled=True), _dual(rows, values, pivot, compiled=False)


@st.composite
def _rows_and_values(draw):
    """Rows with ties, zero and full widths, rows whose lower bounds already hold all the mass (r <= 0)
    and empty rows, over values that repeat (ties in the greedy's order) or span 1e-12 to 1."""
    states = draw(st.integers(1, 12))
    grid = [0.0, 1.0, 1e-12, 3e-9, 0.5]
    values = np.array([draw(st.sampled_from(grid) | st.floats(0.0, 1.0)) for _ in range(states)])
    indptr, indices, lower, width = [0], [], [], []
    for _ in range(draw(st.integers(1, 8))):
        targets = draw(st.lists(st.integers(0, states - 1), max_size=states, unique=True))
        free = draw(st.booleans())  # no lower bounds: r = 1, and the widths may sum to several units
        for _ in targets:
            lo = 0.0 if free else draw(st.sampled_from([0.0, 0.1, 0.25, 1.0]) | st.floats(0.0, 1.0))
            lower.append(lo)
            width.append(draw(st.sampled_from([0.0, 1.0 - lo, 1e-17]) | st.floats(0.0, 1.0 - lo)))
        indices += targets
        indptr.append(len(indices))
    rows = IntervalRows(np.array(indptr), np.array(indices, dtype=np.int64), np.array(lower), np.array(width),
                        states)
    return rows, values


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_rows_and_values())
def test_the_compiled_kernel_gives_the_numpy_paths_pivot_and_dual_bit_for_bit(case):
    rows, values = case
    (kd, kp), (nd, np_) = _both_paths(rows, values)
    assert np.array_equal(kp, np_) and np.array_equal(kd, nd), (kp, np_, kd, nd)
    again = _both_paths(rows, values[::-1].copy())  # the kernel's hints from the first call change no number
    assert np.array_equal(again[0][0], again[1][0]) and np.array_equal(again[0][1], again[1][1])
    counts = np.diff(rows.indptr)
    for k in range(int(counts.max(initial=0))):  # every row split first at its k-th target's value
        hint = np.where(counts > k, rows.indices[np.minimum(rows.indptr[:-1] + k, max(rows.entries - 1, 0))], -1)
        hinted = kernel.dual_rows(rows.indptr, rows.indices, rows.lower, rows.width, 1.0 - rows.lower_sums(),
                                  values, None, hint.astype(np.int64))
        assert np.array_equal(hinted[1], np_) and np.array_equal(hinted[0], nd), (k, hinted, np_)
    given_pivot = np.linspace(0.0, 1.0, rows.rows)
    (gd, gp), (ngd, ngp) = _both_paths(rows, values, given_pivot)
    assert np.array_equal(gp, given_pivot) and np.array_equal(gd, ngd)


def test_the_kernel_finds_the_crossing_of_a_long_row_of_ties_and_tiny_widths():
    """A row of 10^5 entries: 10^5 - 1 ties at 1e-9 with widths 1e-12 and one value 1 with width 0.5;
    r = 0.5 + 5e-8 is used up inside the tie group, so the pivot is 1e-9 (not the row's smallest value,
    which a missed crossing gives: here also 1e-9, so a second row puts 0 below the ties)."""
    m = 100_000
    values = np.concatenate([[1.0], np.full(m - 1, 1e-9), [0.0]])
    indices = np.arange(m + 1, dtype=np.int64)
    width = np.concatenate([[0.5], np.full(m - 1, 1e-12), [0.4]])
    lower = np.zeros(m + 1)
    lower[-1] = 0.5 - 5e-8  # r = 1 - sum p_lo = 0.5 + 5e-8: the ties hold 1e-7 of mass, enough
    rows = IntervalRows(np.array([0, m + 1]), indices, lower, width, m + 1)
    (kd, kp), (nd, np_) = _both_paths(rows, values)
    assert kp[0] == np_[0] == 1e-9
    assert kd[0] == nd[0]


@pytest.mark.parametrize("hint", [-1, 0, 1, 2])
def test_the_kernels_exact_sums_do_not_overflow_when_a_tie_group_holds_more_than_the_mass(hint):
    """r = 1 (2^62 in fixed point); above the tie group 0.5, in it 1.5: their sum is 2^63, past int64.
    The greedy stops in the group: the pivot is its value (the first kernel took the wrapped sum for
    "short of r" and gave the row's smallest value, 0, a dual of 1.17 for the exact 0.72)."""
    values = np.array([1.0, 4 / 9, 4 / 9, 0.0])
    rows = IntervalRows(np.array([0, 4]), np.arange(4, dtype=np.int64), np.zeros(4),
                        np.array([0.5, 0.5, 1.0, 1.0]), 4)
    dual, pivot = kernel.dual_rows(rows.indptr, rows.indices, rows.lower, rows.width, np.array([1.0]), values,
                                   None, np.array([hint], np.int64))
    assert pivot[0] == 4 / 9
    assert dual[0] == pytest.approx(0.5 * 1.0 + 0.5 * 4 / 9, rel=1e-15)


@pytest.mark.parametrize("case", ["1-D gaussian", "1-D uniform", "2-D gaussian"])
@pytest.mark.parametrize("strict", [True, False], ids=["strict", "assumed"])
def test_the_compiled_abstraction_build_gives_the_numpy_products_bit_for_bit(case, strict):
    """The joint rows (outward-rounded products of the coordinates' slab bounds, the kept entries, the
    fail and stop entries) from :func:`kernel.joint_rows` and from numpy, on the grid's own models."""
    from oracles import scalar_case_text
    from netbarrier.certificates.grid import grid_model, uniform_partition
    from netbarrier.certificates.grid.abstraction import _rows_of, enclose_over_cells
    from netbarrier.interfaces.model_file import loads_model

    if case.startswith("1-D"):
        noise = ("gaussian", 1.0) if "gaussian" in case else ("uniform", -0.5, 0.5)
        text = scalar_case_text("0.9*x + 0.1*n", noise, (-1.0, 1.0), [(0.9, 1.0)], (-0.3, 0.3), 6, strict)
        slabs = [57]
    else:
        text, slabs = GRID_2D.replace("DOMAIN", "strict" if strict else "assumed"), [13, 9]
    model = loads_model(text, "case.toml")
    sub, est = model.subsystem("cell")
    gm = grid_model(sub, est, model.controller_of("cell", (), "A"))
    partition = uniform_partition(gm, slabs)
    lo, hi = partition.bounds()
    mean_lo, mean_hi = enclose_over_cells(gm.mean, lo, hi, gm.w_lower, gm.w_upper)
    compiled = _rows_of(gm, partition, mean_lo, mean_hi, strict, 8.5, compiled=True)
    plain = _rows_of(gm, partition, mean_lo, mean_hi, strict, 8.5, compiled=False)
    assert compiled[1].size > 4 * partition.cells
    for got, want in zip(compiled, plain):
        assert got.dtype.kind == want.dtype.kind and np.array_equal(got, want)
