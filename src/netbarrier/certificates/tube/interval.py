"""The interval tube (SPEC 2.4) for polynomial closed loops, with subdivision of ``I0``.

The natural interval extension in ``(x, e = xh - x)``, outward rounded in floats
(:func:`interval_cells_float`) or rounded outward to multiples of ``2^-400`` in exact rationals
(:func:`interval_cells_exact`, for validation); ``I0`` is split into at most ``max_cells``
cells (default :data:`MAX_CELLS`), else the tube is unverified.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from ...math.intervals import (RationalPolynomial, enclose_rationals, interval_add, interval_multiply,
    interval_power)
from .conditions import condition_margins, describe_failure, enforced_margin
from .loop import ClosedLoop
from .results import TubeBounds, TubeSetup

__all__ = ["MAX_CELLS", "CompiledIntervalPolynomial", "error_coordinates", "interval_cells_float", "overflow_step",
           "widen_overflow",
           "interval_cells_exact", "interval_tube"]


MAX_CELLS = 4096
"""Default subdivision budget of ``I0`` for polynomial closed loops (cells of the interval tube)."""


class CompiledIntervalPolynomial:
    """The rational polynomial ``q`` as float coefficient intervals, for outward-rounded evaluation.

    Calling it with ``(powers, shape)`` evaluates it over boxes: ``powers(j, e)`` is the interval
    ``(lo, hi)`` of variable ``j`` to the power ``e`` (arrays of ``shape``).
    """

    def __init__(self, q: RationalPolynomial):
        self.q = q
        self.exps = np.array(list(q.terms.keys()), dtype=np.int64).reshape(-1, q.nv)
        self.clo, self.chi = (enclose_rationals(list(q.terms.values())) if q.terms
                              else (np.zeros(0), np.zeros(0)))

    def __call__(self, powers, shape):
        tlo, thi = np.zeros(shape), np.zeros(shape)
        for t in range(self.exps.shape[0]):
            mlo, mhi = np.full(shape, self.clo[t]), np.full(shape, self.chi[t])
            for j, e in enumerate(self.exps[t]):
                if e:
                    plo, phi = powers(j, int(e))
                    mlo, mhi = interval_multiply(mlo, mhi, plo, phi)
            tlo, thi = interval_add(tlo, thi, mlo, mhi)
        return tlo, thi


def widen_overflow(lo, hi):
    """``(lo, hi)`` with every interval that has a non-finite end (an overflow, or ``inf - inf``) made
    ``(-inf, inf)``: sound, and it fails every tube condition (no NaN reaches the checks)."""
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    if bad.any():
        lo, hi = np.where(bad, -np.inf, lo), np.where(bad, np.inf, hi)
    return lo, hi


def overflow_step(boxes_lo, boxes_hi):
    """The first step at which some cell's ``(x, e)`` box ``[boxes_lo, boxes_hi]`` (shape (cells, T+1, 2n)) is not
    finite, or None."""
    bad = ~(np.isfinite(boxes_lo) & np.isfinite(boxes_hi)).all(axis=(0, 2))
    return int(np.flatnonzero(bad)[0]) if bad.any() else None


class _Powers:
    def __init__(self, lo, hi):
        self.lo, self.hi, self.cache = lo, hi, {}

    def __call__(self, j, e):
        if (j, e) not in self.cache:
            self.cache[(j, e)] = interval_power(self.lo[:, j], self.hi[:, j], e)
        return self.cache[(j, e)]


def error_coordinates(cl: ClosedLoop):
    """The closed loop ``cl`` in ``(x, e = xh - x, v)``: polynomials for ``x+``, ``e+``, ``xh``, ``y``, ``yh``,
    ``u``."""
    n = cl.n
    nv = len(cl.names)
    var = [RationalPolynomial.var(nv, i) for i in range(nv)]
    subs = [var[i] for i in range(n)] + [var[i] + var[n + i] for i in range(n)] + var[2 * n:]
    xn = [q.compose(subs) for q in cl.true_next]
    hn = [q.compose(subs) for q in cl.est_next]
    en = [h - x for h, x in zip(hn, xn)]
    xh = [var[i] + var[n + i] for i in range(n)]
    return {"x+": xn, "e+": en, "xh": xh, "y": [q.compose(subs) for q in cl.outputs],
            "yh": [q.compose(subs) for q in cl.est_outputs], "u": [q.compose(subs) for q in cl.law]}


def interval_cells_float(comp, cells_lo, cells_hi, Vlo, Vhi, T, n):
    """Propagate the cell boxes ``[cells_lo, cells_hi]`` in ``(x, e)`` for ``T`` steps; per-step bounds of every
    row group.

    ``comp`` holds the :class:`CompiledIntervalPolynomial` of each :func:`error_coordinates` group,
    ``[Vlo, Vhi]`` is the disturbance box and ``n`` the number of states.  Returns
    ``(lo, hi, boxes_lo, boxes_hi)``: the bounds per group (shape (cells, T+1, .)) and the
    ``(x, e)`` box of every cell at every step.  A bound that overflows (a polynomial closed loop
    that blows up over the horizon) makes its interval ``(-inf, inf)`` (:func:`widen_overflow`).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        return _interval_cells_float(comp, cells_lo, cells_hi, Vlo, Vhi, T, n)


def _interval_cells_float(comp, cells_lo, cells_hi, Vlo, Vhi, T, n):
    C = cells_lo.shape[0]
    blo, bhi = cells_lo.copy(), cells_hi.copy()
    rec = {g: (np.zeros((C, T + 1, len(comp[g]))), np.zeros((C, T + 1, len(comp[g]))))
           for g in ("xh", "y", "yh", "u")}
    boxes_lo, boxes_hi = np.zeros((C, T + 1, 2 * n)), np.zeros((C, T + 1, 2 * n))
    for k in range(T + 1):
        boxes_lo[:, k], boxes_hi[:, k] = blo, bhi
        full_lo = np.concatenate([blo, np.broadcast_to(Vlo, (C, Vlo.size))], axis=1)
        full_hi = np.concatenate([bhi, np.broadcast_to(Vhi, (C, Vhi.size))], axis=1)
        powers = _Powers(full_lo, full_hi)
        for g in ("xh", "y", "yh", "u"):
            for i, p in enumerate(comp[g]):
                rec[g][0][:, k, i], rec[g][1][:, k, i] = widen_overflow(*p(powers, (C,)))
        if k == T:
            break
        nlo, nhi = np.zeros_like(blo), np.zeros_like(bhi)
        for i, p in enumerate(comp["x+"] + comp["e+"]):
            nlo[:, i], nhi[:, i] = widen_overflow(*p(powers, (C,)))
        blo, bhi = nlo, nhi
    lo = {"x": boxes_lo[:, :, :n], "xh": rec["xh"][0], "y": rec["y"][0], "yh": rec["yh"][0], "u": rec["u"][0]}
    hi = {"x": boxes_hi[:, :, :n], "xh": rec["xh"][1], "y": rec["y"][1], "yh": rec["yh"][1], "u": rec["u"][1]}
    return lo, hi, boxes_lo, boxes_hi


_GRID = 2 ** 400  # the rational validation rounds outward to multiples of 2^-400 (bounded sizes)


def _grid_dn(q: Fraction) -> Fraction:
    return Fraction(math.floor(q * _GRID), _GRID)


def _grid_up(q: Fraction) -> Fraction:
    return Fraction(math.ceil(q * _GRID), _GRID)


def interval_cells_exact(polys, cell_lo, cell_hi, Vq, T, n):
    """Rational natural interval extension for one cell (validation of the float path): exact
    operations, each result rounded outward to the grid ``2^-400`` so the numbers stay small.

    ``polys`` are the :func:`error_coordinates` groups, ``[cell_lo, cell_hi]`` the cell's ``(x, e)``
    box, ``Vq`` the disturbance box as exact ``(lower, upper)`` pairs, ``T`` the horizon and ``n``
    the number of states.  Returns per group a list over the steps of ``(lower, upper)`` pairs.
    """

    def ipow(lo, hi, e):
        cands = [lo ** e, hi ** e]
        if e % 2 == 0 and lo < 0 < hi:
            cands.append(Fraction(0))
        return _grid_dn(min(cands)), _grid_up(max(cands))

    def imul(a, b):
        prods = [a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]]
        return _grid_dn(min(prods)), _grid_up(max(prods))

    def ev(q, box):
        tlo = thi = Fraction(0)
        for k, c in q.terms.items():
            m = (c, c)
            for j, e in enumerate(k):
                if e:
                    m = imul(m, ipow(box[j][0], box[j][1], e))
            tlo, thi = tlo + m[0], thi + m[1]
        return tlo, thi

    box = [(Fraction(a), Fraction(b)) for a, b in zip(cell_lo, cell_hi)]
    out = {g: [] for g in ("x", "xh", "y", "yh", "u")}
    for k in range(T + 1):
        full = box + list(Vq)
        out["x"].append(box[:n])
        for g in ("xh", "y", "yh", "u"):
            out[g].append([ev(q, full) for q in polys[g]])
        if k == T:
            break
        box = [ev(q, full) for q in polys["x+"] + polys["e+"]]
    return out


def _initial_cells(cl: ClosedLoop):
    """The ``(x, e)`` box of ``I0`` (one cell) and the data to test whether a cell meets ``I0``."""
    pairs = cl.subsystem.initial_pairs
    xs = pairs.state_box()
    if cl.exact_estimate:
        el = eh = np.zeros(cl.n)
    else:
        eb = pairs.error_box()
        el, eh = eb.lower, eb.upper
    lo = np.concatenate([xs.lower, el])[None, :]
    hi = np.concatenate([xs.upper, eh])[None, :]
    return lo, hi


def _cells_meet_I0(cl, lo, hi):
    if cl.exact_estimate:
        return np.ones(lo.shape[0], dtype=bool)
    n = cl.n
    est = cl.subsystem.initial_pairs.estimate
    # exists x in [xl, xu], e in [el, eu] with x + e in [hl, hu]  (per component; I0 is a product)
    return np.all((lo[:, :n] + lo[:, n:] <= est.upper) & (hi[:, :n] + hi[:, n:] >= est.lower), axis=1)


def interval_tube(setup: TubeSetup, T, domain, input_bounds, max_cells) -> tuple[TubeBounds, str | None,
                                                                                 int | None]:
    """The interval tube of ``setup`` over ``T`` steps, subdividing ``I0`` into at most ``max_cells`` cells.

    A cell whose tube fails a condition (``domain`` and ``input_bounds`` as for
    :func:`~netbarrier.certificates.tube.conditions.condition_margins`) is split in two along its
    widest coordinate.  Returns ``(bounds, failure text, failure step)``: the hull over the cells,
    and ``None, None`` when every cell passes.
    """
    cl = setup.cl
    sub = cl.subsystem
    n = cl.n
    comp = {g: [CompiledIntervalPolynomial(q) for q in qs] for g, qs in error_coordinates(cl).items()}
    pending_lo, pending_hi = _initial_cells(cl)
    widths0 = np.maximum(pending_hi[0] - pending_lo[0], 1e-300)
    done = []  # (lo dict, hi dict, boxes_lo, boxes_hi, cells_lo, cells_hi)
    worst = None  # (margin, text, step)
    total = 1
    while pending_lo.shape[0]:
        lo, hi, blo, bhi = interval_cells_float(comp, pending_lo, pending_hi, setup.Vlo, setup.Vhi, T, n)
        # the estimate at step 0 also lies in the initial-estimate box (I0)
        if not cl.exact_estimate:
            est = sub.initial_pairs.estimate
            lo["xh"][:, 0] = np.maximum(lo["xh"][:, 0], est.lower)
            hi["xh"][:, 0] = np.minimum(hi["xh"][:, 0], est.upper)
        margins, fail = condition_margins(sub, lo, hi, domain, input_bounds)
        bad = fail.any(axis=1)
        good = ~bad
        if good.any():
            done.append(({g: v[good] for g, v in lo.items()}, {g: v[good] for g, v in hi.items()},
                         blo[good], bhi[good]))
        if not bad.any():
            break
        enforced = enforced_margin(margins, domain, input_bounds)
        idx = np.flatnonzero(bad)
        cell_worst = idx[np.argmax(enforced[idx].min(axis=1))]  # the failing cell closest to passing
        step = int(np.flatnonzero(fail[cell_worst])[0])
        text = describe_failure(sub, {g: v[cell_worst] for g, v in lo.items()},
                                 {g: v[cell_worst] for g, v in hi.items()}, step, domain, input_bounds)
        overflow = overflow_step(blo[cell_worst:cell_worst + 1], bhi[cell_worst:cell_worst + 1])
        if overflow is not None:
            text += (f" (the interval enclosure overflows to infinity from step {overflow}: the natural extension "
                     f"of the polynomial closed loop blows up over the horizon)")
        m = float(enforced[cell_worst].min())
        if worst is None or m > worst[0]:
            worst = (m, text, step)
        widths = (pending_hi[idx] - pending_lo[idx]) / widths0
        if np.all(widths.max(axis=1) <= 1e-9):
            raw = _hull_raw(done, lo, hi, total)
            return raw, (f"unverified: the tube fails even on degenerate cells of I0 (the failure comes from the "
                         f"disturbances or is real): {text}"), step
        total += idx.size  # each failing cell becomes two
        if total > max_cells:
            raw = _hull_raw(done, lo, hi, total)
            return raw, (f"unverified: subdivision budget exceeded ({total} cells of I0 needed, limit max_cells = "
                         f"{max_cells}); the closest failing cell: {worst[1]}"), worst[2]
        dim = np.argmax(widths, axis=1)
        lo_a, hi_a = pending_lo[idx].copy(), pending_hi[idx].copy()
        mid = (lo_a[np.arange(idx.size), dim] + hi_a[np.arange(idx.size), dim]) / 2
        hi_left, lo_right = hi_a.copy(), lo_a.copy()
        hi_left[np.arange(idx.size), dim] = mid
        lo_right[np.arange(idx.size), dim] = mid
        new_lo = np.concatenate([lo_a, lo_right])
        new_hi = np.concatenate([hi_left, hi_a])
        keep = _cells_meet_I0(cl, new_lo, new_hi)
        total -= int((~keep).sum())
        pending_lo, pending_hi = new_lo[keep], new_hi[keep]
    lo = {g: np.concatenate([d[0][g] for d in done]) for g in done[0][0]}
    hi = {g: np.concatenate([d[1][g] for d in done]) for g in done[0][1]}
    blo = np.concatenate([d[2] for d in done])
    bhi = np.concatenate([d[3] for d in done])
    hull_lo = {g: v.min(axis=0) for g, v in lo.items()}
    hull_hi = {g: v.max(axis=0) for g, v in hi.items()}
    raw = TubeBounds(hull_lo, hull_hi, f"interval (natural extension in (x, xh - x), {blo.shape[0]} cells of I0)",
                     blo.shape[0], cell_boxes=(blo, bhi))
    return raw, None, None


def _hull_raw(done, lo, hi, total) -> TubeBounds:
    """The hull over the passed and the current cells (a failed interval tube, for reporting)."""
    los = [d[0] for d in done] + [lo]
    his = [d[1] for d in done] + [hi]
    hull_lo = {g: np.min(np.concatenate([d[g] for d in los]), axis=0) for g in lo}
    hull_hi = {g: np.max(np.concatenate([d[g] for d in his]), axis=0) for g in hi}
    return TubeBounds(hull_lo, hull_hi, f"interval (natural extension in (x, xh - x), {total} cells of I0)",
                      total)
