"""Sets described by polynomial inequalities: boxes and basic semialgebraic sets.

========================  =============================================
set                       polynomial description ``{z : g_k(z) >= 0}``
========================  =============================================
``Box(lo, hi)``           ``g_k = (z_k - lo_k)(hi_k - z_k)``, one per coordinate
``SemialgebraicSet``      the given ``g_k``
``intersection(A, B)``    the inequalities of both
========================  =============================================

A box keeps its bounds so that SOS programs can rescale it to ``[-1, 1]^n``
and samplers can draw from it.  This module imports no solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import SOSProgramError
from .polynomial import Polynomial, check_variables


@dataclass(frozen=True, eq=False)
class Box:
    """Axis-aligned box ``{z : lower <= z <= upper}`` over named variables.

    Parameters
    ----------
    variables : tuple of str
        Coordinates constrained by the box.
    lower, upper : array_like of float
        Finite bounds with ``lower <= upper`` componentwise.
    """

    variables: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        variables = check_variables(self.variables)
        lower = np.atleast_1d(np.asarray(self.lower, dtype=float))
        upper = np.atleast_1d(np.asarray(self.upper, dtype=float))
        if lower.shape != (len(variables),) or upper.shape != (len(variables),):
            raise SOSProgramError(
                f"box over {list(variables)} needs {len(variables)} lower and upper bounds, "
                f"got {lower.shape[0]} and {upper.shape[0]}"
            )
        if not (np.all(np.isfinite(lower)) and np.all(np.isfinite(upper))):
            raise SOSProgramError("box bounds must be finite numbers")
        bad = [v for v, lo, hi in zip(variables, lower, upper) if lo > hi]
        if bad:
            raise SOSProgramError(f"box is empty: lower bound exceeds upper bound for {bad}")
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "variables", variables)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)

    @property
    def center(self) -> np.ndarray:
        """The midpoint ``(lower + upper) / 2``."""
        return (self.lower + self.upper) / 2

    @property
    def half_width(self) -> np.ndarray:
        """Half the side lengths, ``(upper - lower) / 2``."""
        return (self.upper - self.lower) / 2

    def inequalities(self, space=None) -> tuple[Polynomial, ...]:
        """``(z_k - lo_k)(hi_k - z_k) >= 0`` for each coordinate, over ``space``."""
        space = self.variables if space is None else check_variables(space)
        out = []
        for name, lo, hi in zip(self.variables, self.lower, self.upper):
            exps = np.zeros((3, len(space)), dtype=np.int64)
            exps[1:, space.index(name)] = (1, 2)
            coefs = np.array([-lo * hi, lo + hi, -1.0])  # (z - lo)(hi - z) = -lo hi + (lo + hi) z - z^2
            out.append(Polynomial._merged(space, exps, coefs))
        return tuple(out)

    def contains(self, points) -> np.ndarray:
        """Whether each of ``points`` (an ``(m, n)`` array, or one point) lies in the closed box; a boolean array of ``m``."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        return np.all((pts >= self.lower) & (pts <= self.upper), axis=1)

    def sample(self, count: int, rng) -> np.ndarray:
        """``count`` points drawn uniformly from the box (an ``(count, n)`` array), with the Generator or seed ``rng``."""
        rng = np.random.default_rng(rng)
        return self.lower + (self.upper - self.lower) * rng.random((count, len(self.variables)))

    @staticmethod
    def product(variables, boxes) -> "Box":
        """The product of ``boxes`` (in order) over ``variables``, which names their coordinates in turn.

        Parameters
        ----------
        variables : sequence of str
            One name per coordinate of the product (the boxes' own names are not used).
        boxes : sequence of Box
        """
        lower = np.concatenate([b.lower for b in boxes])
        upper = np.concatenate([b.upper for b in boxes])
        return Box(tuple(variables), lower, upper)

    def renamed(self, variables) -> "Box":
        """The same bounds over other ``variables`` (one name per coordinate)."""
        return Box(tuple(variables), self.lower, self.upper)

    def corners(self, limit: int = 256) -> np.ndarray:
        """Vertices of the box (at most ``limit``, the first ones in binary order)."""
        n = len(self.variables)
        count = min(2**n, limit)
        bits = (np.arange(count)[:, None] >> np.arange(n)) & 1
        return np.where(bits == 1, self.upper, self.lower)


@dataclass(frozen=True, eq=False)
class SemialgebraicSet:
    """``{z : g_k(z) >= 0 for all k}`` with optional box bounds for sampling.

    Parameters
    ----------
    variables : tuple of str
        The space the inequalities live in.
    inequalities : sequence of Polynomial
        The ``g_k``, each over ``variables``.
    boxes : sequence of Box, optional
        Boxes whose intersection with the inequalities is the set (their
        constraints are part of the set).  They enable rescaling and sampling.
    """

    variables: tuple[str, ...]
    inequalities: tuple[Polynomial, ...] = ()
    boxes: tuple[Box, ...] = field(default=())

    def __post_init__(self):
        variables = check_variables(self.variables)
        ineqs = tuple(self.inequalities)
        for g in ineqs:
            if not isinstance(g, Polynomial):
                raise SOSProgramError(f"set inequalities must be Polynomial objects, got {type(g).__name__}")
            if g.variables != variables:
                raise SOSProgramError(
                    f"set inequality over {list(g.variables)} does not match the set's variables {list(variables)}"
                )
        boxes = tuple(self.boxes)
        for b in boxes:
            stray = [v for v in b.variables if v not in variables]
            if stray:
                raise SOSProgramError(f"box variables {stray} are not variables of the set {list(variables)}")
        object.__setattr__(self, "variables", variables)
        object.__setattr__(self, "inequalities", ineqs)
        object.__setattr__(self, "boxes", boxes)

    def all_inequalities(self) -> tuple[Polynomial, ...]:
        """Every ``g_k`` of the set over its variables: the given inequalities and those of its boxes."""
        out = list(self.inequalities)
        for b in self.boxes:
            out.extend(b.inequalities(self.variables))
        return tuple(out)

    def bounding_box(self) -> Box | None:
        """The box spanned by the boxes' bounds when they cover every variable."""
        lower = np.full(len(self.variables), -np.inf)
        upper = np.full(len(self.variables), np.inf)
        for b in self.boxes:
            for name, lo, hi in zip(b.variables, b.lower, b.upper):
                j = self.variables.index(name)
                lower[j], upper[j] = max(lower[j], lo), min(upper[j], hi)
        if np.all(np.isfinite(lower)) and np.all(np.isfinite(upper)) and np.all(lower <= upper):
            return Box(self.variables, lower, upper)
        return None

    def contains(self, points) -> np.ndarray:
        """Whether each of ``points`` (an ``(m, n)`` array over the set's variables, or one point) satisfies every ``g_k >= 0``."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        inside = np.ones(pts.shape[0], dtype=bool)
        for g in self.all_inequalities():
            inside &= g.evaluate(pts) >= 0
        return inside


def as_semialgebraic(domain, space) -> SemialgebraicSet:
    """View ``domain``, a Box or SemialgebraicSet, as a SemialgebraicSet over ``space`` (a superset of its variables)."""
    space = check_variables(space)
    if isinstance(domain, Box):
        return SemialgebraicSet(space, (), (domain,))
    if isinstance(domain, SemialgebraicSet):
        if domain.variables == space:
            return domain
        return SemialgebraicSet(space, tuple(g.embed(space) for g in domain.inequalities), domain.boxes)
    raise SOSProgramError(f"expected a Box or SemialgebraicSet, got {type(domain).__name__}")


def intersection(*domains: Box | SemialgebraicSet, space: Sequence[str] | None = None) -> SemialgebraicSet:
    """Intersection of ``domains``, boxes and semialgebraic sets (product sets when disjoint in variables).

    The result lives over ``space`` (default: the union of their variables, in order of appearance)."""
    if not domains:
        raise SOSProgramError("intersection needs at least one set")
    if space is None:
        names: list[str] = []
        for d in domains:
            names.extend(v for v in d.variables if v not in names)
        space = tuple(names)
    parts = [as_semialgebraic(d, space) for d in domains]
    return SemialgebraicSet(
        tuple(space),
        tuple(g for p in parts for g in p.inequalities),
        tuple(b for p in parts for b in p.boxes),
    )


def inflate(box: Box, epsilon: float, within: Box | None = None) -> Box:
    """``X_b^eps = {z : exists x in box, ||z - x||_inf <= eps}`` (optionally intersected with ``within``).

    For a box this is the box grown by ``epsilon`` (ε, finite and ``>= 0``) on every side (SPEC section 2.1).
    """
    if not np.isfinite(epsilon) or epsilon < 0:
        raise SOSProgramError(f"inflation radius must be a finite number >= 0, got {epsilon!r}")
    lower, upper = box.lower - epsilon, box.upper + epsilon
    if within is not None:
        lower, upper = np.maximum(lower, within.lower), np.minimum(upper, within.upper)
    return Box(box.variables, lower, upper)


def boxes_intersect(a: Box, b: Box) -> bool:
    """Whether the closed boxes ``a`` and ``b`` (over the same variables) share a point."""
    return bool(np.all(a.lower <= b.upper) and np.all(b.lower <= a.upper))


def box_contains(outer: Box, inner: Box) -> bool:
    """Whether the box ``outer`` contains the box ``inner`` (both over the same variables, closed)."""
    return bool(np.all(outer.lower <= inner.lower) and np.all(inner.upper <= outer.upper))


@dataclass(frozen=True, eq=False)
class BoxUnion:
    """A finite union of boxes over the same variables (an unsafe set, typically)."""

    boxes: tuple[Box, ...]

    def __post_init__(self):
        boxes = tuple(self.boxes)
        if not boxes:
            raise SOSProgramError("a union of boxes needs at least one box")
        for b in boxes[1:]:
            if b.variables != boxes[0].variables:
                raise SOSProgramError("all boxes of a union must be over the same variables")
        object.__setattr__(self, "boxes", boxes)

    @property
    def variables(self) -> tuple[str, ...]:
        """The variables of the boxes (all share them)."""
        return self.boxes[0].variables

    def contains(self, points) -> np.ndarray:
        """Whether each of ``points`` (an ``(m, n)`` array, or one point) lies in some box of the union."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        inside = np.zeros(pts.shape[0], dtype=bool)
        for b in self.boxes:
            inside |= b.contains(pts)
        return inside

    def inflate(self, epsilon: float, within: Box | None = None) -> "BoxUnion":
        """Every box grown by ``epsilon`` on every side (:func:`inflate`), each clipped to ``within`` when given."""
        return BoxUnion(tuple(inflate(b, epsilon, within) for b in self.boxes))

    def intersects(self, box: Box) -> bool:
        """Whether some box of the union meets the closed ``box``."""
        return any(boxes_intersect(b, box) for b in self.boxes)


@dataclass(frozen=True, eq=False)
class InitialPairs:
    """The initial condition of the pair ``(x(0), xh(0))`` (SPEC section 1).

    .. math::  I_0 = \\{(x, \\hat x) : x \\in X_a,\\ \\hat x \\in \\hat X_a,\\ \\hat x - x \\in E_0\\}

    One object, used by condition A2, by the SPSF's ``phi0`` (and B2, on the projection of
    ``I0`` on ``xh``) and by the Monte Carlo, which draws from it.

    Parameters
    ----------
    state : Box
        ``X_a``, over the state names.
    estimate : Box
        ``X̂_a``, over the same names (default in the model: ``X_a``).
    error : Box or None
        ``E0``, the box of ``xh - x``, over the same names; None: unbounded (the paper's
        setting, the estimate starts anywhere in ``X̂_a`` independently of the state).
    """

    state: Box
    estimate: Box
    error: Box | None = None

    def __post_init__(self):
        for label, box in (("estimate", self.estimate), ("error", self.error)):
            if box is not None and box.variables != self.state.variables:
                raise SOSProgramError(f"initial {label} box is over {list(box.variables)}, expected the states "
                                      f"{list(self.state.variables)}")
        lo, hi = self._error_bounds()
        empty = [v for v, a, b in zip(self.state.variables, lo, hi) if a > b]
        if empty:
            raise SOSProgramError(f"the initial set of pairs is empty: no estimate in the initial-estimate box "
                                  f"lies within the initial-error box of a state in X_a (components {empty})")

    def _error_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = self.estimate.lower - self.state.upper, self.estimate.upper - self.state.lower
        if self.error is not None:
            lo, hi = np.maximum(lo, self.error.lower), np.minimum(hi, self.error.upper)
        return lo, hi

    def error_box(self) -> Box:
        """The exact range of ``xh - x`` over ``I0`` (a box, one interval per component)."""
        lo, hi = self._error_bounds()
        return Box(self.state.variables, lo, hi)

    def estimate_box(self) -> Box:
        """The projection of ``I0`` on ``xh``: ``X̂_a`` intersected with ``X_a + E0``."""
        lo, hi = self.estimate.lower, self.estimate.upper
        if self.error is not None:
            lo, hi = np.maximum(lo, self.state.lower + self.error.lower), \
                np.minimum(hi, self.state.upper + self.error.upper)
        return Box(self.state.variables, lo, hi)

    def state_box(self) -> Box:
        """The projection of ``I0`` on ``x``: ``X_a`` intersected with ``X̂_a - E0``."""
        lo, hi = self.state.lower, self.state.upper
        if self.error is not None:
            lo, hi = np.maximum(lo, self.estimate.lower - self.error.upper), \
                np.minimum(hi, self.estimate.upper - self.error.lower)
        return Box(self.state.variables, lo, hi)

    def as_set(self, state_names, estimate_names, space) -> SemialgebraicSet:
        """``I0`` over ``space``: two boxes and one quadratic ``(d - lo)(hi - d) >= 0`` per component of
        ``d = xh - x`` when ``E0`` is given.

        ``state_names`` name ``x`` and ``estimate_names`` name ``xh`` (both within ``space``).
        """
        space = check_variables(space)
        boxes = (Box(tuple(state_names), self.state.lower, self.state.upper),
                 Box(tuple(estimate_names), self.estimate.lower, self.estimate.upper))
        ineqs = []
        if self.error is not None:
            for x, xh, lo, hi in zip(state_names, estimate_names, self.error.lower, self.error.upper):
                d = Polynomial.variable(xh, space) - Polynomial.variable(x, space)
                ineqs.append((d - float(lo)) * (float(hi) - d))
        return SemialgebraicSet(space, tuple(ineqs), boxes)

    def sample(self, shape, rng) -> tuple[list, list]:
        """Coordinate arrays ``(x, xh)`` of shape ``shape`` in ``I0``: ``x`` uniform on the projection
        of ``I0`` on ``x``, then ``xh`` uniform on the section of ``I0`` at that ``x``.

        ``rng`` is a numpy Generator.
        """
        xs, xhs = self.state_box(), self.estimate
        elo, ehi = self._raw_error()
        x_out, xh_out = [], []
        for j in range(len(self.state.variables)):
            x = xs.lower[j] + (xs.upper[j] - xs.lower[j]) * rng.random(shape)
            lo = np.maximum(xhs.lower[j], x + elo[j])
            hi = np.minimum(xhs.upper[j], x + ehi[j])
            x_out.append(x)
            xh_out.append(lo + (hi - lo) * rng.random(shape))
        return x_out, xh_out

    def _raw_error(self) -> tuple[np.ndarray, np.ndarray]:
        n = len(self.state.variables)
        if self.error is None:
            return np.full(n, -np.inf), np.full(n, np.inf)
        return self.error.lower, self.error.upper

    def vertices(self, limit: int = 256) -> np.ndarray:
        """Vertices ``[x, xh]`` of ``I0`` (a product of one polygon per component), at most ``limit``."""
        from itertools import product

        elo, ehi = self._raw_error()
        per_component = []
        for j in range(len(self.state.variables)):
            xl, xu = self.state.lower[j], self.state.upper[j]
            hl, hu = self.estimate.lower[j], self.estimate.upper[j]
            points = set()
            lines_x, lines_h = (xl, xu), (hl, hu)
            for x, h in product(lines_x, lines_h):
                points.add((x, h))
            for x, e in product(lines_x, (elo[j], ehi[j])):
                if np.isfinite(e):
                    points.add((x, x + e))
            for h, e in product(lines_h, (elo[j], ehi[j])):
                if np.isfinite(e):
                    points.add((h - e, h))
            tol = 1e-12 * (1 + abs(xu) + abs(hu))
            feasible = sorted(p for p in points if xl - tol <= p[0] <= xu + tol and hl - tol <= p[1] <= hu + tol
                              and elo[j] - tol <= p[1] - p[0] <= ehi[j] + tol)
            per_component.append(feasible)
        out = []
        for combo in product(*per_component):
            out.append([c[0] for c in combo] + [c[1] for c in combo])
            if len(out) >= limit:
                break
        return np.array(out, dtype=float)
