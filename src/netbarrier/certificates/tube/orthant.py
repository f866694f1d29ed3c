"""Tails of Gaussian rows and a union over time tighter than the sum (SPEC 2.4, functional truncation).

One-sided tails :func:`upper_tail` ``P(Z > c) = erfc(c / sqrt 2) / 2`` (rounded up), the bivariate
orthant lower bound :func:`orthant_lower` and the Hunter-Worsley chain bound :func:`chain_union`.

**Theorem (Hunter 1976, Worsley 1982).**  For any events ``A_1..A_n`` and any tree ``E`` on them,
``P(∪ A_k) <= sum_k P(A_k) - sum_{(i,j) in E} P(A_i ∩ A_j)``.  *Proof:* for an outcome in exactly
the events ``S != ∅``, the right side counts ``|S| - |E ∩ S×S|``; the edges of a forest restricted
to ``S`` number at most ``|S| - 1``, so the count is ``>= 1``; outcomes in no event count 0.  Taking
expectations gives the bound, and it stays true with every ``P(A_k)`` replaced by an upper and
every ``P(A_i ∩ A_j)`` by a lower bound.  A forest also works (a subset of a tree's edges only
drops nonnegative terms).  We use a maximum-weight spanning forest over the candidate edges
(the same row and side at steps ``k, k+1``; two rows at one step), weighted by the pair terms'
lower bounds (:func:`~netbarrier.certificates.tube.levels.tree_pairs`).

**The pair term.**  For ``(X, Y)`` standard bivariate normal with correlation ``rho > 0``,

.. math::  P(X > a, Y > b) = \\int_a^\\infty \\varphi(x)\\,
           \\bar\\Phi\\Big(\\frac{b - \\rho x}{\\sqrt{1-\\rho^2}}\\Big)\\,dx
           \\ \\ge\\ \\sum_i \\big(\\bar\\Phi(x_i) - \\bar\\Phi(x_{i+1})\\big)\\,
           \\bar\\Phi\\Big(\\frac{b - \\rho x_i}{\\sqrt{1-\\rho^2}}\\Big)

for any ``a = x_0 < x_1 < ... < x_M = ∞``, since the conditional tail increases in ``x`` (a lower
Darboux sum).  It is increasing in ``rho`` (Slepian) and decreasing in ``a`` and ``b``, so a lower
bound of ``rho`` and upper bounds of the standardized thresholds keep it a lower bound.  For
``rho <= 0`` (or a threshold of 30 or more) the term is taken as 0.  The float sum is reduced by ``1e-9`` relative (scipy's
``erfc``/``ndtri`` are accurate to ~1e-15 and the cells hold at least ``1/M`` of the mass, so the
cancellation costs at most a factor ``M``); :func:`orthant_lower_arb` recomputes the same sum in
ball arithmetic (python-flint ``arb``) as the validation.
"""

from __future__ import annotations

import numpy as np

from ...math.intervals import round_down, round_up

__all__ = ["MAX_LEVEL", "upper_tail", "orthant_lower", "orthant_lower_arb", "upper_tail_arb", "chain_union", "CELLS"]

MAX_LEVEL = 37.0
"""Levels are used up to 37 standard deviations (``P(Z > 37) ~ 6e-300``, a normal float)."""

CELLS = 64
"""Cells of the lower Darboux sum (equal masses of the first variable's tail)."""

_TAIL_PAD = 1.0 + 1e-12
_PAIR_PAD = 1.0 - 1e-9


def upper_tail(c) -> np.ndarray:
    """``P(Z > c)`` for ``Z ~ N(0, 1)``, elementwise, rounded up (``1e-12`` relative); 0 for ``c = inf``.

    Finite levels above ``MAX_LEVEL`` count as ``MAX_LEVEL`` (``P(Z > c)`` decreases in ``c``; beyond it
    scipy's ``erfc`` reaches the subnormal range, where its relative accuracy is lost)."""
    from scipy.special import erfc

    c = np.asarray(c, float)
    c = np.where(np.isposinf(c), c, np.minimum(c, MAX_LEVEL))
    return np.where(np.isposinf(c), 0.0, round_up(0.5 * erfc(c / np.sqrt(2.0)) * _TAIL_PAD))


def _grid(a):
    """Equal-mass points ``x_0 = a < x_1 < ... < x_{M-1}`` of the tail beyond each ``a`` (floats, any accuracy)."""
    from scipy.special import ndtr, ndtri

    tail = ndtr(-np.asarray(a, float))
    frac = 1.0 - np.arange(CELLS) / CELLS
    x = -ndtri(tail[:, None] * frac[None, :])
    x[:, 0] = a
    return np.maximum.accumulate(x, axis=1)


def orthant_lower(a, b, rho) -> np.ndarray:
    """A lower bound of ``P(X > a, Y > b)`` for standard normals with correlation ``rho`` (elementwise, floats).

    The lower Darboux sum of the module's docstring on equal-mass cells; 0 where ``rho <= 0``, where
    a threshold is infinite, or where ``rho >= 1``.
    """
    from scipy.special import ndtr

    a, b, rho = (np.atleast_1d(np.asarray(t, float)) for t in (a, b, rho))
    out = np.zeros(a.shape)
    ok = (rho > 0) & (rho < 1) & (a < 30) & (b < 30)
    if not ok.any():
        return out
    a_, b_, r_ = a[ok], b[ok], rho[ok]
    x = _grid(a_)
    q = ndtr(-x)
    mass = np.maximum(q - np.concatenate([q[:, 1:], np.zeros((q.shape[0], 1))], axis=1), 0.0)
    root = np.sqrt(np.maximum(1.0 - r_ * r_, 0.0))
    factor = ndtr(-(b_[:, None] - r_[:, None] * x) / root[:, None])
    out[ok] = round_down(np.sum(mass * factor, axis=1) * _PAIR_PAD)
    return np.maximum(out, 0.0)


def _arb():
    from flint import arb, ctx

    ctx.prec = 80
    return arb


def orthant_lower_arb(a: float, b: float, rho: float) -> float:
    """The sum of :func:`orthant_lower` (thresholds ``a``, ``b``, correlation ``rho``) on the same cells in ball arithmetic: its rigorous lower end (a float
    rounded down).  Validation: the float bound must not exceed it."""
    if not (0 < rho < 1 and a < 30 and b < 30):
        return 0.0
    arb = _arb()
    x = _grid(np.array([a]))[0]
    two = arb(2).sqrt()

    def q(t):
        return (arb(t) / two).erfc() / 2

    r = arb(float(rho))
    root = (1 - r * r).sqrt()
    total = arb(0)
    qs = [q(float(t)) for t in x] + [arb(0)]
    for i, t in enumerate(x):
        total += (qs[i] - qs[i + 1]) * (((arb(float(b)) - r * arb(float(t))) / root) / two).erfc() / 2
    lower = total.mid() - total.rad()
    return float(round_down(float(lower)))


def upper_tail_arb(c: float) -> float:
    """``P(Z > c)`` in ball arithmetic: its rigorous upper end (a float rounded up; 0 for ``c = inf``)."""
    if np.isposinf(c):
        return 0.0
    arb = _arb()
    t = (arb(float(c)) / arb(2).sqrt()).erfc() / 2
    return float(round_up(float(t.mid() + t.rad())))


def chain_union(tails, pair_lower) -> float:
    """Hunter-Worsley over chains: ``sum(tails) - sum(pair_lower)``, at least ``max(tails)`` (both are bounds).

    ``tails`` are upper bounds of ``P(A_k)``; ``pair_lower`` lower bounds of ``P(A_k ∩ A_{k+1})``
    along chains of the events (any forest).  The difference is rounded up.
    """
    tails = np.asarray(tails, float)
    pairs = np.asarray(pair_lower, float)
    total = float(np.sum(tails)) * (1 + 1e-15 * max(1, tails.size)) - float(np.sum(pairs)) * (1 - 1e-15 * max(1, pairs.size))
    return float(round_up(max(total, float(tails.max(initial=0.0)))))
