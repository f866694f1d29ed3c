"""The radius search and the single-subsystem tube certificate (SPEC 2.4): :func:`certify_tube`.

The truncation radius (common, per kind or per component) is chosen by bisection as the largest
one whose tube passes and validates.
"""

from __future__ import annotations

import time

import numpy as np

from ...errors import ModelError
from ...math.sets import Box
from ...models.systems import Controller, Estimator, Subsystem
from .compute import check_tube_arguments, compute_tube
from .interval import MAX_CELLS
from .loop import closed_loop
from .results import TubeResult
from .truncation import MAX_RADIUS, tail_bound
from .validate import validate_tube

__all__ = ["certify_tube", "bisect_largest_passing", "gaussian_names", "search_radii"]


def bisect_largest_passing(passes, tol=1e-3, top=MAX_RADIUS) -> tuple[float | None, list]:
    """Largest ``t`` in ``[0, top]`` with ``passes(t)`` (monotone; None if ``t = 0`` fails), to within ``tol``.

    Returns ``(t, history)``: the answer and every ``(t, passed)`` evaluated, in order.
    """
    history = []

    def ok(t):
        value = bool(passes(t))
        history.append((float(t), value))
        return value

    if not ok(0.0):
        return None, history
    if ok(top):
        return top, history
    lo, hi = 0.0, top
    for guess in (8.0, 4.0, 2.0, 1.0):  # a first bracket near the interesting range saves steps
        if guess >= hi:
            continue
        if ok(guess):
            lo = guess
            break
        hi = guess
    while hi - lo > tol:
        mid = (lo + hi) / 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, history


def gaussian_names(components) -> list:
    """The names of the Gaussian noise ``components`` (the ones a radius truncates), in order."""
    return [c.name for c in components if c.gaussian]


def _directions(components, radii: str, grid: int):
    """Per-component weight vectors (max weight 1) whose rays ``t * d`` the search bisects."""
    names = gaussian_names(components)
    if radii == "common" or len(names) <= 1:
        return [dict.fromkeys(names, 1.0)]
    if radii == "split":
        groups = [[c.name for c in components if c.gaussian and c.kind == k] for k in ("process", "measurement")]
        groups = [g for g in groups if g]
    else:  # "components"
        groups = [[n] for n in names]
    if len(groups) == 1:
        return [dict.fromkeys(names, 1.0)]
    from itertools import product

    out = []
    steps = np.linspace(0.0, 1.0, grid)
    for w in product(steps, repeat=len(groups)):
        if max(w) < 1.0 or min(w) <= 0.0:  # rays through the faces of the unit cube, weights > 0
            continue
        out.append({n: float(wi) for g, wi in zip(groups, w) for n in g})
    return out


def search_radii(passes, components, T, radii="common", grid=7):
    """Minimise the tail bound over rays ``radius = t * d``: bisect ``t`` per direction ``d``.

    ``passes(radius)`` says whether the tube passes at ``{component name: r}``; the directions are
    one per ``radii`` mode (``"common"``, ``"split"``, ``"components"``, ``grid`` points per ray
    coordinate) over the noise ``components``, and the tail bound is the one over ``T`` steps.
    Returns ``(best radius or None, history)``.
    """
    history = []
    best = None
    for d in _directions(components, radii, grid):
        t, hist = bisect_largest_passing(lambda t: passes({n: min(MAX_RADIUS, t * w) for n, w in d.items()}),
                                         top=MAX_RADIUS / max(d.values()))
        history.extend((dict((n, t_ * w) for n, w in d.items()), ok) for t_, ok in hist)
        if t is None:
            continue
        rad = {n: min(MAX_RADIUS, t * w) for n, w in d.items()}
        value = tail_bound(components, rad, T)
        if best is None or value < best[0]:
            best = (value, rad)
    return (None if best is None else best[1]), history


def certify_tube(sub: Subsystem, est: Estimator, ctrl: Controller | None, horizon: int, *,
                 internal_box: Box | None = None, radius=None, radii: str = "common", domain: str = "strict",
                 input_bounds: bool = False, method: str = "auto", max_cells: int = MAX_CELLS,
                 truncation: str = "box", samples: int = 400, rng=0) -> TubeResult:
    """A validated tube certificate of one subsystem; the radius by bisection unless given.

    The largest common radius ``r`` (standard deviations) whose tube passes minimises the
    bound, since the tube grows with ``r``:

    .. math::  \\delta = T \\sum_j \\operatorname{erfc}(r / \\sqrt 2),\\qquad
               r = \\max\\{r : R_k(r) \\cap X_b = \\emptyset,\\ R_k(r) \\subseteq X \\times X,\\ k \\le T\\}

    Parameters
    ----------
    sub, est, ctrl
        The subsystem, its estimator and controller (``ctrl`` None only without inputs).
    horizon : int
        ``T``.
    internal_box : Box, optional
        ``W'`` for ``w`` and ``wh`` (default ``W``).
    radius : float, pair or dict, optional
        A fixed radius (default None: searched).
    radii : {"common", "split", "components"}
        How the radius is searched (below).
    domain, input_bounds, method, max_cells, truncation
        As for :func:`compute_tube`.
    samples : int
        Random starts of the sampling validation (:func:`validate_tube`, default 400).
    rng : int or Generator
        Seed of the sampling validation (default 0).

    ``radius=None`` searches it (``radii``:
    ``"common"``, ``"split"`` = one radius for process and one for measurement noise, or
    ``"components"`` = one per component; the last two bisect along rays and keep the best).  The
    internal inputs are assumed to stay in ``internal_box`` (default ``W``); in a network use
    :func:`certify_network_tubes`, which discharges that assumption.
    """
    T = check_tube_arguments(horizon, domain, max_cells)
    if radii not in ("common", "split", "components"):
        raise ModelError(f"radii must be 'common', 'split' or 'components', got {radii!r}")
    if truncation in ("functional", "levels", "nonlinear") and radii != "common":
        raise ModelError("the functional truncation has one radius c; use radii='common'")
    cl = closed_loop(sub, est, ctrl)
    start = time.perf_counter()
    history = []

    def run(r):
        return compute_tube(sub, est, ctrl, T, r, internal_box, domain, input_bounds, method, max_cells, cl,
                            truncation)

    if radius is None:
        if not any(c.gaussian for c in cl.components):
            radius = 0.0
        elif truncation == "nonlinear":  # the cap of the per-step levels with the smallest tail
            from .nonlinear import best_cap

            best, history = best_cap(run)
            radius = 0.0 if best is None else best
        elif truncation in ("functional", "levels"):
            best, history = bisect_largest_passing(lambda c: run(c).passed)
            radius = 0.0 if best is None else best
        else:
            best, history = search_radii(lambda r: run(r).passed, cl.components, T, radii)
            radius = 0.0 if best is None else best
    res = run(radius)
    search = time.perf_counter() - start
    if res.passed:
        res = validate_tube(res, samples, rng)
    object.__setattr__(res, "timings", {**res.timings, "search": search})
    if history:
        object.__setattr__(res, "validation", {**res.validation, "search": history})
    return res
