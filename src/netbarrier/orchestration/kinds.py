"""The certificate kinds behind one protocol (issue 28): what each kind is asked by the pipeline.

Every kind answers the same questions, so :func:`netbarrier.orchestration.pipeline.certify_approach` is one
loop over the kinds a model asks for (:data:`KINDS`), with no branch per kind:

==============  ========  ================================================  ====================================
kind            scope     search (validated before it is handed out)        a cache entry is re-validated by
==============  ========  ================================================  ====================================
barrier         local     SOS barrier ``B(x, x̂)`` / ``B(x̂)``, kappa~ ladder  its decision vector, re-checked
time-varying    local     SOS barriers ``B_0..B_T``                          its decision vector, re-checked
grid            local     interval Markov chain, refined (approach A)        its partition, rebuilt and checked
tube            network   local / nonlinear / network / joint tubes           not cached: recomputed each run
==============  ========  ================================================  ====================================

A kind (:class:`Kind`) says whether it applies to a problem (:meth:`Kind.obstacle`: the reason when it does
not), estimates its cost from its own sizes (:meth:`Kind.cost`: seconds and bytes, from Gram orders, cells
and entries, the horizon), and searches.  Local kinds run as jobs of one executor (serial, process pool or
Dask) through the content-keyed cache (:mod:`netbarrier.orchestration.jobs`: ``search``, ``revalidate`` and
``to_json`` per kind, registered here); their results are frozen records with a ``CertificateStatus`` and,
when verified, a bound.  A failed search is a status, never an exception.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

from ..enums import Approach, CertificateKind, CertificateStatus
from .jobs import LocalOutcome, LocalProblem, register_jobs

__all__ = ["Cost", "Kind", "KINDS", "LOCAL", "NETWORK", "GridJobs", "local_searches", "grid_result_to_json",
           "grid_result_from_json", "revalidate_cached_grid", "solve_grid_problem"]

LOCAL, NETWORK = "local", "network"

NANOSECONDS_PER_ENTRY_STEP = 30.0  # the grid's robust value iteration, per stored entry and step (compiled kernel: 8-29 measured)
BUILD_NANOSECONDS_PER_ENTRY = 400.0  # the grid's abstraction, per stored entry (interval CDFs, outward rounded; 60-260 measured)
BYTES_PER_ENTRY = 32  # lower bound, width, column index and a share of the row structure
GRID_REFINEMENTS = 3  # partitions a grid search typically tries
SECONDS_PER_GRAM_CUBE = 2e-7  # an interior-point solve per cube of the Gram order (ACC degree 4: order 28, ~0.3 s)
SOLVES_PER_RUNG = 2  # the margin-first solve and, often, one interior re-solve


@dataclass(frozen=True)
class Cost:
    """What a kind is expected to cost on one problem, from its own sizes (not a promise).

    Attributes
    ----------
    seconds : float
        Estimated wall time on one core.
    bytes : float
        Estimated peak memory of the largest object it builds.
    """

    seconds: float
    bytes: float


@dataclass(frozen=True)
class Kind:
    """One certificate kind: its member, its scope (``"local"``: one search per distinct subsystem, composed by
    the union bound; ``"network"``: one search for the whole network), the approaches it bounds, and its
    two questions as functions of a local problem: ``applies(problem) -> reason or None`` and
    ``estimate(problem) -> Cost`` (None for a network kind, which answers them in its own search)."""

    kind: CertificateKind
    scope: str
    approaches: tuple = (Approach.A, Approach.B)
    applies: Callable | None = None
    estimate: Callable | None = None

    def obstacle(self, problem) -> str | None:
        """Why the kind does not apply to ``problem`` (a :class:`~netbarrier.orchestration.jobs.LocalProblem`),
        or None when it does."""
        if problem.approach not in self.approaches:
            return f"the {self.kind.value} kind bounds approach {', '.join(self.approaches)} only"
        if problem.options.reach is not None and self.kind != CertificateKind.GRID:
            return f"the {self.kind.value} kind bounds safety only, not a reach-avoid target (SPEC 2.7: the grid does)"
        return None if self.applies is None else self.applies(problem)

    def cost(self, problem) -> Cost:
        """The estimated :class:`Cost` of searching ``problem``."""
        return self.estimate(problem)


def _polynomial_obstacle(problem) -> str | None:
    """The SOS kinds need polynomial maps (SPEC 2.5.3): the reason when ``problem`` has another one."""
    from ..models.systems import nonpolynomial_map

    where = nonpolynomial_map(problem.subsystem, problem.estimator, problem.controller)
    return None if where is None else f"the SOS kinds need polynomial maps; {where} is not a polynomial"


def _grid_obstacle(problem) -> str | None:
    from ..certificates.grid.certify import grid_obstacle

    return grid_obstacle(problem.subsystem, problem.estimator, problem.controller)


def _grid_cost(problem) -> Cost:
    """The grid's cost from the entries of its first partition and of its entry budget (SPEC 2.5)."""
    from ..certificates.grid.certify import grid_entries

    first, most = grid_entries(problem.subsystem, problem.estimator, problem.controller, problem.options)
    per_entry = BUILD_NANOSECONDS_PER_ENTRY + problem.options.horizon * NANOSECONDS_PER_ENTRY_STEP
    return Cost(GRID_REFINEMENTS * first * per_entry * 1e-9, most * BYTES_PER_ENTRY)


def _barrier_cost(problem) -> Cost:
    """The barrier's cost from its Gram blocks (an interior-point solve grows as the cube of their order)."""
    from ..certificates.barrier import estimate_program_size

    if _polynomial_obstacle(problem) is not None:  # not searched: nothing to estimate
        return Cost(0.0, 0.0)
    size = estimate_program_size(problem.subsystem, problem.estimator, problem.controller, problem.approach,
                                 problem.options)
    rungs = len(problem.decays) if problem.decays else 1
    return Cost(rungs * SOLVES_PER_RUNG * size.blocks * SECONDS_PER_GRAM_CUBE * size.gram_order ** 3,
                size.memory_bytes)


KINDS = {
    CertificateKind.TUBE: Kind(CertificateKind.TUBE, NETWORK),
    CertificateKind.BARRIER: Kind(CertificateKind.BARRIER, LOCAL, applies=_polynomial_obstacle, estimate=_barrier_cost),
    CertificateKind.TIME_VARYING: Kind(CertificateKind.TIME_VARYING, LOCAL, applies=_polynomial_obstacle,
                                       estimate=_barrier_cost),
    CertificateKind.GRID: Kind(CertificateKind.GRID, LOCAL, (Approach.A,), _grid_obstacle, _grid_cost),
}
"""Every kind, by member, in the order they are tried (SPEC 2.6): the network tube first, which may make the
others moot (``certificate.target_failure``), then the local kinds, which run as jobs of one executor; a
subsystem no local kind verifies reports the first one's reason."""


def local_searches(model, approach) -> int:
    """How many local kinds ``model`` searches per distinct subsystem for ``approach`` (what a progress bar
    counts; at least 1: a run without a local kind still reports each subsystem)."""
    return max(1, sum(1 for k, kind in KINDS.items() if k in model.certificate.kinds and kind.scope == LOCAL
                      and approach in kind.approaches))


# ------------------------------------------------------------------ the grid's jobs
def solve_grid_problem(problem: LocalProblem) -> LocalOutcome:
    """The grid certificate (SPEC 2.5) of ``problem`` (approach A), refined within the options' budgets."""
    from ..certificates.grid import certify_grid

    opts = problem.options
    result = certify_grid(problem.subsystem, problem.estimator, problem.controller, opts, opts.grid_max_cells,
                          opts.grid_time_budget_s)
    return LocalOutcome(result, None)


def grid_result_to_json(r) -> dict:
    """The claim the grid result ``r`` leaves in the cache: its status, reason, bound and the partition that gave it."""
    from dataclasses import asdict

    return {"kind": CertificateKind.GRID.value, "subsystem": r.subsystem, "status": r.status.value,
            "reason": r.reason, "options": asdict(r.options), "bound": r.bound, "cells": r.cells,
            "entries": r.entries, "edges": [list(e) for e in r.edges], "sigmas": r.sigmas,
            "build_s": r.build_s, "solve_s": r.solve_s, "verify_s": r.verify_s}


def grid_result_from_json(d: dict):
    """The :class:`~netbarrier.certificates.grid.GridResult` claim ``d`` that :func:`grid_result_to_json` wrote
    (nothing is re-validated here; ValueError, KeyError or TypeError for a malformed entry)."""
    from ..certificates.grid import GridResult
    from ..options import CertificationOptions

    if d.get("kind") != CertificateKind.GRID.value:
        raise ValueError(f"the entry is of kind {d.get('kind')!r}, not grid")
    edges = tuple(tuple(float(v) for v in e) for e in d["edges"])
    bound = d["bound"]
    if bound is not None and (isinstance(bound, bool) or not isinstance(bound, (int, float))):
        raise ValueError(f"its bound is {bound!r}")
    return GridResult(Approach.A, str(d["subsystem"]), CertificateStatus(d["status"]), str(d["reason"]),
                      CertificationOptions(**d["options"]), bound=None if bound is None else float(bound),
                      cells=int(d["cells"]), entries=int(d["entries"]), edges=edges,
                      sigmas=None if d["sigmas"] is None else float(d["sigmas"]), build_s=float(d["build_s"]),
                      solve_s=float(d["solve_s"]), verify_s=float(d["verify_s"]))


def revalidate_cached_grid(problem: LocalProblem, stored: dict):
    """Re-validate a stored grid entry of ``problem``: ``(outcome, "")`` or ``(None, why not)``.

    The options must be the problem's; a verified claim's partition is rebuilt from the model, its value
    iterated and independently checked (:func:`~netbarrier.certificates.grid.certify.recheck_grid`), and its
    bound must not be above the claim.  A claim that is not verified is kept as not verified (no number),
    except a solver failure (solved again).
    """
    from ..certificates.grid.certify import recheck_grid

    start = time.perf_counter()
    try:
        claim = grid_result_from_json(stored["result"])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        return None, f"unreadable entry ({type(exc).__name__}: {exc})"
    if claim.subsystem != problem.subsystem.name:
        return None, "the entry is for another subsystem"
    if claim.options != problem.options:
        return None, "its options are not the problem's"
    if claim.status is CertificateStatus.SOLVER_FAILURE:
        return None, "a stored solver failure is solved again"
    if not claim.verified:
        return LocalOutcome(replace(claim, edges=(), sigmas=None), None, cached=True), ""
    if claim.bound is None or claim.sigmas is None or not claim.edges:
        return None, "a verified entry without its bound or partition"
    try:
        checked = recheck_grid(problem.subsystem, problem.estimator, problem.controller, problem.options, claim.edges,
                               claim.sigmas, claim.bound)
    except (MemoryError, ArithmeticError, ValueError) as exc:
        return None, f"its partition cannot be rebuilt ({type(exc).__name__}: {exc})"
    if not checked.verified:
        return None, f"re-validation failed: {checked.reason}"
    return LocalOutcome(replace(checked, verify_s=time.perf_counter() - start), None, cached=True), ""


class GridJobs:
    """The grid kind's jobs for the executor and the cache (see :class:`~netbarrier.orchestration.jobs.BarrierJobs`)."""

    search = staticmethod(solve_grid_problem)
    revalidate = staticmethod(revalidate_cached_grid)
    to_json = staticmethod(grid_result_to_json)


register_jobs(CertificateKind.GRID, GridJobs())
