"""Strategies synthesized on the grid (SPEC 6.5): :func:`synthesize_strategy`, :func:`certify_table_law`.

For a finite input set ``U_f ⊂ U`` (:func:`strategy_input_set`: ``count`` evenly spaced values per
input coordinate, ends included, and their Cartesian product) the interval Markov chain of the
same partition is built once per input value, the input fixed to that constant in the closed loop
(:func:`~netbarrier.certificates.grid.model.grid_model` with a constant law).  The robust dynamic
programme

.. math::  V_T = 1_{fail},\\qquad V_k(i) = \\min_{u \\in U_f} \\max_{p \\in P_i(u)} \\sum_j p_j V_{k+1}(j)

gives the time-varying strategy ``σ_k``.  What the controller sees decides what ``σ_k`` may depend
on: for a fully observed subsystem the cell of ``x`` (each grid cell its own minimiser); with an
estimator the grid is over ``(x, x̂)`` and the law sees the cell of ``x̂`` only, so all grid cells
with the same ``x̂`` cell share one input.  The rule used here is **certainty equivalence**: the
input that minimises ``B_u`` on the grid cell whose ``x`` cell holds the centre of the ``x̂`` cell (the
controller acts as if ``x = x̂``); ties (e.g. every input gives 1 there) are broken by the sum of
``B_u`` over every grid cell with that ``x̂`` cell, then by the first input of ``U_f``.  (The worst case
over the ``x`` cells, the other rule SPEC 6.5 names, is useless on a grid over the whole of ``X``: some
``x`` cell is unsafe, so every input ties at 1.)

The number handed out is never the programme's own: :func:`certify_table_law` takes the written
table (:class:`~netbarrier.models.table_law.TableLaw`), rebuilds one chain per distinct input it
uses from the model, iterates the closed loop (each cell's row at step ``k`` from the chain of the
input the table gives its observed cell at ``k``: mixed rows, the sound dual of
:func:`~netbarrier.certificates.grid.value.bellman_upper`) and validates it
(:func:`validate_strategy`): sampled rows of every chain recomputed in exact rationals and ``arb``
balls, the Bellman step of sampled rows redone exactly at every step, the claimed bound the largest
``V_0`` over the cells meeting ``I0``.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace
from fractions import Fraction

import numpy as np

from ...enums import CertificateStatus, DomainMode
from ...math import Polynomial
from ...models.systems import Controller
from ...models.table_law import TableLaw
from ...theory.bounds import Bound
from .abstraction import WINDOW_SIGMAS, Partition, _required_cuts, abstraction
from .certify import (IMPROVEMENT, MAX_DIMENSION, _initial_partition, halve_relevant, entry_budget, estimated_entries,
                      refinement_weights)
from .model import GridUnavailable, grid_model
from .validate import SAMPLED_ROWS, _arb, _check_row, exact_bellman
from .value import bellman_upper

__all__ = ["STRATEGY_THEOREM", "StrategyResult", "strategy_input_set", "constant_controller", "observed_cells",
           "partition_obstacle", "certainty_cells", "optimal_strategy", "synthesize_strategy", "certify_table_law",
           "closed_loop_values", "validate_strategy", "strategy_table", "event_text"]

STRATEGY_THEOREM = "grid strategy, SPEC 6.5 (robust value iteration of the closed loop of a written table law)"
STRATEGY_SECONDS = 60.0
"""No refinement of a strategy's partition starts that would end (by the last one's time) after this many
seconds (``certificate.grid_time_budget_s`` replaces it)."""
NEAR_ONE = 0.99
"""While the bound is at least this, the partition is refined whatever the improvement (within the budgets)."""
MAX_INPUTS = 4096
"""Largest ``|U_f|`` (one interval Markov chain per input value)."""


REACH_UNSUPPORTED = ("grid strategies bound the safety event only: a reach-avoid target (SPEC 2.7) is not "
                     "synthesized or certified for a table law yet")


def strategy_input_set(sub, count: int) -> np.ndarray:
    """``U_f`` of the subsystem ``sub``, shape ``(K, m)``: ``count`` evenly spaced values per input coordinate of ``U`` (ends
    included; ``count = 1``: the centre) and every combination, the first coordinate slowest."""
    lo, hi = np.asarray(sub.input_set.lower, float), np.asarray(sub.input_set.upper, float)
    if count == 1:
        axes = [np.array([0.5 * (a + b)]) for a, b in zip(lo, hi)]
    else:
        axes = [np.linspace(a, b, count) for a, b in zip(lo, hi)]
    return np.array(list(itertools.product(*axes)), float).reshape(-1, lo.size)


def constant_controller(sub, est, value) -> Controller:
    """The controller ``u = value`` (a constant per input) of ``sub`` over ``est``'s space."""
    return Controller(tuple(Polynomial.constant(float(v), est.space) for v in value), "constant")


def observed_cells(partition: Partition, n: int) -> np.ndarray:
    """Per grid cell of ``partition``, the index of the cell the controller sees: the grid cell itself when it has ``n``
    coordinates (fully observed), else the cell of the last ``n`` coordinates (the estimate ``x̂``)."""
    shape = partition.shape
    cells = np.arange(partition.cells)
    if len(shape) == n:
        return cells
    return cells % int(np.prod(shape[n:]))


def partition_obstacle(model, edges) -> str | None:
    """Why the cut points ``edges`` (per grid coordinate) are not a partition of the grid ``model``'s domain
    that keeps its unsafe boxes whole (sorted, the domain's ends first and last, every face of an unsafe box
    and of the initial boxes among the cuts), or None."""
    if len(edges) != model.dimension:
        return f"it has {len(edges)} coordinates, the grid has {model.dimension} ({', '.join(model.coordinates)})"
    for d, (cuts, required) in enumerate(zip(edges, _required_cuts(model))):
        c = np.asarray(cuts, float)
        name = model.coordinates[d]
        if c.ndim != 1 or c.size < 2 or not np.all(np.isfinite(c)) or not np.all(np.diff(c) > 0):
            return f"the cuts of {name} are not at least two finite, strictly increasing numbers"
        if c[0] != model.lower[d] or c[-1] != model.upper[d]:
            return f"the cuts of {name} run from {c[0]!r} to {c[-1]!r}, not over X = [{model.lower[d]!r}, " \
                   f"{model.upper[d]!r}]"
        missing = np.setdiff1d(required, c)
        if missing.size:
            return f"the cuts of {name} miss the faces {missing.tolist()} of the unsafe or initial boxes"
    return None


@dataclass(frozen=True, eq=False)
class StrategyResult:
    """A grid strategy of one subsystem and the certificate of its written table.

    Attributes
    ----------
    subsystem : str
        The subsystem's name.
    status : CertificateStatus
        Verified, no-useful-bound, unverified or unavailable.
    reason : str
        One line on the status.
    bound : float or None
        The written table's validated ``max V_0`` over the cells meeting ``I0`` (verified results only).
    law : TableLaw or None
        The table (on the observed coordinates).
    edges : tuple of tuple of float
        The grid partition (every grid coordinate).
    inputs : ndarray
        ``U_f`` (the distinct input values the table may use), shape ``(K, m)``.
    observed : tuple of str
        The coordinates the law looks up (the states, or their estimates).
    optimum : float or None
        The dynamic programme's own ``max V_0`` (fully observed: the optimum over ``U_f``-strategies on this
        abstraction; with an estimator: the value of the worst-case rule), for comparison only.
    cells, entries : int
        The partition's cells and the stored entries over every input's chain.
    validation : dict
        :func:`validate_strategy`'s report.
    build_s, solve_s, verify_s : float
        Seconds building chains, iterating values and validating.
    horizon : int
        T.
    domain : str
        The domain mode.
    """

    subsystem: str
    status: CertificateStatus
    reason: str
    bound: float | None = None
    law: TableLaw | None = None
    edges: tuple = ()
    inputs: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    observed: tuple = ()
    optimum: float | None = None
    cells: int = 0
    entries: int = 0
    validation: dict = field(default_factory=dict)
    build_s: float = 0.0
    solve_s: float = 0.0
    verify_s: float = 0.0
    horizon: int = 0
    domain: str = "strict"

    @property
    def verified(self) -> bool:
        """Whether the independent check accepted the bound."""
        return self.status is CertificateStatus.VERIFIED

    def delta(self) -> Bound:
        """The bound as a :class:`~netbarrier.theory.bounds.Bound` (verified results only; ValueError otherwise)."""
        if self.bound is None or not self.verified:
            raise ValueError(f"no bound: the strategy of {self.subsystem!r} is {self.status.value} ({self.reason})")
        return Bound(min(1.0, self.bound), STRATEGY_THEOREM, f"max of V_0 over the cells meeting I0 ({self.cells} "
                     f"cells)", event_text(self.domain), {"cells": self.cells, "horizon": self.horizon}, self.bound)

    def to_dict(self) -> dict:
        """JSON-ready summary (no table)."""
        return {"subsystem": self.subsystem, "status": self.status.value, "reason": self.reason, "bound": self.bound,
                "optimum": self.optimum, "cells": self.cells, "entries": self.entries, "inputs": len(self.inputs),
                "observed": list(self.observed), "horizon": self.horizon, "domain": self.domain,
                "build_s": self.build_s, "solve_s": self.solve_s, "verify_s": self.verify_s,
                "validation": self.validation, "event": event_text(self.domain)}


def event_text(domain) -> str:
    """The event a strategy bound is on, in words, for the domain mode ``domain``."""
    if str(domain) == DomainMode.STRICT.value or domain == DomainMode.STRICT:
        return "this subsystem's state enters X_b or its state or estimate leaves X"
    return "this subsystem's state enters X_b before its state or estimate leaves X"


def _unavailable(name, reason, options) -> StrategyResult:
    return StrategyResult(name, CertificateStatus.UNAVAILABLE, f"grid strategy skipped: {reason}",
                          horizon=options.horizon, domain=str(options.domain))


def _models(sub, est, inputs):
    """One grid model per input value (the input fixed to it), or raises GridUnavailable."""
    models = [grid_model(sub, est, constant_controller(sub, est, u)) for u in inputs]
    if models[0].dimension > MAX_DIMENSION:
        raise GridUnavailable(f"the grid would have {models[0].dimension} coordinates (at most {MAX_DIMENSION})")
    return models


def _chains(models, partition, strict):
    # the joint rows alone: the programme and its check use them (the factored step is not used here yet)
    return [abstraction(m, partition, strict, False, WINDOW_SIGMAS, with_marginals=False) for m in models]


def strategy_table(choice, inputs) -> np.ndarray:
    """The table ``(T, cells, m)`` of the input indices ``choice`` (``(T, cells)``) into ``inputs`` (``(K, m)``)."""
    return np.asarray(inputs, float)[np.asarray(choice, np.int64)]


def certainty_cells(partition: Partition, n: int) -> np.ndarray:
    """Per observed (``x̂``) cell of ``partition``, the grid cell whose ``x`` cell holds the ``x̂`` cell's centre (the
    cell the certainty-equivalence rule reads); for a fully observed grid (``n`` coordinates) the cells themselves."""
    shape = partition.shape
    if len(shape) == n:
        return np.arange(partition.cells)
    from ...models.table_law import cell_of

    observed = Partition(partition.edges[n:])
    lo, hi = observed.bounds()
    centre = 0.5 * (lo + hi)
    x_cell = cell_of(partition.edges[:n], [centre[:, d] for d in range(n)])
    return x_cell * observed.cells + np.arange(observed.cells)


def optimal_strategy(chains, observed, horizon: int, fully_observed: bool, certain=None):
    """The robust dynamic programme (module doc): ``(choice, V_0)``, the minimiser per step and observed cell
    (shape ``(T, C)``, indices into ``chains``) and the resulting ``V_0`` over every state.

    ``chains`` are the abstractions of one partition, one per input value; ``observed`` is the observed cell of
    every grid cell (:func:`observed_cells`); ``fully_observed`` says whether each grid cell takes its own
    minimiser; ``certain`` (:func:`certainty_cells`) is needed otherwise; ``horizon`` is T."""
    first = chains[0]
    fixed = first.terminal_values()
    rows_obs = observed[first.row_states]
    cells_obs = int(observed.max()) + 1 if observed.size else 0
    choice = np.zeros((horizon, cells_obs), np.int64)
    values = fixed.copy()
    K = len(chains)
    for k in range(horizon - 1, -1, -1):
        steps = np.stack([bellman_upper(c.rows, values) for c in chains])  # (K, rows)
        if fully_observed:
            per_cell = np.zeros((K, cells_obs))
            per_cell[:, rows_obs] = steps
            choice[k] = np.argmin(per_cell, axis=0)
        else:
            full = np.tile(fixed, (K, 1))
            full[:, first.row_states] = steps
            primary = full[:, certain]                                   # (K, C): B_u on the x = x̂ cell
            total = np.zeros((K, cells_obs))
            for u in range(K):
                total[u] = np.bincount(rows_obs, weights=steps[u], minlength=cells_obs)
            order = np.lexsort((np.arange(K)[:, None].repeat(cells_obs, 1), total, primary), axis=0)
            choice[k] = order[0]
        updated = fixed.copy()
        updated[first.row_states] = steps[choice[k][rows_obs], np.arange(rows_obs.size)]
        values = updated
    return choice, values


def closed_loop_values(chains, observed, choice) -> list:
    """``[V_0, ..., V_T]`` of the closed loop in which the grid cell ``i`` takes, at step ``k``, its row from
    ``chains[choice[k, observed[i]]]`` (every chain of one partition: the same row states and terminal values)."""
    first = chains[0]
    fixed = first.terminal_values()
    rows_obs = observed[first.row_states]
    horizon = choice.shape[0]
    values = [None] * (horizon + 1)
    values[horizon] = fixed.copy()
    for k in range(horizon - 1, -1, -1):
        used = choice[k][rows_obs]
        updated = fixed.copy()
        inner = np.empty(rows_obs.size)
        for u in np.unique(used):
            mask = used == u
            inner[mask] = bellman_upper(chains[int(u)].rows, values[k + 1])[mask]
        updated[first.row_states] = inner
        values[k] = updated
    return values


BELLMAN_STEPS = 12
"""Steps at which the sampled rows' Bellman step is redone exactly (all when ``T`` is at most this)."""
BELLMAN_ROWS = 6
"""Sampled rows (the worst initial ones first) whose Bellman step is redone at every checked step after 0 (at
step 0: every sampled row)."""


def validate_strategy(models, chains, observed, choice, values, bound: float, strict: bool, rng=0) -> dict:
    """Check the closed-loop certificate of a table law (see the module doc).

    ``models`` and ``chains`` are the grid models and chains of the inputs the table uses, ``observed`` the
    observed cell of each grid cell, ``choice`` the chain index per step and observed cell, ``values`` the
    iteration's ``[V_0..V_T]``, ``bound`` the claimed ``max V_0`` over the initial cells, ``strict`` the domain
    mode and ``rng`` picks the random rows.  Returns ``{"passed", "failure", "rows_checked", "entries_checked",
    "bellman_checked"}``.
    """
    rng = np.random.default_rng(rng)
    arb, fmpq = _arb()
    report = {"passed": False, "failure": None, "rows_checked": 0, "entries_checked": 0, "bellman_checked": 0}
    first = chains[0]
    cells = first.partition.cells
    for c in chains:
        if not (np.array_equal(c.row_states, first.row_states) and np.array_equal(c.initial, first.initial)):
            report["failure"] = "the chains of the inputs do not share their cells"
            return report
        slack = (np.diff(c.rows.indptr) + 2) * 2.0 ** -52
        if np.any(c.rows.lower_sums() > 1 + slack) or np.any(c.rows.upper_sums() < 1 - slack):
            report["failure"] = "a row's lower bounds sum above 1 or its upper bounds below 1"
            return report
    horizon = choice.shape[0]
    for k in range(horizon + 1):
        v = values[k]
        if np.any(v[:cells][first.unsafe] < 1) or v[first.fail] < 1:
            report["failure"] = f"an unsafe cell or the failure state has a value below 1 at step {k}"
            return report
    rows_obs = observed[first.row_states]
    v0 = values[0][:cells][first.row_states]
    start = first.initial[first.row_states]
    worst = np.flatnonzero(start)[np.argsort(-v0[start])][:SAMPLED_ROWS // 2]
    rest = np.setdiff1d(np.arange(first.rows.rows), worst)
    picked = rng.choice(rest, size=min(rest.size, SAMPLED_ROWS - worst.size), replace=False) if rest.size else rest
    sample = np.concatenate([worst, picked]).astype(int)
    bounds = first.partition.bounds()
    used_inputs = np.unique(choice)
    # every chain the table uses: its rows recomputed (the step-0 rows of the sample under their own input,
    # and a few random rows of every other input)
    checks = [(int(r), int(choice[0, rows_obs[r]])) for r in sample]
    for u in used_inputs:
        extra = rng.choice(first.rows.rows, size=min(first.rows.rows, 4), replace=False)
        checks += [(int(r), int(u)) for r in extra]
    for r, u in checks:
        failure = _check_row(models[u], chains[u], r, strict, arb, fmpq, bounds, rng)
        if failure:
            report["failure"] = f"input {u}: {failure}"
            return report
        report["rows_checked"] += 1
        report["entries_checked"] += int(chains[u].rows.indptr[r + 1] - chains[u].rows.indptr[r])
    steps = range(horizon) if horizon <= BELLMAN_STEPS else \
        sorted({0, *rng.choice(horizon, size=BELLMAN_STEPS - 1, replace=False).tolist()})
    for k in steps:
        for r in (sample if k == 0 else sample[:BELLMAN_ROWS]):
            u = int(choice[k, rows_obs[r]])
            cell = first.row_states[r]
            if Fraction(float(values[k][cell])) < exact_bellman(chains[u].rows, int(r), values[k + 1]):
                report["failure"] = f"cell {cell}, step {k}: the value iteration is below the exact Bellman step"
                return report
            report["bellman_checked"] += 1
    initial = values[0][:cells][first.initial]
    if initial.size and float(initial.max()) > bound:
        report["failure"] = f"the claimed bound {bound!r} is below the recomputed {float(initial.max())!r}"
        return report
    report["passed"] = True
    return report


def _status(name, bound, report, options, **common) -> StrategyResult:
    base = dict(horizon=options.horizon, domain=str(options.domain), validation=report, **common)
    if not report["passed"]:
        return StrategyResult(name, CertificateStatus.UNVERIFIED, f"the independent check rejected the strategy: "
                              f"{report['failure']}", **base)
    if bound >= 1:
        return StrategyResult(name, CertificateStatus.NO_USEFUL_BOUND, "the written strategy's bound is 1",
                              bound=bound, **base)
    return StrategyResult(name, CertificateStatus.VERIFIED, f"{common.get('cells', 0)} cells, "
                          f"{len(common.get('inputs', ()))} inputs, the written table's closed loop validated",
                          bound=bound, **base)


def _refine(model, partition: Partition, chain, values, max_cells: int, horizon: int, budget: float):
    """The grid kind's refinement (:func:`~netbarrier.certificates.grid.certify.halve_relevant`) within
    ``max_cells`` and the estimated-entry ``budget`` (shared by the chains of every input); None when nothing
    fits.  ``chain`` and ``values`` give the weights over ``horizon`` steps."""
    return halve_relevant(refinement_weights(chain, values, horizon), partition, max_cells,
                          lambda candidate: estimated_entries(model, candidate) <= budget)


def synthesize_strategy(sub, est, options, count: int, max_cells: int | None = None, rng=0) -> StrategyResult:
    """Synthesize the grid strategy of ``sub`` (with the estimator ``est``) over ``U_f`` of ``count`` values per
    input coordinate (:func:`strategy_input_set`), then certify the table it writes (:func:`certify_table_law`).

    ``options`` gives the domain mode and T; ``max_cells`` caps the partition (default ``options.grid_max_cells``;
    the entry budget is shared by the ``|U_f|`` chains); ``rng`` picks the validated rows.  A subsystem the grid
    does not apply to, or without inputs, gives an ``unavailable`` result (never an exception).
    """
    if not sub.inputs:
        return _unavailable(sub.name, "the subsystem has no input to choose", options)
    if options.reach is not None:
        return _unavailable(sub.name, REACH_UNSUPPORTED, options)
    inputs = strategy_input_set(sub, count)
    if len(inputs) > MAX_INPUTS:
        return _unavailable(sub.name, f"|U_f| = {len(inputs)} input values (at most {MAX_INPUTS})", options)
    try:
        models = _models(sub, est, inputs)
    except GridUnavailable as exc:
        return _unavailable(sub.name, str(exc), options)
    strict = options.domain == DomainMode.STRICT
    max_cells = options.grid_max_cells if max_cells is None else max_cells
    budget = STRATEGY_SECONDS if options.grid_time_budget_s is None else options.grid_time_budget_s
    steps = options.horizon * len(inputs)  # the entry budget is shared by the chains of every input
    begin = time.perf_counter()
    partition = _initial_partition(models[0], max_cells, steps)
    best, build_s, solve_s = None, 0.0, 0.0
    while True:
        t0 = time.perf_counter()
        try:
            chains = _chains(models, partition, strict)
        except (MemoryError, ArithmeticError) as exc:
            if best is None:
                return _unavailable(sub.name, str(exc), options)
            break
        t1 = time.perf_counter()
        observed = observed_cells(partition, models[0].n)
        choice, values = optimal_strategy(chains, observed, options.horizon, models[0].fully_observed,
                                            certainty_cells(partition, models[0].n))
        t2 = time.perf_counter()
        build_s, solve_s = build_s + t1 - t0, solve_s + t2 - t1
        start = values[:partition.cells][chains[0].initial]
        optimum = float(start.max()) if start.size else 1.0
        # a bound near 1 improves little in relative terms while a finer grid may still make it useful
        improved = best is None or optimum < best[0] * (1 - IMPROVEMENT) or min(optimum, best[0]) >= NEAR_ONE
        if best is None or optimum < best[0]:
            best = (optimum, partition, chains, choice)
        if not improved:
            break
        # refine where the chain of the input most used at step 0 carries the value-weighted width
        main = int(np.bincount(choice[0]).argmax())
        refined = _refine(models[0], partition, chains[main], values, max_cells, options.horizon, entry_budget(steps))
        predicted = 2.5 * (t2 - t0)
        if refined is None or time.perf_counter() - begin + predicted > budget:
            break
        partition = refined
    optimum, partition, chains, choice = best
    n = models[0].n
    observed_edges = partition.edges[:n] if models[0].fully_observed else partition.edges[n:]
    law = TableLaw(tuple(np.asarray(e, float) for e in observed_edges), strategy_table(choice, inputs),
                   0.5 * (np.asarray(sub.input_set.lower, float) + np.asarray(sub.input_set.upper, float)))
    result = certify_table_law(sub, est, law, tuple(tuple(float(v) for v in e) for e in partition.edges), options,
                               rng=rng, prepared=(models, chains, inputs))
    return replace(result, optimum=optimum, build_s=result.build_s + build_s, solve_s=result.solve_s + solve_s)


def certify_table_law(sub, est, law: TableLaw, edges, options, rng=0, prepared=None) -> StrategyResult:
    """The validated closed-loop bound of the written table ``law`` of ``sub`` with ``est`` on the grid partition
    ``edges`` (cut points per grid coordinate), under ``options`` (domain mode, T): the chains of the inputs the
    table uses are built from the model (``prepared``, ``(models, chains, inputs)`` of the synthesis, saves
    building them twice), the closed loop iterated (:func:`closed_loop_values`) and checked
    (:func:`validate_strategy`, its rows picked by ``rng``).  A table or partition that does not fit gives an
    ``unverified`` result with the reason (the file reader refuses them first, naming the key)."""
    if options.reach is not None:
        return StrategyResult(sub.name, CertificateStatus.UNAVAILABLE, REACH_UNSUPPORTED, horizon=options.horizon,
                              domain=str(options.domain))
    t0 = time.perf_counter()
    table = np.asarray(law.inputs, float)
    if table.ndim != 3 or table.shape[0] != options.horizon or table.shape[2] != len(sub.inputs):
        return StrategyResult(sub.name, CertificateStatus.UNVERIFIED, f"the table's shape {table.shape} is not "
                              f"(T = {options.horizon}, cells, {len(sub.inputs)} inputs)", horizon=options.horizon,
                              domain=str(options.domain))
    lo, hi = np.asarray(sub.input_set.lower, float), np.asarray(sub.input_set.upper, float)
    if np.any(~np.isfinite(table)) or np.any(table < lo) or np.any(table > hi):
        return StrategyResult(sub.name, CertificateStatus.UNVERIFIED, "the table has an input outside U",
                              horizon=options.horizon, domain=str(options.domain))
    flat = table.reshape(-1, table.shape[2])
    distinct, index = np.unique(flat, axis=0, return_inverse=True)
    choice = index.reshape(table.shape[:2])
    strict = options.domain == DomainMode.STRICT
    if prepared is not None:
        models, chains, inputs = prepared
        order = [int(np.flatnonzero(np.all(inputs == u, axis=1))[0]) for u in distinct]
        models, chains = [models[i] for i in order], [chains[i] for i in order]
    else:
        try:
            models = _models(sub, est, distinct)
        except GridUnavailable as exc:
            return _unavailable(sub.name, str(exc), options)
    why = partition_obstacle(models[0], edges)
    if why is not None:
        return StrategyResult(sub.name, CertificateStatus.UNVERIFIED, f"the partition does not fit the model: {why}",
                              horizon=options.horizon, domain=str(options.domain))
    partition = Partition(tuple(np.asarray(e, float) for e in edges))
    n = models[0].n
    observed_edges = partition.edges[:n] if models[0].fully_observed else partition.edges[n:]
    if len(law.edges) != n or any(not np.array_equal(np.asarray(a, float), b) for a, b in zip(law.edges,
                                                                                              observed_edges)):
        return StrategyResult(sub.name, CertificateStatus.UNVERIFIED, "the table's cells are not the observed "
                              "coordinates' cells of the partition", horizon=options.horizon,
                              domain=str(options.domain))
    observed = observed_cells(partition, n)
    if choice.shape[1] != int(np.prod([len(e) - 1 for e in observed_edges])):
        return StrategyResult(sub.name, CertificateStatus.UNVERIFIED, f"the table has {choice.shape[1]} cells, the "
                              f"observed partition {int(observed.max()) + 1}", horizon=options.horizon,
                              domain=str(options.domain))
    if prepared is None:
        try:
            chains = _chains(models, partition, strict)
        except (MemoryError, ArithmeticError) as exc:
            return _unavailable(sub.name, str(exc), options)
    t1 = time.perf_counter()
    values = closed_loop_values(chains, observed, choice)
    initial = values[0][:partition.cells][chains[0].initial]
    bound = float(initial.max()) if initial.size else 1.0
    t2 = time.perf_counter()
    report = validate_strategy(models, chains, observed, choice, values, bound, strict, rng)
    t3 = time.perf_counter()
    observed_names = models[0].coordinates[:n] if models[0].fully_observed else models[0].coordinates[n:]
    return _status(sub.name, bound, report, options, law=law, edges=tuple(tuple(float(v) for v in e) for e in edges),
                   inputs=distinct, observed=tuple(observed_names), cells=partition.cells,
                   entries=int(sum(c.rows.entries for c in chains)), build_s=t1 - t0, solve_s=t2 - t1,
                   verify_s=t3 - t2)
