"""The grid certificate of one subsystem (SPEC 2.5): :func:`certify_grid`, :class:`GridResult`.

Start from an even partition, solve the robust value iteration, validate, then refine the
slabs that carry the most value-weighted interval width (:func:`refinement_weights`) and repeat
while the bound improves by more than :data:`IMPROVEMENT` and the cell and time budgets last.
Every partition's validated bound is an upper bound of the same probability, so the smallest
is kept.  In a network the bound assumes ``w, wh in W`` at every step before the failure, which
the range check of every edge (``h1(X_j) ⊆ W_i``) guarantees while every subsystem is in its
domain: the union over subsystems is sound exactly as for the barriers (SPEC 4.2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ...enums import Approach, CertificateKind, CertificateStatus, DomainMode
from ...errors import ModelError
from ...options import CertificationOptions
from ...theory.bounds import Bound
from ...theory.composition import LocalConstants
from .abstraction import MAX_ENTRIES, WINDOW_SIGMAS, _required_cuts, Abstraction, Partition, abstraction, uniform_partition
from .model import GridUnavailable, grid_model
from .probability import sqrt_bounds
from .reach import effective_reach, exits_fail, value_chain
from .validate import validate_grid
from .value import lower_value_iteration, robust_value_iteration

__all__ = ["GRID_THEOREM", "MAX_DIMENSION", "IMPROVEMENT", "GridResult", "certify_grid", "describe_grid", "grid_bound",
           "halve_relevant", "grid_entries", "grid_obstacle", "recheck_grid", "refinement_weights", "grid_unavailable", "fits_budget",
           "joint_rows_fit", "FACTORED_STEPS"]

GRID_THEOREM = "grid, SPEC 2.5 (robust value iteration of an interval Markov chain)"
MAX_DIMENSION = 4
"""Largest grid dimension (``dim z``) tried."""
IMPROVEMENT = 0.01
"""Refinement stops when the bound improves by less than this fraction."""
RELEVANT = 1e-9
"""A slab carrying less than this share of its coordinate's largest weight is not refined."""


@dataclass(frozen=True, eq=False)
class GridResult:
    """A grid certificate of one subsystem.  ``bound`` is handed out only when ``status`` is verified.

    Attributes
    ----------
    approach : str
        ``"A"`` (the pair, or the state when fully observed).
    subsystem : str
        The subsystem's name.
    status : CertificateStatus
        Verified, no-useful-bound, unverified or unavailable (the kind does not apply).
    reason : str
        One line on the status.
    options : CertificationOptions
        The options (``kinds == ("grid",)``).
    bound : float or None
        ``delta_i``: the largest ``V_0`` over the cells that meet ``I0``.
    cells, entries : int
        The size of the partition and of the transition matrix that gave ``bound``.
    history : tuple of dict
        One entry per partition tried: ``cells``, ``entries``, ``bound``, ``seconds``, ``factored_only`` (the
        marginals alone, no joint rows).
    validation : dict
        The independent check's report (:func:`~netbarrier.certificates.grid.validate.validate_grid`).
    build_s, solve_s, verify_s : float
        Seconds spent building abstractions, iterating values and validating.
    hints : tuple of ndarray
        Initial pairs ``(x, xh)`` at the centres of the most dangerous initial cells, most dangerous
        first: where a witness search should start (not a guarantee).
    stopped : str
        What ended the refinement (no improvement, the sizes, or an explicit time budget).
    edges : tuple of tuple of float
        The cut points per coordinate of the partition that gave ``bound`` (what a cache entry keeps).
    sigmas : float or None
        The window of that partition's rows, in standard deviations.
    """

    approach: str
    subsystem: str
    status: CertificateStatus
    reason: str
    options: CertificationOptions
    bound: float | None = None
    cells: int = 0
    entries: int = 0
    history: tuple = ()
    validation: dict = field(default_factory=dict)
    build_s: float = 0.0
    solve_s: float = 0.0
    verify_s: float = 0.0
    hints: tuple = ()
    stopped: str = ""
    edges: tuple = ()
    sigmas: float | None = None

    barrier = None          # a grid has no polynomial (the report's barrier figures skip it)
    verification = None
    solver: dict = field(default_factory=dict)  # no solver: always empty (the keys of a barrier result)
    infeasible_condition = None
    gram_margin = float("nan")

    @property
    def verified(self) -> bool:
        """Whether the independent check accepted the bound."""
        return self.status is CertificateStatus.VERIFIED

    @property
    def constants(self) -> LocalConstants | None:
        """The bound in the sum form the union composes: ``gamma = delta_i``, ``lambda = 1``, ``psi = 0``."""
        if not self.verified:
            return None
        return LocalConstants(self.bound, 1.0, 1.0, 0.0, 0.0, 0.0)

    def delta(self, horizon: int | None = None) -> Bound:
        """``delta_i`` as a :class:`~netbarrier.theory.bounds.Bound` (verified results only); ``horizon`` is
        accepted for the interface of a barrier result and must be the options' T (the grid is built for it)."""
        if horizon is not None and horizon != self.options.horizon:
            raise ModelError(f"the grid certificate of {self.subsystem!r} is for T = {self.options.horizon}, "
                             f"not {horizon}")
        if not self.verified:
            raise ModelError(f"no bound: the grid certificate of {self.subsystem!r} is {self.status.value} "
                             f"({self.reason})")
        strict = self.options.domain == DomainMode.STRICT
        event = ("this subsystem's state enters X_b or its state or estimate leaves X" if strict
                 else "this subsystem's state enters X_b before its state or estimate leaves X")
        return Bound(min(1.0, self.bound), GRID_THEOREM, f"max of V_0 over the {self.cells} cells meeting I0",
                     event, {"cells": self.cells, "entries": self.entries, "horizon": self.options.horizon},
                     self.bound)

    def to_dict(self) -> dict:
        """JSON-ready dictionary with the keys of a local barrier result (``gamma = delta_i``, ``lambda = 1``,
        ``psi = 0``) and the grid's size."""
        out = {"approach": self.approach, "subsystem": self.subsystem, "status": self.status.value,
               "kind": CertificateKind.GRID.value, "reason": self.reason, "degree": 0,
               "domain": self.options.domain, "kappa": None, "build_s": self.build_s, "solve_s": self.solve_s,
               "verify_s": self.verify_s, "solver": {}, "infeasible_condition": None}
        if self.verified:
            d = self.delta()
            out.update(gamma=self.bound, psi=0.0, rho=0.0, psi_effective=0.0, delta_i=d.value, useful=d.useful,
                       min_gram_margin=None)
            out["lambda"] = 1.0
        return out


def grid_unavailable(subsystem: str, options: CertificationOptions, reason: str) -> GridResult:
    """The result for ``subsystem`` (a name) when the grid kind does not apply: ``unavailable`` with
    ``reason``, under ``options``."""
    return GridResult(Approach.A, subsystem, CertificateStatus.UNAVAILABLE, f"grid kind skipped: {reason}", options)


def grid_bound(chain: Abstraction, horizon: int, check_inputs: bool, reach: str | None = None):
    """``(delta, V_0, V_1)``: the largest ``V_0`` over the initial cells of ``chain``, ``V_0`` and ``V_1``.

    ``horizon`` is T, ``check_inputs`` whether the cells whose input may leave ``U`` count as failures
    before T, and ``reach`` the reach-avoid form (None: safety; the values are then over the states of
    :func:`~netbarrier.certificates.grid.reach.value_chain`).  Where ``chain`` has marginals (safety), every
    step is the smaller of the joint and the factored one (a network's reach-avoid chain renumbers the joint
    rows into two copies: the joint step alone there)."""
    vc = value_chain(chain, reach, check_inputs)
    values, following = robust_value_iteration(vc.rows, vc.row_states, vc.fixed, horizon, vc.failing,
                                                with_next=True, marginals=None if reach == "network" else chain.marginals,
                                                marginal_rows=vc.base_rows)
    start = values[vc.starts]
    return (float(start.max()) if start.size else 1.0), values, following


def refinement_weights(chain: Abstraction, values: np.ndarray, horizon: int) -> list:
    """Per coordinate, the share of the bound's looseness each slab carries.

    A cell's looseness is its value-weighted interval width ``sum_j (p_hi - p_lo)_ij V_0(j)``
    (what the adversary's freedom adds to its Bellman step), weighted by how often a path from the
    cell that gives the bound visits it (the occupation of the lower transition probabilities
    over ``horizon`` steps); summed over the cells of each slab.  ``chain`` is the abstraction and
    ``values`` its ``V_0``.
    """
    import scipy.sparse as sp

    if chain.rows is None:
        return _factored_weights(chain, values)
    rows, cells = chain.rows, chain.partition.cells
    row_ids = rows.row_ids()
    gap = np.bincount(row_ids, weights=rows.width * values[rows.indices], minlength=rows.rows)
    inner = rows.indices < cells
    lower = sp.csr_matrix((rows.lower[inner], (row_ids[inner], rows.indices[inner])), shape=(rows.rows, cells))
    start = np.where(chain.initial[chain.row_states], values[chain.row_states], -1.0)
    occupation = np.zeros(rows.rows)
    visit = np.zeros(rows.rows)
    visit[int(np.argmax(start))] = 1.0
    for _ in range(horizon):
        occupation += visit
        visit = (lower.T @ visit)[chain.row_states]
    per_cell = np.zeros(cells)
    per_cell[chain.row_states] = occupation * gap
    grid = per_cell.reshape(chain.partition.shape)
    return [grid.sum(axis=tuple(a for a in range(grid.ndim) if a != d)) for d in range(grid.ndim)]


def _factored_weights(chain: Abstraction, values: np.ndarray) -> list:
    """:func:`refinement_weights` of a factored-only abstraction: a cell's looseness is its value times the
    total width of its marginals (no occupation: the lower kernel is not stored), summed over each slab."""
    m, cells = chain.marginals, chain.partition.cells
    spread = m.width.sum(axis=(0, 2)) + m.tail.sum(axis=0) + m.exit_width.sum(axis=0)
    per_cell = np.zeros(cells)
    per_cell[chain.row_states] = spread * values[chain.row_states]
    grid = per_cell.reshape(chain.partition.shape)
    return [grid.sum(axis=tuple(a for a in range(grid.ndim) if a != d)) for d in range(grid.ndim)]


def _work(chain: Abstraction) -> int:
    """The values one Bellman step reads: the joint entries, or the marginals' window products."""
    return chain.rows.entries if chain.rows is not None else chain.marginals.product_entries


FACTORED_STEPS = 1_000_000_000
"""The refinement's budget of window-product values times the horizon for a factored-only abstraction
(about 20 s of value iteration), where the joint rows would exceed :func:`entry_budget`."""


def joint_rows_fit(model, partition: Partition, horizon: int, sigmas: float) -> bool:
    """Whether the refinement stores the joint rows of ``partition`` for the grid ``model`` (within
    :func:`entry_budget` of the ``horizon``, windows of ``sigmas`` standard deviations, or one coordinate),
    else the marginals alone (SPEC 2.5.1); :func:`recheck_grid` makes the same choice."""
    return model.dimension == 1 or estimated_entries(model, partition, sigmas) <= entry_budget(horizon)


def _joint_choice(model, partition: Partition, horizon: int, sigmas: float, reach) -> bool | None:
    """The ``joint`` argument of :func:`~.abstraction.abstraction` for the refinement and its re-check (the same
    choice in both): a network's reach-avoid needs the joint rows (True); else False beyond the joint budget
    (the marginals alone), and within it None (the joint rows, unless their exact count passes
    :data:`~.abstraction.MAX_ENTRIES`: then the marginals alone)."""
    if reach == "network":
        return True
    return None if joint_rows_fit(model, partition, horizon, sigmas) else False


def fits_budget(model, partition: Partition, horizon: int, sigmas: float = WINDOW_SIGMAS,
                factored: bool = True) -> bool:
    """Whether ``partition`` of the grid ``model`` (windows of ``sigmas`` standard deviations) fits the
    refinement's budgets for ``horizon`` steps: the joint entries within :func:`entry_budget`, or, when
    ``factored`` (a factored-only abstraction may serve: safety) and with two coordinates or more, the
    window products within :data:`FACTORED_STEPS` over the horizon (its memory is checked when it is built)."""
    entries = estimated_entries(model, partition, sigmas)
    return entries <= entry_budget(horizon) or (factored and model.dimension > 1
                                                 and entries * horizon <= FACTORED_STEPS)


ENTRY_STEPS = 100_000_000
"""The refinement's budget of stored entries times the horizon (about 20 s of value iteration)."""


def _noise_scale(noise) -> float:
    if noise.gaussian:
        return sqrt_bounds(noise.variance)[0]
    return float(noise.upper - noise.lower)


def window_sigmas(bound: float | None, horizon: int, dimension: int) -> float:
    """The window (in standard deviations) of the next partition: wide enough that the mass it moves to
    ``FAIL`` (at most ``2 Q(r)`` per coordinate and step, over ``horizon`` steps and ``dimension``
    coordinates) adds at most a thousandth of the last ``bound``; :data:`WINDOW_SIGMAS` before any bound,
    never below 4."""
    from scipy.special import ndtri

    if bound is None or bound <= 0:
        return WINDOW_SIGMAS
    share = 1e-3 * bound / (2 * horizon * dimension)
    return float(np.clip(-ndtri(share) if share < 0.5 else 0.0, 4.0, WINDOW_SIGMAS))


def estimated_entries(model, partition: Partition, sigmas: float = WINDOW_SIGMAS) -> float:
    """About how many entries the abstraction of ``partition`` stores for the grid ``model``: per cell, a
    window of ``2 sigmas`` standard deviations (or the uniform support) per coordinate, in mean slab widths."""
    total = float(partition.cells)
    for d, (n, nz) in enumerate(zip(partition.shape, model.noise)):
        span = (2 * sigmas if nz.gaussian else 1.0) * _noise_scale(nz)
        total *= min(n, np.ceil(span * n / (model.upper[d] - model.lower[d])) + 2)
    return total


def entry_budget(horizon: int) -> float:
    """The most stored entries a partition may have for ``horizon`` steps of value iteration."""
    return min(MAX_ENTRIES, ENTRY_STEPS / max(1, horizon))


def _initial_partition(model, max_cells: int, horizon: int) -> Partition:
    """The first partition: slabs an eighth of the noise scale wide (a standard deviation, or a uniform
    noise's support), coarsened evenly to a quarter of ``max_cells`` and of the entry budget."""
    width = model.upper - model.lower
    scale = np.array([_noise_scale(nz) for nz in model.noise])
    slabs = np.maximum(2.0, np.ceil(width / (scale / 8)))
    while True:
        partition = uniform_partition(model, [int(n) for n in slabs])
        small = partition.cells <= max_cells / 4 and estimated_entries(model, partition) <= entry_budget(horizon) / 4
        if small or slabs.max() <= 2:
            return partition
        slabs = np.maximum(2.0, np.floor(slabs * 0.8))


def _applicable_model(sub, est, ctrl):
    """``(GridModel, None)``, or ``(None, reason)`` when the grid kind does not apply to this closed loop."""
    try:
        model = grid_model(sub, est, ctrl)
    except GridUnavailable as exc:
        return None, str(exc)
    if model.dimension > MAX_DIMENSION:
        return None, f"the grid would have {model.dimension} coordinates (at most {MAX_DIMENSION})"
    return model, None


def grid_obstacle(sub, est, ctrl) -> str | None:
    """Why the grid kind does not apply to the closed loop of ``sub``, ``est`` and ``ctrl``, or None."""
    return _applicable_model(sub, est, ctrl)[1]


def grid_entries(sub, est, ctrl, options: CertificationOptions) -> tuple[float, float]:
    """``(entries of the first partition, most entries any partition may store)`` of the grid of the closed
    loop of ``sub``, ``est`` and ``ctrl`` under ``options`` (the sizes its cost follows; ``(0, 0)`` when the
    kind does not apply)."""
    model, _ = _applicable_model(sub, est, ctrl)
    if model is None:
        return 0.0, 0.0
    first = _initial_partition(model, options.grid_max_cells, options.horizon)
    return float(estimated_entries(model, first)), float(entry_budget(options.horizon))


def describe_grid(sub, est, ctrl, options: CertificationOptions) -> str:
    """One line on the grid kind for the subsystem ``sub`` with ``est`` and ``ctrl`` under ``options`` (what
    ``netbarrier check`` prints): its coordinates, the size of the first partition and of its transition
    matrix, the budgets, or why it does not apply."""
    model, reason = _applicable_model(sub, est, ctrl)
    if model is None:
        return f"grid: does not apply ({reason})"
    first = _initial_partition(model, options.grid_max_cells, options.horizon)
    return (f"grid: z = ({', '.join(model.coordinates)}), first partition {first.cells} cells "
            f"({' x '.join(str(n) for n in first.shape)}), about {estimated_entries(model, first):.3g} transition "
            f"entries; refined up to {options.grid_max_cells} cells or {entry_budget(options.horizon):.3g} entries"
            + ("" if options.grid_time_budget_s is None else f", or for {options.grid_time_budget_s:g} s"))


def certify_grid(sub, est, ctrl, options: CertificationOptions, max_cells: int = 200_000,
                 time_budget_s: float | None = None, rng=0) -> GridResult:
    """The grid certificate (SPEC 2.5) of the subsystem ``sub`` with ``est`` and ``ctrl``, approach A.

    Parameters
    ----------
    sub, est, ctrl : Subsystem, Estimator, Controller
        The closed loop (``ctrl`` None only without inputs).
    options : CertificationOptions
        Domain mode, horizon T and ``input_bounds`` are read.
    max_cells : int
        The largest partition tried (default 200 000).
    time_budget_s : float or None
        No refinement is started that would end (by the time per entry so far) after this many
        seconds; the first partition always runs (default None: the sizes alone decide, so the bound
        does not depend on the machine's load).  The result's ``stopped`` says what ended the
        refinement.
    rng : seed or Generator
        Picks the cells the independent check recomputes (default 0).
    """
    options = options.for_search(kind=CertificateKind.GRID)
    model, reason = _applicable_model(sub, est, ctrl)
    if model is None:
        return grid_unavailable(sub.name, options, reason)
    reach = effective_reach(model, options)
    strict = exits_fail(options, reach)
    start = time.perf_counter()
    partition = _initial_partition(model, max_cells, options.horizon)
    best, coarsest, history, build_s, solve_s = None, None, [], 0.0, 0.0
    sigmas = WINDOW_SIGMAS
    while True:
        t0 = time.perf_counter()
        try:
            chain = abstraction(model, partition, strict, options.input_bounds, sigmas,
                                joint=_joint_choice(model, partition, options.horizon, sigmas, reach))
        except (MemoryError, ArithmeticError) as exc:
            if best is None:
                return grid_unavailable(sub.name, options, str(exc))
            stopped = f"the next partition could not be built ({exc})"
            break
        t1 = time.perf_counter()
        bound, values, following = grid_bound(chain, options.horizon, options.input_bounds, reach)
        t2 = time.perf_counter()
        build_s, solve_s = build_s + t1 - t0, solve_s + t2 - t1
        history.append({"cells": partition.cells, "entries": chain.entries, "bound": bound,
                        "seconds": t2 - t0, "factored_only": chain.rows is None})
        improved = best is None or bound < best[0] * (1 - IMPROVEMENT)
        if best is None or bound < best[0]:
            best, best_sigmas = (bound, chain, values, following), sigmas
        coarsest = coarsest or (chain, values)
        if not improved:
            stopped = f"the last refinement improved the bound by less than {IMPROVEMENT:.0%}"
            break
        sigmas = window_sigmas(best[0], options.horizon, model.dimension)  # this refinement's and the next chain's
        refined = _refine(model, partition, chain, values, max_cells, options.horizon, sigmas, reach != "network")
        if refined is None:
            stopped = (f"no finer partition fits {max_cells} cells and {entry_budget(options.horizon):.3g} "
                       f"entries (grid_max_cells, the entry budget)")
            break
        # the next partition's time, predicted from this one's per stored entry (twice: it grows faster)
        predicted = 2 * (t2 - t0) * estimated_entries(model, refined, sigmas) / max(1, _work(chain))
        if time_budget_s is not None and time.perf_counter() - start + predicted > time_budget_s:
            stopped = f"the next partition would end after the time budget of {time_budget_s:g} s"
            break
        partition = refined
    result = _validated(sub.name, model, options, best, tuple(history), build_s, solve_s, rng,
                        _hints(model, *coarsest, options, best[0]))
    return replace(result, stopped=stopped, reason=f"{result.reason}; the refinement stopped: {stopped}",
                   edges=tuple(tuple(float(v) for v in e) for e in best[1].partition.edges), sigmas=best_sigmas)


def recheck_grid(sub, est, ctrl, options: CertificationOptions, edges, sigmas: float, claimed: float,
                 rng=0) -> GridResult:
    """Re-validate a saved grid certificate (a cache entry): the interval Markov chain of the saved partition
    ``edges`` (cut points per coordinate) and window ``sigmas`` is rebuilt from the model, its value iterated
    and independently checked (:func:`~netbarrier.certificates.grid.validate.validate_grid`), as
    :func:`certify_grid` does for the partition it chose; nothing of the entry but the partition is used.
    Verified only when that bound is not above the ``claimed`` one.

    Parameters
    ----------
    sub, est, ctrl : Subsystem, Estimator, Controller
        The closed loop the entry claims to certify.
    options : CertificationOptions
        Domain mode, horizon and ``input_bounds``.
    edges : sequence of sequence of float
        The saved partition's cut points per grid coordinate.
    sigmas : float
        The saved window (standard deviations stored per row).
    claimed : float
        The saved bound.
    rng : seed or Generator
        Picks the rows the independent check recomputes (default 0).
    """
    options = options.for_search(kind=CertificateKind.GRID)
    model, reason = _applicable_model(sub, est, ctrl)
    if model is None:
        return grid_unavailable(sub.name, options, reason)
    cuts = [np.asarray(e, dtype=float) for e in edges]
    if len(cuts) != model.dimension or any(c.ndim != 1 or c.size < 2 or not np.all(np.diff(c) > 0) for c in cuts) \
            or any(c[0] != lo or c[-1] != hi for c, lo, hi in zip(cuts, model.lower, model.upper)):
        return GridResult(Approach.A, sub.name, CertificateStatus.UNVERIFIED, "the saved partition does not fit "
                          "the model's grid domain", options)
    # a cell that straddles a face of an unsafe box is not flagged unsafe (its value would start at 0): every
    # partition must cut at those faces, as every partition the search builds does
    if any(np.setdiff1d(required, c).size for required, c in zip(_required_cuts(model), cuts)):
        return GridResult(Approach.A, sub.name, CertificateStatus.UNVERIFIED, "the saved partition does not cut at "
                          "every face of the unsafe and initial boxes (a cell would straddle the unsafe set)", options)
    t0 = time.perf_counter()
    partition = Partition(tuple(cuts))
    reach = effective_reach(model, options)
    chain = abstraction(model, partition, exits_fail(options, reach), options.input_bounds, float(sigmas),
                        joint=_joint_choice(model, partition, options.horizon, float(sigmas), reach))
    t1 = time.perf_counter()
    bound, values, following = grid_bound(chain, options.horizon, options.input_bounds, reach)
    history = ({"cells": chain.partition.cells, "entries": chain.entries, "bound": bound,
                "seconds": time.perf_counter() - t0, "factored_only": chain.rows is None},)
    result = _validated(sub.name, model, options, (bound, chain, values, following), history, t1 - t0,
                        time.perf_counter() - t1, rng, _hints(model, chain, values, options, bound))
    if result.verified and not bound <= claimed:
        return replace(result, status=CertificateStatus.UNVERIFIED,
                       reason=f"the saved bound {claimed!r} is below the partition's validated bound {bound!r}")
    return replace(result, edges=tuple(tuple(float(v) for v in c) for c in cuts), sigmas=float(sigmas),
                   stopped="re-validated from the saved partition")


def halve_relevant(weights, partition: Partition, max_cells: int, fits) -> Partition | None:
    """Halve every slab of ``partition`` whose weight is at least :data:`RELEVANT` of its coordinate's largest,
    heaviest first, as many as ``max_cells`` and ``fits(candidate)`` (the budget) allow; None when nothing changes.  Halving
    all of them is what reliably tightens the bound; the ``weights`` (one array per coordinate, e.g.
    :func:`refinement_weights`) only spare the slabs that carry no part of it."""
    refined = partition
    for d, w in enumerate(weights):
        n = w.size
        room = int(np.floor(n * (max_cells / refined.cells - 1)))
        relevant = int(np.sum(w >= RELEVANT * w.max())) if w.max() > 0 else n
        chosen = np.argsort(-w, kind="stable")[:min(room, relevant)]
        while chosen.size:
            candidate = refined.split(d, chosen)
            if fits(candidate):
                refined = candidate
                break
            chosen = chosen[:chosen.size // 2]
    return None if refined.cells == partition.cells else refined


def _refine(model, partition: Partition, chain: Abstraction, values, max_cells: int, horizon: int,
            sigmas: float, factored: bool = True) -> Partition | None:
    """:func:`halve_relevant` by the chain's :func:`refinement_weights`, within the grid's budgets
    (:func:`fits_budget`; ``factored`` False: the joint rows' alone, as reach-avoid needs them)."""
    return halve_relevant(refinement_weights(chain, values, horizon), partition, max_cells,
                          lambda candidate: fits_budget(model, candidate, horizon, sigmas, factored))


HINTS = 32
"""How many witness hints a grid result keeps."""


def _hints(model, chain: Abstraction, values, options, bound: float) -> tuple:
    """The centres ``(x, xh)`` of the :data:`HINTS` initial cells of ``chain`` (the coarsest partition: cheap)
    where the danger is largest: by the minimising adversary's value (where failure is likely under
    every distribution of the intervals), then by ``V_0``; none when the certified ``bound`` is too
    small for a witness to see a failure."""
    cells = np.flatnonzero(chain.initial & ~chain.unsafe)
    if not cells.size or bound < 1e-4 or chain.rows is None:  # (the minimising adversary needs the joint rows)
        return ()
    vc = value_chain(chain, effective_reach(model, options), False)
    certain = lower_value_iteration(vc.rows, vc.row_states, vc.fixed, options.horizon)
    order = cells[np.lexsort((-values[cells], -certain[cells]))[:HINTS]]
    lo, hi = chain.partition.bounds()
    centres = 0.5 * (lo[order] + hi[order])
    if model.fully_observed:
        centres = np.concatenate([centres, centres], axis=1)
    return tuple(centres)


def _validated(name, model, options, best, history, build_s, solve_s, rng, hints) -> GridResult:
    bound, chain, values, following = best
    t0 = time.perf_counter()
    report = validate_grid(model, chain, bound, values, following, options, history, rng=rng)
    verify_s = time.perf_counter() - t0
    common = dict(cells=chain.partition.cells, entries=chain.entries, history=history, validation=report,
                  build_s=build_s, solve_s=solve_s, verify_s=verify_s, hints=hints)
    if not report["passed"]:
        return GridResult(Approach.A, name, CertificateStatus.UNVERIFIED,
                          f"the independent check rejected the grid: {report['failure']}", options, **common)
    if bound >= 1:
        return GridResult(Approach.A, name, CertificateStatus.NO_USEFUL_BOUND,
                          f"the grid's bound is 1 on {chain.partition.cells} cells", options, bound=bound, **common)
    return GridResult(Approach.A, name, CertificateStatus.VERIFIED,
                      f"{chain.partition.cells} cells, {chain.entries} transition entries"
                      + ("" if chain.rows is not None else " (factored only)") + ", validated",
                      options, bound=bound, **common)
