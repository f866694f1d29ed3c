"""Per-row, per-step levels in the local tube (SPEC 2.4, functional truncation; issue 21 item 2).

The local tube of one subsystem with its internal inputs in the box ``W'``: every row
``omega z_k + ...`` is its mean part (over ``I0``, ``W'`` and the bounded noises) plus the Gaussian
noise part ``N_k ~ N(0, s_k^2)`` of the subsystem's own noise.  Each counted row, step and side gets
its own largest admissible level (:mod:`~netbarrier.certificates.tube.levels`); the rows that feed
the neighbours (``h1`` of the state and of the estimate, and every row that is the same random
variable) are capped by the one common level ``c_W``, which sets the ranges the neighbours' ``W'``
must contain.  Levels are used up to ``MAX_LEVEL``.

**Soundness** (the induction of SPEC 2.4).  Let ``E`` be the event that every counted one-sided
event of every instance stays below its level, ``|N| <= c s`` on each side.  On ``E``, if every
instance's internal inputs lay in its ``W'`` up to step ``k - 1``, every row of every instance at
step ``k`` lies in its mean range widened by ``c s``: inside its limits (no failure) and, for the
fed rows, inside the range the neighbours' ``W'`` contains, so the inputs at step ``k`` lie in
``W'`` too; step 0 holds on ``I0``.  Hence no failure on ``E`` and
``P(failure) <= P(not E) <= sum_i P(∪ events of i)`` (per instance: Hunter-Worsley along time).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ...math.intervals import round_down, round_up
from .affine import affine_rows, affine_system
from .levels import event_levels, row_levels, row_limits, union_bound
from .moments import AffineGaussian, float_moments
from .orthant import MAX_LEVEL
from .results import TubeBounds

__all__ = ["local_model", "local_level_bounds"]


def local_model(cl, setup) -> AffineGaussian:
    """The :class:`~netbarrier.certificates.tube.moments.AffineGaussian` of the affine closed loop ``cl``
    with the disturbance box and ``I0`` polygons of ``setup`` (Gaussian columns as noise, the rest boxed)."""
    A, B, c = affine_system(cl)
    rows = affine_rows(cl)
    nz, d = 2 * cl.n, cl.n_disturbances
    gauss = tuple(2 * cl.p + j for j, comp in enumerate(cl.components) if comp.gaussian)
    scales = tuple(comp.scale for comp in cl.components if comp.gaussian)
    box = tuple((Fraction(float(a)), Fraction(float(b))) for a, b in zip(setup.Vlo, setup.Vhi))
    obj = lambda v, shape: np.array(v, dtype=object).reshape(shape)  # noqa: E731
    polys = tuple(((j, cl.n + j), tuple(tuple(v) for v in verts)) for j, verts in enumerate(setup.polygons))
    return AffineGaussian(obj(A, (nz, nz)), obj(B, (nz, d)), obj(c, (nz,)), obj([r[2] for r in rows], (len(rows), nz)),
                          obj([r[3] for r in rows], (len(rows), d)), obj([r[4] for r in rows], (len(rows),)), polys,
                          box, gauss, scales)


def _keys(cl, rows):
    n = cl.n
    return [tuple(a + b for a, b in zip(r[2][:n], r[2][n:])) if cl.exact_estimate else tuple(r[2]) for r in rows]


def local_level_bounds(cl, setup, T, domain, input_bounds, c_feed, hunter_worsley=True) -> TubeBounds:
    """The local tube's bounds with per-row levels (see the module): a ``TubeBounds`` whose ``levels``
    attribute holds ``(row levels (T+1, q), event levels, event rows, moments, union bound, tail sum)``.

    ``cl`` is the affine closed loop, ``setup`` its ``TubeSetup`` (``W'`` in the disturbance box),
    ``T`` the horizon, ``domain`` / ``input_bounds`` the conditions and ``c_feed`` the common level of
    the rows that feed the neighbours; ``hunter_worsley`` False bounds the union by the sum.
    """
    model = local_model(cl, setup)
    rows = affine_rows(cl)
    mom = float_moments(model, T)
    groups, index = [r[0] for r in rows], [r[1] for r in rows]
    L, U, strict = row_limits(cl.subsystem, groups, index, mom.mean_lo, mom.mean_hi, mom.var_hi, domain,
                              input_bounds)
    c_lo, c_hi, s = row_levels(mom.mean_lo, mom.mean_hi, mom.var_hi, L, U, strict)
    keys = _keys(cl, rows)
    fed = {k for k, g in zip(keys, groups) if g in ("y", "yh")}
    cap = np.array([min(MAX_LEVEL, float(c_feed)) if k in fed else MAX_LEVEL for k in keys])
    c_lo, c_hi = np.minimum(c_lo, cap[None, :]), np.minimum(c_hi, cap[None, :])
    levels, cols = event_levels(c_lo, c_hi, keys)  # one level per random variable and side
    key_col = {k: j for j, k in enumerate(dict.fromkeys(keys))}
    e = len(key_col)
    row_lo = np.stack([levels[:, e + key_col[k]] for k in keys], axis=1)
    row_hi = np.stack([levels[:, key_col[k]] for k in keys], axis=1)
    spread_lo = np.where(s > 0, round_up(np.maximum(row_lo, 0.0) * s), 0.0)
    spread_hi = np.where(s > 0, round_up(np.maximum(row_hi, 0.0) * s), 0.0)
    lo_all = np.where(row_lo < 0, -np.inf, round_down(mom.mean_lo - spread_lo))
    hi_all = np.where(row_hi < 0, np.inf, round_up(mom.mean_hi + spread_hi))
    counted = _counted_columns(groups, keys, domain, input_bounds, fed, e)
    ev = levels[:, counted]
    ev = np.where(np.isfinite(ev) & (mom.var_hi[:, [cols[j] for j in counted]] > 0), ev, np.inf)
    plain, union = (0.0, 0.0) if not counted else union_bound(ev, [cols[j] for j in counted], mom, hunter_worsley)
    lo, hi = {}, {}
    for g in ("x", "xh", "y", "yh", "u"):
        idx = [r for r, gr in enumerate(groups) if gr == g]
        lo[g], hi[g] = lo_all[:, idx], hi_all[:, idx]
    raw = TubeBounds(lo, hi, "affine (per-row levels, exact support functions, outward-rounded floats)")
    raw.events = int(np.isfinite(ev).sum())
    raw.levels = (np.where(row_lo < row_hi, row_lo, row_hi), (row_lo, row_hi), ev, [cols[j] for j in counted], mom,
                  union if hunter_worsley else plain, plain)
    return raw


def _counted_columns(groups, keys, domain, input_bounds, fed, e):
    """The event columns (upper sides ``0..e-1``, lower ``e..2e-1``) of the random variables the bound counts:
    those of a row with limits (x; xh in strict mode; u with ``input_bounds``) or feeding a neighbour."""
    from ...enums import DomainMode

    limited = {"x"} | ({"xh"} if domain == DomainMode.STRICT else set()) | ({"u"} if input_bounds else set())
    wanted = {k for k, g in zip(keys, groups) if g in limited} | fed
    order = list(dict.fromkeys(keys))
    cols = [j for j, k in enumerate(order) if k in wanted]
    return cols + [e + j for j in cols]
