"""Rigorous one-dimensional transition probabilities of the grid kind (SPEC 2.5).

For one coordinate ``z+ = mu + s`` with the additive noise ``s`` (Gaussian ``N(0, v)`` or
uniform on ``[c1, c2]``) and a mean ``mu`` known only to lie in ``[mu_lo, mu_hi]``,
:func:`slab_probability_bounds` encloses ``P(a <= z+ <= b)`` over every such ``mu``:

.. math::  \\underline p = \\min\\{P(\\mu_{lo}), P(\\mu_{hi})\\},\\qquad
           \\overline p = \\max_{\\mu \\in [\\mu_{lo}, \\mu_{hi}]} P(\\mu)

Both noises have log-concave densities, so ``P(mu) = F(b - mu) - F(a - mu)`` is log-concave in
``mu`` (Prékopa), hence quasi-concave: its minimum over an interval is at an end, and its maximum
is at the end nearest to the maximiser ``mu*`` (``(a + b)/2``, shifted by the uniform's centre),
or, when ``mu*`` may lie inside, the global maximum (the symmetric slab).  Every float operation
is rounded outward; ``erfc`` (scipy, about 1e-15 relative) is padded by ``1e-12`` relative and
``1e-300`` absolute.  The independent check recomputes the same quantities in ``arb`` ball
arithmetic (:mod:`netbarrier.certificates.grid.validate`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erfc

from ...math.intervals import enclose_rational

_STEP, _TINY = 2.0 ** -51, 2.0 ** -1020


def round_up(x):
    """At least one float step above ``x`` (``x + 2^-51 |x| + 2^-1020``): cheaper than ``np.nextafter``, as safe."""
    return x + (np.abs(x) * _STEP + _TINY)


def round_down(x):
    """At least one float step below ``x``."""
    return x - (np.abs(x) * _STEP + _TINY)


def interval_divide_positive(alo, ahi, blo, bhi):
    """``[alo, ahi] / [blo, bhi]`` for ``0 < blo <= bhi``, outward rounded."""
    return (round_down(np.where(alo >= 0, alo / bhi, alo / blo)),
            round_up(np.where(ahi >= 0, ahi / blo, ahi / bhi)))

__all__ = ["RELATIVE_PAD", "gaussian_tail_bounds", "slab_probability_bounds", "window_probability_bounds",
           "sqrt_bounds"]

RELATIVE_PAD = 1e-12
_ABSOLUTE_PAD = 1e-300
_INV_SQRT2_LO, _INV_SQRT2_HI = float(np.nextafter(1 / math.sqrt(2), 0)), float(np.nextafter(1 / math.sqrt(2), 1))


def sqrt_bounds(q) -> tuple[float, float]:
    """Floats ``lo <= sqrt(q) <= hi`` for the exact non-negative rational ``q``."""
    lo, hi = enclose_rational(q)
    s_lo, s_hi = math.sqrt(max(lo, 0.0)), math.sqrt(hi)
    return float(np.nextafter(s_lo, 0)) if s_lo > 0 else 0.0, float(np.nextafter(s_hi, np.inf))


def gaussian_tail_bounds(t_lo, t_hi):
    """Bounds of ``Q(t) = P(Z > t) = erfc(t / sqrt 2) / 2`` over ``t`` in ``[t_lo, t_hi]`` (``Q`` decreases)."""
    q_lo = 0.5 * erfc(np.where(t_hi >= 0, t_hi * _INV_SQRT2_HI, t_hi * _INV_SQRT2_LO))
    q_hi = 0.5 * erfc(np.where(t_lo >= 0, t_lo * _INV_SQRT2_LO, t_lo * _INV_SQRT2_HI))
    return (np.clip(q_lo * (1 - RELATIVE_PAD) - _ABSOLUTE_PAD, 0.0, 1.0),
            np.clip(q_hi * (1 + RELATIVE_PAD) + _ABSOLUTE_PAD, 0.0, 1.0))


def _gaussian_at(a, b, mu, sd_lo, sd_hi):
    """Bounds of ``P(a <= mu + sd Z <= b)`` at the float points ``mu``, ``sd`` in ``[sd_lo, sd_hi]``."""
    ta = interval_divide_positive(round_down(a - mu), round_up(a - mu), sd_lo, sd_hi)
    tb = interval_divide_positive(round_down(b - mu), round_up(b - mu), sd_lo, sd_hi)
    qa_lo, qa_hi = gaussian_tail_bounds(*ta)            # Q(ta)
    qb_lo, qb_hi = gaussian_tail_bounds(*tb)            # Q(tb)
    na_lo, na_hi = gaussian_tail_bounds(-ta[1], -ta[0])  # Q(-ta) = Phi(ta)
    nb_lo, nb_hi = gaussian_tail_bounds(-tb[1], -tb[0])  # Q(-tb) = Phi(tb) complement side
    upper_side = ta[0] >= 0          # both ends above the mean: Q(ta) - Q(tb)
    lower_side = tb[1] <= 0          # both below: Q(-tb) - Q(-ta)
    lo = np.where(upper_side, round_down(qa_lo - qb_hi),
                  np.where(lower_side, round_down(nb_lo - na_hi), round_down(round_down(1.0 - na_hi) - qb_hi)))
    hi = np.where(upper_side, round_up(qa_hi - qb_lo),
                  np.where(lower_side, round_up(nb_hi - na_lo), round_up(round_up(1.0 - na_lo) - qb_lo)))
    return np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)


def _uniform_at(a, b, mu, c_lo, c_hi, width_lo):
    """Bounds of ``P(a <= mu + s <= b)``, ``s`` uniform on ``[c_lo, c_hi]`` (``width_lo`` a lower bound of its width)."""
    start_lo, start_hi = round_down(mu + c_lo), round_up(mu + c_lo)
    end_lo, end_hi = round_down(mu + c_hi), round_up(mu + c_hi)
    over_hi = np.maximum(round_up(np.minimum(b, end_hi) - np.maximum(a, start_lo)), 0.0)
    over_lo = np.maximum(round_down(np.minimum(b, end_lo) - np.maximum(a, start_hi)), 0.0)
    return (np.clip(round_down(over_lo / round_up(c_hi - c_lo)), 0.0, 1.0),
            np.where(over_hi > 0, np.clip(round_up(over_hi / width_lo), 0.0, 1.0), 0.0))  # no overlap: exactly 0


def slab_probability_bounds(noise, a, b, mu_lo, mu_hi):
    """``(lower, upper)`` of ``P(a <= mu + s <= b)`` over every ``mu`` in ``[mu_lo, mu_hi]`` (arrays, broadcast).

    ``noise`` is a :class:`~netbarrier.certificates.grid.model.CoordinateNoise`.  See the module
    docstring for the argument (quasi-concavity) and the rounding.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    mu_lo, mu_hi = np.asarray(mu_lo, float), np.asarray(mu_hi, float)
    if noise.gaussian:
        sd_lo, sd_hi = sqrt_bounds(noise.variance)
        at = lambda mu: _gaussian_at(a, b, mu, sd_lo, sd_hi)  # noqa: E731
        centre_shift_lo = centre_shift_hi = 0.0
        half_hi = round_up((b - a) * 0.5)
        peak_hi = _gaussian_at(-half_hi, half_hi, 0.0, sd_lo, sd_hi)[1]
    else:
        c_lo, c_hi = enclose_rational(noise.lower)[0], enclose_rational(noise.upper)[1]
        width_lo = max(round_down(enclose_rational(noise.upper)[0] - enclose_rational(noise.lower)[1]), 0.0)
        if width_lo <= 0:
            raise ValueError("a uniform coordinate noise needs a positive width")
        at = lambda mu: _uniform_at(a, b, mu, c_lo, c_hi, width_lo)  # noqa: E731
        centre = (noise.lower + noise.upper) / 2
        centre_shift_lo, centre_shift_hi = enclose_rational(centre)
        peak_hi = np.clip(round_up(np.minimum(round_up(b - a), round_up(c_hi - c_lo)) / width_lo), 0.0, 1.0)
    lo_at_lo, hi_at_lo = at(mu_lo)
    lo_at_hi, hi_at_hi = at(mu_hi)
    lower = np.minimum(lo_at_lo, lo_at_hi)
    # the maximiser mu* = (a + b)/2 - centre: inside [mu_lo, mu_hi] possibly -> the global peak
    star_lo = round_down(round_down((a + b) * 0.5) - centre_shift_hi)
    star_hi = round_up(round_up((a + b) * 0.5) - centre_shift_lo)
    inside = (star_hi >= mu_lo) & (star_lo <= mu_hi)
    upper = np.where(inside, peak_hi, np.where(star_hi < mu_lo, hi_at_lo, hi_at_hi))
    return lower, np.maximum(upper, lower)


def _edge_tails(edges, mu, sd_lo, sd_hi):
    """Per edge: whether it lies at or above ``mu`` and the bounds of ``Q(|e - mu| / sd)``."""
    above = edges >= mu
    gap_lo = np.where(above, round_down(edges - mu), round_down(mu - edges))
    gap_hi = np.where(above, round_up(edges - mu), round_up(mu - edges))
    t = interval_divide_positive(np.maximum(gap_lo, 0.0), gap_hi, sd_lo, sd_hi)
    return above, *gaussian_tail_bounds(*t)


def _slabs_at(edges, mu, sd_lo, sd_hi):
    """Bounds of ``P(e_k <= mu + sd Z <= e_{k+1})`` for every slab of ``edges`` (last axis) at the points ``mu``."""
    above, g_lo, g_hi = _edge_tails(edges, mu, sd_lo, sd_hi)
    a_lo, a_hi, b_lo, b_hi = g_lo[..., :-1], g_hi[..., :-1], g_lo[..., 1:], g_hi[..., 1:]
    both_above, both_below = above[..., :-1], ~above[..., 1:]
    lo = np.where(both_above, round_down(a_lo - b_hi),
                  np.where(both_below, round_down(b_lo - a_hi), round_down(round_down(1.0 - a_hi) - b_hi)))
    hi = np.where(both_above, round_up(a_hi - b_lo),
                  np.where(both_below, round_up(b_hi - a_lo), round_up(round_up(1.0 - a_lo) - b_lo)))
    return np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)


def window_probability_bounds(noise, edges, mu_lo, mu_hi):
    """:func:`slab_probability_bounds` (for the ``noise``) of consecutive slabs at once: ``edges`` has shape ``(R, L + 1)``
    (each row's window of cut points), ``mu_lo, mu_hi`` shape ``(R, 1)``; the Gaussian tails are
    evaluated once per edge (a quarter of the work).  Returns ``(lower, upper)`` of shape ``(R, L)``."""
    if not noise.gaussian:
        return slab_probability_bounds(noise, edges[:, :-1], edges[:, 1:], mu_lo, mu_hi)
    sd_lo, sd_hi = sqrt_bounds(noise.variance)
    lo_at_lo, hi_at_lo = _slabs_at(edges, mu_lo, sd_lo, sd_hi)
    lo_at_hi, hi_at_hi = _slabs_at(edges, mu_hi, sd_lo, sd_hi)
    a, b = edges[:, :-1], edges[:, 1:]
    star_lo, star_hi = round_down((a + b) * 0.5), round_up((a + b) * 0.5)
    inside = (star_hi >= mu_lo) & (star_lo <= mu_hi)
    upper = np.where(star_hi < mu_lo, hi_at_lo, hi_at_hi)
    if inside.any():
        half = round_up((b[inside] - a[inside]) * 0.5)
        upper[inside] = _gaussian_at(-half, half, 0.0, sd_lo, sd_hi)[1]
    lower = np.minimum(lo_at_lo, lo_at_hi)
    return lower, np.maximum(upper, lower)
