"""The interval Markov chain of a rectilinear partition (SPEC 2.5): :class:`Partition`, :func:`abstraction`.

The domain box of ``z`` is cut along every coordinate at sorted edges (always including the
domain's ends, the unsafe boxes' faces and the initial boxes' faces, so a cell lies inside an
unsafe box or meets it only on its boundary, a null set for a noise with a density).  States:
the cells ``0..M-1``, then ``FAIL`` (absorbing, value 1) and ``STOP`` (absorbing, value 0: an
exit in assumed mode).

For a cell ``C`` the mean ``m(z, w, wh)`` over ``C x W x W`` is enclosed per coordinate by the
natural interval extension, outward rounded (exact for affine maps).  The coordinates of ``z+``
are independent given ``z`` (:mod:`netbarrier.certificates.grid.model`), so
``P(z+ in C') = prod_d P(z+_d in C'_d)`` and the bounds multiply.  Targets further than
:data:`WINDOW_SIGMAS` standard deviations from the mean range are not stored: their mass (its
upper bound, a Gaussian tail, about ``1e-17``) is added to ``FAIL``'s upper bound (moving mass
to the worst state only raises the value).  The exit mass ``P(z+ outside the domain)`` is
``[1 - prod_d hi_d, 1 - prod_d lo_d]`` over the in-domain probabilities; it goes to ``FAIL``
(strict) or ``STOP`` (assumed).

With two coordinates or more the abstraction also keeps the factored transitions (SPEC 2.5.1,
:mod:`.factored`): the same per-coordinate window bounds, the window's outside mass and the exit
along each coordinate, as marginal interval sets; where the joint rows would not fit, those alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...math.intervals import enclose_rational, interval_power, round_down, round_up
from ...math.intervals import CompiledIntervalPolynomial
from ...math.enclosure import enclose
from ...math.expression import Expression
from . import kernel
from .factored import Marginals, marginals
from .probability import slab_probability_bounds, sqrt_bounds, window_probability_bounds
from .reach import target_cells
from .value import IntervalRows

__all__ = ["WINDOW_SIGMAS", "MAX_ENTRIES", "MAX_MARGINAL_BYTES", "Partition", "Abstraction", "abstraction",
           "uniform_partition", "enclose_over_cells", "entry_estimate", "marginal_bytes"]

WINDOW_SIGMAS = 8.5
"""Targets within this many standard deviations of a cell's mean range are stored (``Q(8.5) < 1e-17``)."""

MAX_ENTRIES = 30_000_000
"""Largest number of stored transition entries (about 0.7 GB with the index arrays)."""


@dataclass(frozen=True, eq=False)
class Partition:
    """A rectilinear partition of the domain box: sorted cut points per coordinate (``edges[d]``)."""

    edges: tuple

    @property
    def shape(self) -> tuple:
        """The number of slabs per coordinate."""
        return tuple(e.size - 1 for e in self.edges)

    @property
    def cells(self) -> int:
        """The number of cells ``M``."""
        return int(np.prod(self.shape))

    def bounds(self):
        """``(lo, hi)``, each of shape ``(M, dim)``: the cells' boxes in C order."""
        index = np.indices(self.shape).reshape(len(self.shape), -1)
        lo = np.stack([e[i] for e, i in zip(self.edges, index)], axis=1)
        hi = np.stack([e[i + 1] for e, i in zip(self.edges, index)], axis=1)
        return lo, hi

    def split(self, coordinate: int, slabs) -> "Partition":
        """The partition with the given slabs of ``coordinate`` halved."""
        e = self.edges[coordinate]
        mids = 0.5 * (e[np.asarray(slabs, int)] + e[np.asarray(slabs, int) + 1])
        edges = list(self.edges)
        edges[coordinate] = np.unique(np.concatenate([e, mids]))
        return Partition(tuple(edges))


def _required_cuts(model) -> list:
    """Per coordinate, the points every partition cuts at (domain, unsafe and initial faces inside the domain)."""
    cuts = []
    for d in range(model.dimension):
        pts = [model.lower[d], model.upper[d]]
        j = d % model.n
        if d < model.n:
            for lo, hi in tuple(model.unsafe) + tuple(model.target):
                pts += [lo[j], hi[j]]
            pts += [model.initial_state[0][j], model.initial_state[1][j]]
        else:
            pts += [model.initial_estimate[0][j], model.initial_estimate[1][j]]
        pts = np.array(pts, float)
        cuts.append(np.unique(pts[(pts >= model.lower[d]) & (pts <= model.upper[d])]))
    return cuts


def uniform_partition(model, slabs_per_coordinate) -> Partition:
    """About ``slabs_per_coordinate[d]`` equal slabs per coordinate of the domain of ``model``, plus the
    required cuts (domain, unsafe and initial faces)."""
    edges = []
    for d, cuts in enumerate(_required_cuts(model)):
        grid = np.linspace(model.lower[d], model.upper[d], int(slabs_per_coordinate[d]) + 1)
        edges.append(np.unique(np.concatenate([grid, cuts])))
    return Partition(tuple(edges))


def enclose_over_cells(polys, cells_lo, cells_hi, w_lo, w_hi):
    """Outward-rounded enclosures ``(lo, hi)`` (shape ``(M, len(polys))``) of the rational ``polys`` (or
    expressions, :func:`netbarrier.math.enclosure.enclose`) over
    ``coordinates + w + wh`` on every cell ``[cells_lo, cells_hi]`` (shape ``(M, dim)``) times
    ``W x W``, ``W = [w_lo, w_hi]``; an overflow (or a domain left) gives ``(-inf, inf)``."""
    M = cells_lo.shape[0]
    box_lo = np.concatenate([cells_lo, np.broadcast_to(np.concatenate([w_lo, w_lo]), (M, 2 * w_lo.size))], axis=1)
    box_hi = np.concatenate([cells_hi, np.broadcast_to(np.concatenate([w_hi, w_hi]), (M, 2 * w_hi.size))], axis=1)
    cache = {}

    def powers(j, e):
        if (j, e) not in cache:
            cache[(j, e)] = interval_power(box_lo[:, j], box_hi[:, j], e)
        return cache[(j, e)]

    out_lo, out_hi = np.zeros((M, len(polys))), np.zeros((M, len(polys)))
    with np.errstate(over="ignore", invalid="ignore"):
        for k, q in enumerate(polys):
            if isinstance(q, Expression):  # SPEC 2.5.3: arb functions, outward (nan outside a domain)
                lo, hi = enclose(q, box_lo, box_hi)
            else:
                lo, hi = CompiledIntervalPolynomial(q)(powers, (M,))
            bad = ~(np.isfinite(lo) & np.isfinite(hi))
            out_lo[:, k], out_hi[:, k] = np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)
    return out_lo, out_hi


@dataclass(frozen=True, eq=False)
class Abstraction:
    """The interval Markov chain of one partition.

    Attributes
    ----------
    partition : Partition
    rows : IntervalRows or None
        One row per safe cell (``row_states``), over ``M + 2`` targets; None in a factored-only abstraction
        (``marginals`` alone).
    row_states : ndarray
        The cell of each row.
    unsafe : ndarray of bool
        Cells inside an unsafe box (absorbing failures).
    input_violation : ndarray of bool
        Safe cells where the input may leave ``U`` (failures before ``T`` when inputs are certified).
    initial : ndarray of bool
        Cells that meet ``I0``.
    mean_lo, mean_hi : ndarray
        The mean enclosures of the safe cells, shape ``(rows, dim)``.
    marginals : Marginals or None
        The factored transitions of the same rows (SPEC 2.5.1, :mod:`.factored`), or None.
    target : ndarray of bool
        Cells inside a box of the reach-avoid target ``G`` (none for safety).
    """

    partition: Partition
    rows: IntervalRows
    row_states: np.ndarray
    unsafe: np.ndarray
    input_violation: np.ndarray
    initial: np.ndarray
    mean_lo: np.ndarray
    mean_hi: np.ndarray
    marginals: Marginals | None = None
    target: np.ndarray | None = None

    def __post_init__(self):
        if self.target is None:
            object.__setattr__(self, "target", np.zeros(self.partition.cells, bool))

    @property
    def entries(self) -> int:
        """The stored transition entries: the joint rows' (the marginals' intervals when there are none)."""
        return self.rows.entries if self.rows is not None else self.marginals.entries

    @property
    def fail(self) -> int:
        """The index of ``FAIL``."""
        return self.partition.cells

    @property
    def stop(self) -> int:
        """The index of ``STOP``."""
        return self.partition.cells + 1

    def terminal_values(self) -> np.ndarray:
        """``V_T``: 1 on the unsafe cells and ``FAIL``, 0 elsewhere."""
        values = np.zeros(self.partition.cells + 2)
        values[:self.partition.cells][self.unsafe] = 1.0
        values[self.fail] = 1.0
        return values


def _flags(model, lo, hi, check_inputs: bool):
    n = model.n
    unsafe = np.zeros(lo.shape[0], bool)
    for ulo, uhi in model.unsafe:
        unsafe |= np.all((lo[:, :n] >= ulo) & (hi[:, :n] <= uhi), axis=1)
    xlo, xhi = model.initial_state
    initial = np.all((hi[:, :n] >= xlo) & (lo[:, :n] <= xhi), axis=1)
    if not model.fully_observed:
        elo, ehi = model.initial_estimate
        initial &= np.all((hi[:, n:] >= elo) & (lo[:, n:] <= ehi), axis=1)
        if model.initial_error is not None:
            dlo, dhi = model.initial_error
            initial &= np.all((round_up(hi[:, n:] - lo[:, :n]) >= dlo) & (round_down(lo[:, n:] - hi[:, :n]) <= dhi),
                              axis=1)
    violation = np.zeros(lo.shape[0], bool)
    if check_inputs and model.law:
        ulo, uhi = enclose_over_cells(model.law, lo, hi, model.w_lower, model.w_upper)
        violation = np.any((ulo < model.input_lower) | (uhi > model.input_upper), axis=1)
    return unsafe, initial, violation


def _half_window(noise, sigmas: float) -> tuple[float, float]:
    if noise.gaussian:
        sd_hi = sqrt_bounds(noise.variance)[1]
        return -sigmas * sd_hi, sigmas * sd_hi
    return enclose_rational(noise.lower)[0], enclose_rational(noise.upper)[1]


def _windows(edges, mean_lo, mean_hi, noise, sigmas: float = WINDOW_SIGMAS):
    """First slab and length of each cell's window along one coordinate (``sigmas`` standard deviations
    beyond the mean range, or the uniform support)."""
    below, above = _half_window(noise, sigmas)
    n = edges.size - 1
    first = np.clip(np.searchsorted(edges, mean_lo + below, side="right") - 1, 0, n - 1)
    last = np.clip(np.searchsorted(edges, mean_hi + above, side="left"), 1, n)
    return first, np.maximum(last - first, 1)


def entry_estimate(model, partition: Partition, mean_lo, mean_hi, sigmas: float = WINDOW_SIGMAS) -> int:
    """The number of stored entries the abstraction of ``partition`` would have (for the budget), for the
    grid ``model``, the cells' mean enclosures ``[mean_lo, mean_hi]`` (shape ``(M, dim)``) and windows of
    ``sigmas`` standard deviations."""
    total = np.ones(mean_lo.shape[0])
    for d in range(model.dimension):
        _, length = _windows(partition.edges[d], mean_lo[:, d], mean_hi[:, d], model.noise[d], sigmas)
        total *= length  # per cell: the entries it stores (its padded chunk is the longest product)
    return int(total.sum())


def _coordinate_rows(edges, mean_lo, mean_hi, noise, domain_lo, domain_hi, sigmas):
    """Per cell, the window's slab indices and their bounds, the window's outside mass and the in-domain bounds."""
    first, length = _windows(edges, mean_lo, mean_hi, noise, sigmas)
    L = int(length.max())
    slab = first[:, None] + np.arange(L)[None, :]
    valid = (slab < first[:, None] + length[:, None]) & (slab < edges.size - 1)
    slab = np.minimum(slab, edges.size - 2)
    window = edges[np.minimum(first[:, None] + np.arange(L + 1)[None, :], edges.size - 1)]
    p_lo, p_hi = window_probability_bounds(noise, window, mean_lo[:, None], mean_hi[:, None])
    stop = np.minimum(first + length, edges.size - 1)
    left = slab_probability_bounds(noise, domain_lo, edges[first], mean_lo, mean_hi)[1]
    right = slab_probability_bounds(noise, edges[stop], domain_hi, mean_lo, mean_hi)[1]
    outside = np.where(first > 0, left, 0.0) + np.where(stop < edges.size - 1, right, 0.0)
    inside = slab_probability_bounds(noise, domain_lo, domain_hi, mean_lo, mean_hi)
    return slab, valid, p_lo, p_hi, round_up(outside), inside


CHUNK_ROWS = 20_000
"""Rows built at once (the per-coordinate products of a chunk stay a few hundred MB at most)."""


def _rows_of(model, partition: Partition, mean_lo, mean_hi, strict: bool, sigmas: float,
             compiled: bool = kernel.AVAILABLE):
    """``(counts, columns, lower, width)`` of the rows whose cells have the mean enclosures ``[mean_lo, mean_hi]``
    (``compiled``: the joint products by :func:`.kernel.joint_rows`, else by numpy; the same numbers)."""
    R = mean_lo.shape[0]
    per_coordinate = []
    outside, in_lo, in_hi = np.zeros(R), np.ones(R), np.ones(R)
    for d in range(model.dimension):
        slab, valid, p_lo, p_hi, out_d, (i_lo, i_hi) = _coordinate_rows(
            partition.edges[d], mean_lo[:, d], mean_hi[:, d], model.noise[d], model.lower[d], model.upper[d], sigmas)
        per_coordinate.append((slab, valid, p_lo, p_hi))
        outside = round_up(outside + out_d)
        in_lo, in_hi = round_down(in_lo * i_lo), round_up(in_hi * i_hi)
    exit_lo, exit_hi = np.maximum(round_down(1.0 - in_hi), 0.0), np.minimum(round_up(1.0 - in_lo), 1.0)
    fail, stop = partition.cells, partition.cells + 1
    fail_lo = exit_lo if strict else np.zeros(R)
    fail_hi = np.minimum(1.0, round_up((exit_hi if strict else 0.0) + outside))
    extra_cols = np.stack([np.full(R, fail)] + ([] if strict else [np.full(R, stop)]), axis=1)
    extra_lo = np.stack([fail_lo] + ([] if strict else [exit_lo]), axis=1)
    extra_hi = np.stack([fail_hi] + ([] if strict else [exit_hi]), axis=1)
    if compiled:
        return kernel.joint_rows(partition.shape, *zip(*per_coordinate), extra_cols, extra_lo, extra_hi)
    cols, keep = np.zeros((R, 1), np.int64), np.ones((R, 1), bool)
    e_lo, e_hi = np.ones((R, 1)), np.ones((R, 1))
    for d, (slab, valid, p_lo, p_hi) in enumerate(per_coordinate):
        cols = (cols[:, :, None] * partition.shape[d] + slab[:, None, :]).reshape(R, -1)
        keep = (keep[:, :, None] & valid[:, None, :]).reshape(R, -1)
        e_lo = round_down(e_lo[:, :, None] * p_lo[:, None, :]).reshape(R, -1)
        e_hi = round_up(e_hi[:, :, None] * p_hi[:, None, :]).reshape(R, -1)
    e_lo, e_hi = np.maximum(e_lo, 0.0), np.minimum(e_hi, 1.0)
    keep &= e_hi > 0
    counts = keep.sum(axis=1) + extra_cols.shape[1]
    all_cols = np.concatenate([np.where(keep, cols, -1), extra_cols], axis=1)
    all_lo = np.concatenate([e_lo, extra_lo], axis=1)
    all_hi = np.concatenate([e_hi, extra_hi], axis=1)
    mask = all_cols >= 0
    return counts, all_cols[mask], all_lo[mask], np.maximum(round_up(all_hi[mask] - all_lo[mask]), 0.0)


MARGINAL_CHUNK_ROWS = 200_000
"""Rows whose marginals are computed at once (bounds the temporaries of the slab probabilities)."""


def _marginals_of(model, partition: Partition, mean_lo, mean_hi, strict: bool, sigmas: float):
    """The factored transitions (:func:`.factored.marginals`) of the rows with the mean enclosures given."""
    pieces = [[_coordinate_rows(partition.edges[d], mean_lo[k:k + MARGINAL_CHUNK_ROWS, d],
                                mean_hi[k:k + MARGINAL_CHUNK_ROWS, d], model.noise[d], model.lower[d],
                                model.upper[d], sigmas) for d in range(model.dimension)]
              for k in range(0, mean_lo.shape[0], MARGINAL_CHUNK_ROWS)]
    return marginals(partition.shape, pieces, strict)


MAX_MARGINAL_BYTES = 1_500_000_000
"""Largest size of the factored transitions of a factored-only abstraction (SPEC 2.5.1)."""


def marginal_bytes(model, partition: Partition, mean_lo, mean_hi, sigmas: float = WINDOW_SIGMAS) -> int:
    """About the bytes the marginals of ``partition`` store (padded to the longest window), for the budget: the
    grid ``model``, the cells' mean enclosures ``[mean_lo, mean_hi]`` and windows of ``sigmas`` standard
    deviations."""
    longest = max(int(_windows(partition.edges[d], mean_lo[:, d], mean_hi[:, d], model.noise[d], sigmas)[1].max())
                  for d in range(model.dimension)) if mean_lo.shape[0] else 1
    return mean_lo.shape[0] * model.dimension * (16 * longest + 40)


def abstraction(model, partition: Partition, strict: bool, check_inputs: bool = False,
                window_sigmas: float = WINDOW_SIGMAS, with_marginals: bool = True, joint: bool | None = None
                ) -> Abstraction:
    """The interval Markov chain of ``model`` (a :class:`~netbarrier.certificates.grid.model.GridModel`)
    on ``partition``; ``strict`` sends exits to ``FAIL`` (else ``STOP``); ``check_inputs`` marks the cells
    whose input may leave ``U``; targets within ``window_sigmas`` standard deviations of a cell's mean
    range are stored (the rest of the mass goes to ``FAIL``); ``with_marginals`` also stores the factored
    transitions (:mod:`.factored`, SPEC 2.5.1) when there are two coordinates or more; ``joint`` whether to
    store the joint rows (default: while they fit :data:`MAX_ENTRIES`, else, with two coordinates or more,
    the marginals alone: ``rows`` None).  Raises ``MemoryError`` beyond :data:`MAX_ENTRIES` joint entries
    (or :data:`MAX_MARGINAL_BYTES` of marginals)."""
    lo, hi = partition.bounds()
    unsafe, initial, violation = _flags(model, lo, hi, check_inputs)
    row_states = np.flatnonzero(~unsafe)
    mean_lo, mean_hi = enclose_over_cells(model.mean, lo[row_states], hi[row_states], model.w_lower, model.w_upper)
    if not (np.all(np.isfinite(mean_lo)) and np.all(np.isfinite(mean_hi))):
        raise ArithmeticError("the mean map overflows (or, for an expression, leaves a function's domain) on some "
                              "cell")
    fits = entry_estimate(model, partition, mean_lo, mean_hi, window_sigmas) <= MAX_ENTRIES
    if joint is None:
        joint = fits or model.dimension == 1 or not with_marginals
    if joint and not fits:
        raise MemoryError(f"the abstraction would store more than {MAX_ENTRIES} transition entries")
    if not joint:
        if model.dimension == 1 or not with_marginals:
            raise ValueError("an abstraction without joint rows needs the marginals (two coordinates or more)")
        if marginal_bytes(model, partition, mean_lo, mean_hi, window_sigmas) > MAX_MARGINAL_BYTES:
            raise MemoryError(f"the marginals would take more than {MAX_MARGINAL_BYTES / 1e9:g} GB")
        return Abstraction(partition, None, row_states, unsafe, violation & ~unsafe, initial, mean_lo, mean_hi,
                           _marginals_of(model, partition, mean_lo, mean_hi, strict, window_sigmas),
                           target_cells(model, lo, hi) & ~unsafe)
    parts = [_rows_of(model, partition, mean_lo[k:k + CHUNK_ROWS], mean_hi[k:k + CHUNK_ROWS], strict, window_sigmas)
             for k in range(0, row_states.size, CHUNK_ROWS)]
    counts = np.concatenate([c for c, *_ in parts]) if parts else np.zeros(0, np.int64)
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    rows = IntervalRows(indptr, *(np.concatenate([p[i] for p in parts]) if parts else np.zeros(0)
                                  for i in (1, 2, 3)), partition.cells + 2)
    factored = (_marginals_of(model, partition, mean_lo, mean_hi, strict, window_sigmas)
                if with_marginals and model.dimension > 1 else None)  # in 1-D the joint rows are the marginals
    return Abstraction(partition, rows, row_states, unsafe, violation & ~unsafe, initial, mean_lo, mean_hi,
                       factored, target_cells(model, lo, hi) & ~unsafe)
