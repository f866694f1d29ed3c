"""The nonlinear tube (SPEC 2.4, issue 21 item 6): a linearisation with a rigorous polynomial remainder.

For a polynomial closed loop whose Gaussian noise enters additively, ``z+ = F0(z, d) + G xi``
(``z = (x, xh)``, or ``x`` when fully observed; ``d = (w, wh, bounded noise)`` in its box ``D``),
fix at every step ``k`` a reference ``zbar_k`` (the centre of the current tube box) and the float
matrix ``A_k ≈ dF0/dz (zbar_k, dbar)``.  Split ``z_k = m_k + n_k`` pathwise with

.. math::  n_{k+1} = A_k n_k + G \\xi_k,\\ n_0 = 0, \\qquad
           m_{k+1} = A_k m_k + q_k,\\quad q_k = F0(z_k, d_k) - A_k z_k ,

so ``n_k`` is exactly Gaussian, ``N(0, P_k)`` with ``P_{k+1} = A_k P_k A_k^T + G D G^T``, and
``q_k`` lies in ``Q_k``, the enclosure of ``F0(zbar + Δ, dbar + Δd) - A_k (zbar + Δ)`` over the tube
box ``Z_k - zbar`` (× ``D - dbar``): the polynomial is expanded exactly around the reference
(rational coefficients; its linear part in ``Δ`` vanishes up to the rounding of ``A_k``) and
evaluated by outward-rounded interval arithmetic, so only the remainder of degree >= 2 is wrapped.
The mean ``m_k`` is kept as a zonotope (centre, generators; ``I0``'s box and every ``Q_t``), in
outward-rounded interval arithmetic.  On the event

.. math::  E = \\{ |n_{k,i}| \\le t_k \\bar s_{k,i}\\ \\ \\forall k \\in 1..T,\\ \\forall i \\},
           \\qquad \\bar s_{k,i} \\ge \\sqrt{(P_k)_{ii}}

every ``z_k`` lies in ``Z_k = hull(m_k) ± t_k s_k`` (induction over ``k``), so a tube that meets the
conditions at every step gives ``P(failure) <= P(E^c) <= sum_k m_k erfc(t_k / sqrt 2)``
(``m_k``: the coordinates with ``s > 0``): the theorem of SPEC 2.4 with a wider mean range.  The
level ``t_k`` of each step is the largest at most the cap ``c`` (the searched radius) whose box
passes that step's conditions.

It stops with a failure (a result, not an exception) when the mean range alone fails a condition,
when the remainder's width exceeds the tube box (the linearisation no longer describes the loop),
or when an enclosure overflows.  A noise that enters non-additively or has no tail formula raises
:class:`~netbarrier.errors.ModelError` (the kind does not apply).

A non-polynomial model (SPEC 2.5.3: ``sin``, ``min``, ...) is not taken here: the closed loop is composed as
exact polynomials, so :func:`~netbarrier.certificates.tube.network.best_network_tube` says in one line that
the tube kinds do not apply.  (Not done yet: a remainder enclosed by
:func:`netbarrier.math.enclosure.enclose` over the tube's sub-boxes would extend this tube to such loops.)
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ...errors import ModelError
from ...math.intervals import (RationalPolynomial, enclose_rationals, interval_add, interval_matmul,
    interval_power, round_down, round_up)
from .conditions import condition_margins, describe_failure
from ...math.intervals import CompiledIntervalPolynomial
from .closed_loop import ClosedLoop
from .results import TubeBounds, TubeSetup
from .closed_loop import gaussian_tail

__all__ = ["NonlinearLoop", "NonlinearRecord", "nonlinear_loop", "nonlinear_tube", "enclose_over_box",
           "centred", "nonlinear_tail", "pieces_for", "best_cap"]

_TAIL_PAD = 1.0 + 1e-12


@dataclass(frozen=True, eq=False)
class NonlinearLoop:
    """The closed loop split as ``z+ = F0(z, d) + G xi`` over the variables ``(z, d)``.

    Attributes
    ----------
    cl : ClosedLoop
        The exact closed loop it comes from.
    nz, nd : int
        Dimensions of ``z`` (``2n``, or ``n`` when fully observed) and of ``d = (w, wh, bounded noise)``.
    next : tuple of RationalPolynomial
        ``F0``, one per coordinate of ``z``, over ``nz + nd`` variables.
    rows : dict
        ``"y"``, ``"yh"``, ``"u"``: ``h1(x)``, ``h1(xh)``, ``l(xh, wh)`` over the same variables.
    G : list of list of Fraction
        ``nz x g`` exact noise matrix of the Gaussian components.
    variances : tuple of Fraction
        ``D_j``-bounds ``scale_j^2`` of the Gaussian components (rounded-up standard deviations squared).
    d_columns : tuple of int
        The columns of the tube's disturbance box ``v = (w, wh, components)`` that form ``d``.
    """

    cl: ClosedLoop
    nz: int
    nd: int
    next: tuple
    rows: dict
    G: list
    variances: tuple
    d_columns: tuple


@dataclass(frozen=True, eq=False)
class NonlinearRecord:
    """What one nonlinear tube computed, per step (what :mod:`.validate` re-derives).

    Attributes
    ----------
    refs : ndarray, shape (T, nz)
        The reference ``zbar_k`` of each step ``k < T``.
    dref : ndarray, shape (nd,)
        The reference ``dbar`` (centre of ``D``).
    A : ndarray, shape (T, nz, nz)
        The float matrices ``A_k``.
    Zlo, Zhi : ndarray, shape (T+1, nz)
        The tube boxes ``Z_k``.
    Qlo, Qhi : ndarray, shape (T, nz)
        The enclosures ``Q_k`` of ``q_k``.
    s : ndarray, shape (T+1, nz)
        Upper bounds of the standard deviations of ``n_k``.
    levels : ndarray, shape (T+1,)
        The level ``t_k`` of each step (0 at step 0).
    cap : float
        The cap ``c`` of the levels.
    tail : float
        ``sum_k m_k erfc(t_k / sqrt 2)``, padded.
    remainder_width : float
        The largest width of the nonlinear part of ``Q_k`` relative to its box.
    """

    refs: np.ndarray
    dref: np.ndarray
    A: np.ndarray
    Zlo: np.ndarray
    Zhi: np.ndarray
    Qlo: np.ndarray
    Qhi: np.ndarray
    s: np.ndarray
    levels: np.ndarray
    cap: float
    tail: float
    remainder_width: float


def nonlinear_loop(cl: ClosedLoop) -> NonlinearLoop:
    """The split ``z+ = F0(z, d) + G xi`` of the closed loop ``cl``.

    Raises :class:`~netbarrier.errors.ModelError`
    when a Gaussian component enters other than additively with a constant coefficient.

    .. math::  F(z, d, \\xi) = F_0(z, d) + G \\xi
    """
    n, p = cl.n, cl.p
    exact = cl.exact_estimate
    nz = n if exact else 2 * n
    base = 2 * n + 2 * p
    gauss = [j for j, c in enumerate(cl.components) if c.gaussian]
    bounded = [j for j, c in enumerate(cl.components) if not c.gaussian]
    nd = 2 * p + len(bounded)
    nv = nz + nd
    var = [RationalPolynomial.var(nv, i) for i in range(nv)]
    zero = RationalPolynomial(nv)
    subs = [var[i] for i in range(n)] + [var[i] if exact else var[n + i] for i in range(n)]
    subs += [var[nz + j] for j in range(2 * p)]
    for j in range(len(cl.components)):
        subs.append(zero if j in gauss else var[nz + 2 * p + bounded.index(j)])
    maps = cl.true_next if exact else cl.true_next + cl.est_next
    G = []
    for i, q in enumerate(maps):
        row = [Fraction(0)] * len(gauss)
        for k, c in q.terms.items():
            noisy = [g for g in gauss if k[base + g]]
            if noisy and sum(k) != 1:
                raise ModelError(f"the nonlinear tube needs additive Gaussian noise; in {cl.subsystem.name!r} the "
                                 f"noise {cl.components[noisy[0]].name!r} multiplies the state or enters nonlinearly")
            if noisy:
                row[gauss.index(noisy[0])] = c
        G.append(row)
    rows = {"y": tuple(q.compose(subs) for q in cl.outputs), "yh": tuple(q.compose(subs) for q in cl.est_outputs),
            "u": tuple(q.compose(subs) for q in cl.law)}
    variances = tuple(Fraction(cl.components[g].scale) ** 2 for g in gauss)
    cols = tuple(list(range(2 * p)) + [2 * p + j for j in bounded])
    return NonlinearLoop(cl, nz, nd, tuple(q.compose(subs) for q in maps), rows, G, variances, cols)


def centred(q: RationalPolynomial, ref) -> RationalPolynomial:
    """``q(ref + Δ)`` as an exact polynomial in ``Δ`` (``ref`` floats or rationals, one per variable).

    .. math::  q_c(\\Delta) = q(\\bar v + \\Delta)
    """
    nv = q.nv
    subs = [RationalPolynomial.var(nv, i) + RationalPolynomial.const(nv, Fraction(float(r)) if not
                                                                     isinstance(r, Fraction) else r)
            for i, r in enumerate(ref)]
    return q.compose(subs)


def enclose_over_box(polys, lo, hi, split: int = 0, pieces: int = 1):
    """Outward-rounded enclosures ``(lo, hi)`` (arrays, one per polynomial) of ``polys`` over the box ``[lo, hi]``.

    ``polys`` are :class:`~netbarrier.math.intervals.RationalPolynomial` over ``len(lo)`` variables;
    the first ``split`` coordinates are cut into ``pieces`` equal pieces each (the natural interval
    extension on every sub-box, then the hull: the overestimation shrinks with the pieces).

    .. math::  [\\underline q, \\overline q] \\supseteq \\{q(v) : lo \\le v \\le hi\\}
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    cells_lo, cells_hi = _subdivide(lo, hi, split, pieces)
    cache = {}

    def powers(j, e):
        if (j, e) not in cache:
            cache[(j, e)] = interval_power(cells_lo[:, j], cells_hi[:, j], e)
        return cache[(j, e)]

    out_lo, out_hi = np.zeros(len(polys)), np.zeros(len(polys))
    with np.errstate(over="ignore", invalid="ignore"):
        for i, q in enumerate(polys):
            a, b = CompiledIntervalPolynomial(q)(powers, (cells_lo.shape[0],))
            out_lo[i], out_hi[i] = np.min(a), np.max(b)
    bad = ~(np.isfinite(out_lo) & np.isfinite(out_hi))
    out_lo[bad], out_hi[bad] = -np.inf, np.inf
    return out_lo, out_hi


def _subdivide(lo, hi, split, pieces):
    """The sub-boxes ``(cells_lo, cells_hi)`` of ``[lo, hi]`` with its first ``split`` coordinates cut in ``pieces``
    (cut points rounded to floats; neighbouring pieces share them, so the sub-boxes cover the box)."""
    if split == 0 or pieces <= 1:
        return lo[None, :], hi[None, :]
    grids = []
    for j in range(split):
        cuts = lo[j] + (hi[j] - lo[j]) * np.arange(pieces + 1) / pieces
        cuts[0], cuts[-1] = lo[j], hi[j]
        grids.append(cuts)
    idx = np.array(np.meshgrid(*[np.arange(pieces)] * split, indexing="ij")).reshape(split, -1).T
    cells_lo = np.tile(lo, (idx.shape[0], 1))
    cells_hi = np.tile(hi, (idx.shape[0], 1))
    for j in range(split):
        cells_lo[:, j] = grids[j][idx[:, j]]
        cells_hi[:, j] = grids[j][idx[:, j] + 1]
    return cells_lo, cells_hi


def pieces_for(nz: int, budget: int = 256) -> int:
    """Pieces per state coordinate of the remainder's subdivision: the most with ``pieces^nz <= budget``."""
    return max(1, int(np.floor(budget ** (1.0 / max(nz, 1)) + 1e-9)))


def nonlinear_tail(levels, s) -> float:
    """``sum_{k>=1} m_k erfc(t_k / sqrt 2)`` (padded, clipped to 1): ``levels`` ``t_k`` and the std bounds ``s``
    (shape (T+1, nz)); ``m_k`` counts the coordinates with ``s_{k,i} > 0``.

    .. math::  \\delta = \\sum_{k=1}^T m_k \\operatorname{erfc}(t_k/\\sqrt 2)
    """
    total = 0.0
    for k in range(1, len(levels)):
        m = int(np.count_nonzero(s[k] > 0))
        if m:
            total += m * gaussian_tail(levels[k])
    return min(1.0, total * _TAIL_PAD)


def _rows_at(nl: NonlinearLoop, Zlo, Zhi, Dlo, Dhi, with_u=True, with_y=True):
    """Per group the enclosure of x, xh, y, yh, u over ``Z x D`` (centred form at the box centre)."""
    n = nl.cl.n
    box_lo, box_hi = np.concatenate([Zlo, Dlo]), np.concatenate([Zhi, Dhi])
    mid = (box_lo + box_hi) / 2
    dlo, dhi = round_down(box_lo - mid), round_up(box_hi - mid)
    out = {"x": (Zlo[:n], Zhi[:n]),
           "xh": (Zlo[:n], Zhi[:n]) if nl.nz == n else (Zlo[n:], Zhi[n:])}
    for g in ("y", "yh", "u"):
        if (g == "u" and not with_u) or (g != "u" and not with_y):
            out[g] = (np.zeros(len(nl.rows[g])), np.zeros(len(nl.rows[g])))
            continue
        polys = [centred(q, mid) for q in nl.rows[g]]
        out[g] = enclose_over_box(polys, dlo, dhi, nl.nz, pieces_for(nl.nz, 64)) if polys else \
            (np.zeros(0), np.zeros(0))
    return out


def _passes(sub, rows, domain, input_bounds):
    lo = {g: np.stack([v[0], v[0]]) for g, v in rows.items()}
    hi = {g: np.stack([v[1], v[1]]) for g, v in rows.items()}
    _, fail = condition_margins(sub, lo, hi, domain, input_bounds)
    return not bool(fail[0]), lo, hi


def _step_level(nl, sub, mlo, mhi, s, Dlo, Dhi, cap, domain, input_bounds):
    """The largest level ``t <= cap`` whose box ``[mlo - t s, mhi + t s]`` passes the step's conditions (None: not
    even ``t = 0``), on two nested grids of 65 candidates (resolution ``cap / 4096``)."""

    def ok_many(ts):
        ts = np.asarray(ts, float)
        if input_bounds:  # the inputs need the law's enclosure per candidate
            return np.array([_passes(sub, _rows_at(nl, round_down(mlo - t * s), round_up(mhi + t * s), Dlo, Dhi,
                                                   with_y=False), domain, True)[0] for t in ts])
        zlo, zhi = round_down(mlo[None] - ts[:, None] * s[None]), round_up(mhi[None] + ts[:, None] * s[None])
        n = nl.cl.n
        xs = (zlo[:, :n], zhi[:, :n])
        xh = xs if nl.nz == n else (zlo[:, n:], zhi[:, n:])
        lo = {"x": np.stack([xs[0]] * 2, 1), "xh": np.stack([xh[0]] * 2, 1),
              "u": np.zeros((ts.size, 2, len(nl.rows["u"])))}
        hi = {"x": np.stack([xs[1]] * 2, 1), "xh": np.stack([xh[1]] * 2, 1), "u": lo["u"]}
        _, fail = condition_margins(sub, lo, hi, domain, False)
        return ~fail[:, 0]

    if not np.any(s > 0):
        return cap if ok_many([0.0])[0] else None
    if ok_many([cap])[0]:
        return cap
    lo, hi = 0.0, cap
    for _ in range(2):
        grid = np.linspace(lo, hi, 65)
        good = ok_many(grid)
        if not good[0]:
            return None
        i = int(np.flatnonzero(good)[-1]) if good.all() else int(np.argmin(good)) - 1
        lo, hi = float(grid[i]), float(grid[min(i + 1, 64)])
    return lo


def _initial_box(cl: ClosedLoop, setup: TubeSetup, nz):
    """The box hull of ``I0`` in ``z``: per component the hull of its exact polygon's vertices."""
    n = cl.n
    lo, hi = np.zeros(nz), np.zeros(nz)
    for j, poly in enumerate(setup.polygons):
        xs = [a for a, _ in poly]
        lo[j], hi[j] = enclose_rationals([min(xs)])[0][0], enclose_rationals([max(xs)])[1][0]
        if nz > n:
            hs = [b for _, b in poly]
            lo[n + j], hi[n + j] = enclose_rationals([min(hs)])[0][0], enclose_rationals([max(hs)])[1][0]
    return lo, hi


def _slope(nl: NonlinearLoop, zlo, zhi, dref):
    """The least-squares slope of ``F0(., dbar)`` over the box ``[zlo, zhi]`` (3-point Gauss-Legendre per
    coordinate): floats, any matrix is sound; this one keeps the remainder small over the whole box."""
    nz = nl.nz
    nodes = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
    weights = np.array([5.0, 8.0, 5.0]) / 18.0
    grid = np.array(np.meshgrid(*[nodes] * nz, indexing="ij")).reshape(nz, -1).T
    wts = np.prod(np.array(np.meshgrid(*[weights] * nz, indexing="ij")).reshape(nz, -1).T, axis=1)
    mid, half = (zlo + zhi) / 2, (zhi - zlo) / 2
    pts = mid + grid * half
    full = np.concatenate([pts, np.tile(dref, (pts.shape[0], 1))], axis=1)
    vals = np.stack([_float_eval(q, full) for q in nl.next], axis=1)
    design = np.concatenate([np.ones((pts.shape[0], 1)), pts - mid], axis=1) * np.sqrt(wts)[:, None]
    coef, *_ = np.linalg.lstsq(design, vals * np.sqrt(wts)[:, None], rcond=None)
    A = coef[1:].T
    return np.where(np.isfinite(A), A, 0.0)


def _float_eval(q: RationalPolynomial, pts):
    out = np.zeros(pts.shape[0])
    for k, c in q.terms.items():
        term = np.full(pts.shape[0], float(c))
        for j, e in enumerate(k):
            if e:
                term = term * pts[:, j] ** e
        out += term
    return out


def _jacobian_and_q(nl: NonlinearLoop, zref, dref, A):
    """The exact ``F0(ref + Δ) - A (zbar + Δ)`` over ``Δ`` for the float matrix ``A``, and the same with ``d``
    at its reference (its width is the remainder's)."""
    nz, nd = nl.nz, nl.nd
    nv = nz + nd
    ref = list(zref) + list(dref)
    qs, nonlinear = [], []
    for i, q in enumerate(nl.next):
        c = centred(q, ref)
        shift = RationalPolynomial(nv)
        for j in range(nz):
            if A[i, j]:
                shift = shift + (RationalPolynomial.var(nv, j) + RationalPolynomial.const(
                    nv, Fraction(float(zref[j])))) * Fraction(float(A[i, j]))
        full = c - shift
        qs.append(full)
        nonlinear.append(RationalPolynomial(nv, {k: v for k, v in full.terms.items() if sum(k) > 0
                                                 and not any(k[nz:])}))
    return qs, nonlinear


def nonlinear_tube(setup: TubeSetup, T, domain, input_bounds, cap) -> tuple[TubeBounds, str | None, int | None]:
    """The nonlinear tube of ``setup`` over ``T`` steps at the level cap ``cap`` (module doc).

    ``domain`` and ``input_bounds`` are the conditions checked (as for
    :func:`~netbarrier.certificates.tube.conditions.condition_margins`).  Returns ``(bounds, failure
    text, failure step)``; the bounds carry a :class:`NonlinearRecord` (``nonlinear``) and the tail.
    Raises :class:`~netbarrier.errors.ModelError` when the noise does not enter additively.

    .. math::  Z_k = \\mathrm{hull}(m_k) \\pm t_k \\bar s_k,\\quad
               P(\\text{failure}) \\le \\sum_{k=1}^T m_k \\operatorname{erfc}(t_k / \\sqrt 2)
    """
    cl = setup.cl
    sub = cl.subsystem
    nl = nonlinear_loop(cl)
    nz = nl.nz
    Dlo, Dhi = setup.Vlo[list(nl.d_columns)], setup.Vhi[list(nl.d_columns)]
    dref = (Dlo + Dhi) / 2
    ddlo, ddhi = round_down(Dlo - dref), round_up(Dhi - dref)
    GDG = [[sum(nl.G[i][g] * nl.G[j][g] * nl.variances[g] for g in range(len(nl.variances)))
            for j in range(nz)] for i in range(nz)]
    Nlo, Nhi = enclose_rationals(GDG) if nz else (np.zeros((0, 0)), np.zeros((0, 0)))
    z0lo, z0hi = _initial_box(cl, setup, nz)
    cen = (z0lo + z0hi) / 2
    clo, chi = cen.copy(), cen.copy()
    rad0 = round_up(np.maximum(cen - z0lo, z0hi - cen))
    glo, ghi = np.diag(rad0), np.diag(rad0)
    Plo, Phi = np.zeros((nz, nz)), np.zeros((nz, nz))
    rec = {g: [] for g in ("x", "xh", "y", "yh", "u")}
    refs, As, Zlo, Zhi, Qlo, Qhi, S, levels = [], [], [], [], [], [], [], []
    fail_text, fail_step, worst_rem = None, None, 0.0
    for k in range(T + 1):
        spread_lo, spread_hi = _abs_sum(glo, ghi)
        mlo, mhi = round_down(clo - spread_hi), round_up(chi + spread_hi)
        s = np.where(Phi.diagonal() > 0, round_up(np.sqrt(np.maximum(Phi.diagonal(), 0.0))), 0.0)
        t = _step_level(nl, sub, mlo, mhi, s, Dlo, Dhi, float(cap), domain, input_bounds) \
            if np.all(np.isfinite(mlo) & np.isfinite(mhi)) else None
        level = 0.0 if t is None else t
        zlo, zhi = round_down(mlo - level * s), round_up(mhi + level * s)
        rows = _rows_at(nl, zlo, zhi, Dlo, Dhi)
        for g in rec:
            rec[g].append(rows[g])
        Zlo.append(zlo)
        Zhi.append(zhi)
        S.append(s)
        levels.append(level if k else 0.0)
        if t is None:
            ok, lo2, hi2 = _passes(sub, rows, domain, input_bounds)
            fail_step = k
            fail_text = ("nonlinear tube: the mean range (linearisation plus remainder) fails: "
                         + describe_failure(sub, lo2, hi2, 0, domain, input_bounds).replace("step 0", f"step {k}"))
            if not np.all(np.isfinite(zlo) & np.isfinite(zhi)):
                fail_text = f"nonlinear tube: the enclosure overflows at step {k} (the remainder blows up)"
            break
        if k == T:
            break
        zref = (zlo + zhi) / 2
        A = _slope(nl, zlo, zhi, dref)
        qs, nonlin = _jacobian_and_q(nl, zref, dref, A)
        box_lo = np.concatenate([round_down(zlo - zref), ddlo])
        box_hi = np.concatenate([round_up(zhi - zref), ddhi])
        pieces = pieces_for(nz)
        qlo, qhi = enclose_over_box(qs, box_lo, box_hi, nz, pieces)
        rlo, rhi = enclose_over_box(nonlin, box_lo, box_hi, nz, pieces)
        width = zhi - zlo
        rel = np.where(width > 0, (rhi - rlo) / np.maximum(width, 1e-300), np.where(rhi > rlo, np.inf, 0.0))
        worst_rem = max(worst_rem, float(np.max(rel)) if rel.size else 0.0)
        refs.append(zref)
        As.append(A)
        Qlo.append(qlo)
        Qhi.append(qhi)
        if not (np.all(np.isfinite(qlo)) and np.all(np.isfinite(qhi))) or np.any(rel > 1.0):
            i = int(np.argmax(np.where(np.isfinite(rel), rel, np.inf)))
            fail_step = k + 1
            fail_text = (f"nonlinear tube: the remainder blows up at step {k}: the enclosure of the nonlinear part "
                         f"of coordinate {i} (width {float(rhi[i] - rlo[i]):.3g}) is wider than the tube box "
                         f"(width {float(width[i]):.3g}); the linearisation does not describe the closed loop "
                         f"over this tube")
            break
        # mean: m+ = A m + q, q in Q (its centre into the centre, its radius as new generators)
        qmid = (qlo + qhi) / 2
        qrad = round_up(np.maximum(qmid - qlo, qhi - qmid))
        alo, ahi = interval_matmul(A, A, clo[:, None], chi[:, None])
        clo, chi = interval_add(alo[:, 0], ahi[:, 0], qmid, qmid)
        glo, ghi = interval_matmul(A, A, glo, ghi)
        glo, ghi = np.concatenate([glo, np.diag(qrad)], axis=1), np.concatenate([ghi, np.diag(qrad)], axis=1)
        # covariance: P+ = A P A^T + G D G^T
        plo, phi = interval_matmul(A, A, Plo, Phi)
        plo, phi = interval_matmul(plo, phi, A.T, A.T)
        Plo, Phi = interval_add(plo, phi, Nlo, Nhi)
    steps = len(Zlo)
    lo = {g: _pad(np.array([v[0] for v in rec[g]]).reshape(steps, -1), T, -np.inf) for g in rec}
    hi = {g: _pad(np.array([v[1] for v in rec[g]]).reshape(steps, -1), T, np.inf) for g in rec}
    lv = np.array(levels)
    Sarr = np.array(S).reshape(steps, nz)
    tail = nonlinear_tail(lv, Sarr) if fail_text is None else 1.0
    record = NonlinearRecord(np.array(refs).reshape(-1, nz), dref, np.array(As).reshape(-1, nz, nz),
                             np.array(Zlo).reshape(steps, nz), np.array(Zhi).reshape(steps, nz),
                             np.array(Qlo).reshape(-1, nz), np.array(Qhi).reshape(-1, nz), Sarr, lv, float(cap),
                             tail, worst_rem)
    events = 2 * sum(int(np.count_nonzero(Sarr[k] > 0)) for k in range(1, steps))
    raw = TubeBounds(lo, hi, f"nonlinear (linearisation at the tube centre + interval remainder, levels capped at "
                             f"{float(cap):.4g})", 1, events=events, nonlinear=record)
    return raw, fail_text, fail_step


def _abs_sum(glo, ghi):
    """Per row, an outward-rounded enclosure of ``sum_j |g_ij|`` over the interval generators ``[glo, ghi]``."""
    a = np.maximum(np.abs(glo), np.abs(ghi))
    total = np.zeros(a.shape[0])
    for j in range(a.shape[1]):
        total = round_up(total + a[:, j])
    return total, total


def _pad(arr, T, fill):
    """``arr`` (steps, rows) padded to ``T + 1`` steps with ``fill`` (a tube that stopped early)."""
    if arr.shape[0] == T + 1:
        return arr
    pad = np.full((T + 1 - arr.shape[0], arr.shape[1]), fill)
    return np.concatenate([arr, pad])


def best_cap(attempt, top=12.0):
    """The level cap ``c`` minimising the tail of the passing tubes ``attempt(c)`` (a TubeResult): the largest
    passing cap by bisection, then a grid below it (step 1), refined around the best (steps of 1/4).

    ``top`` is the largest cap tried.  Any passing cap is sound; returns ``(cap or None, history)``.

    .. math::  c^* = \\arg\\min_{c} \\sum_k m_k \\operatorname{erfc}(t_k(c)/\\sqrt 2)
    """
    history = []

    def passes(c):
        res = attempt(c)
        history.append((float(c), res.passed))
        return res

    if not passes(0.0).passed:
        return None, history
    lo, hi = 0.0, top
    if passes(top).passed:
        lo = hi = top
    while hi - lo > 1e-2:
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if passes(mid).passed else (lo, mid)
    largest = lo
    if largest == 0.0:
        return 0.0, history
    best = None
    for c in sorted({largest} | set(np.arange(1.0, largest, 1.0).tolist())):
        res = passes(c)
        if res.passed and (best is None or res._tail < best[0]):
            best = (res._tail, float(c))
    for c in best[1] + np.array([-0.5, -0.25, 0.25, 0.5]):
        if 0 < c <= largest:
            res = passes(float(c))
            if res.passed and res._tail < best[0]:
                best = (res._tail, float(c))
    return best[1], history
