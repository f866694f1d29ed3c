"""Sum form to max form (SPEC section 2.3).  Pure math.

From ``E[B+] <= kappa~ B + rho~ s + psi~`` with ``0 < kappa~ < 1`` and any ``p1 in (0, 1)``, ``p2 > 0``:

.. math::  E[B^+] \\le \\max\\{\\bar\\kappa B,\\; \\rho s,\\; \\bar\\psi\\},\\quad
           \\bar\\kappa = 1 - (1-p_1)(1-\\tilde\\kappa),\\; m = 1 + \\frac{\\tilde\\kappa}{p_1 (1-\\tilde\\kappa)},\\;
           \\rho = (1+p_2) m \\tilde\\rho,\\; \\bar\\psi = (1 + 1/p_2) m \\tilde\\psi

(if ``rho~ s + psi~ <= p1 (1 - kappa~) B`` the first branch holds; otherwise ``B`` is small
and the sum is at most ``m (rho~ s + psi~) <= m max{(1+p2) rho~ s, (1+1/p2) psi~}``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bounds import Bound, theorem_3_3
from ..errors import ModelError


@dataclass(frozen=True)
class MaxForm:
    """The max-form constants ``E[B+] <= max{kappa-bar B, rho s, psi-bar}`` of one sum-form certificate.

    ``decay`` is κ̄, ``gain`` ρ, ``offset`` ψ̄, for the conversion parameters ``p1`` in ``(0, 1)`` and
    ``p2 > 0`` (see the module doc).
    """

    decay: float      # kappa-bar
    gain: float       # rho
    offset: float     # psi-bar
    p1: float
    p2: float


def max_form(decay_sum: float, gain_sum: float, offset_sum: float, p1: float, p2: float) -> MaxForm:
    """The constants of the max form for given ``p1``, ``p2`` (see module doc).

    ``decay_sum``, ``gain_sum`` and ``offset_sum`` are the sum-form κ̃ (in ``(0, 1)``), ρ̃ and ψ̃
    (``>= 0``); ``p1`` in ``(0, 1)`` and ``p2 > 0`` are the conversion parameters.
    """
    if not 0 < decay_sum < 1:
        raise ModelError(f"the sum-to-max conversion needs 0 < kappa~ < 1, got {decay_sum!r}")
    if not 0 < p1 < 1 or p2 <= 0:
        raise ModelError(f"need 0 < p1 < 1 and p2 > 0, got p1={p1!r}, p2={p2!r}")
    if gain_sum < 0 or offset_sum < 0:
        raise ModelError("rho~ and psi~ must be >= 0")
    m = 1.0 + decay_sum / (p1 * (1.0 - decay_sum))
    return MaxForm(1.0 - (1.0 - p1) * (1.0 - decay_sum), (1.0 + p2) * m * gain_sum,
                   (1.0 + 1.0 / p2) * m * offset_sum, p1, p2)


def best_max_form(decay_sum, gain_sum, offset_sum, initial_level, unsafe_level, horizon,
                  max_gain: float | None = None, grid: int = 60) -> tuple[MaxForm, Bound] | None:
    """``p1, p2`` minimising Theorem 3.3's bound, optionally with ``rho <= max_gain``.

    Searches a log-spaced grid (vectorised; the first minimum in ``p1``-major order wins);
    returns None when no pair meets ``max_gain``.

    Parameters
    ----------
    decay_sum, gain_sum, offset_sum : float
        The sum-form κ̃ (in ``(0, 1)``), ρ̃ and ψ̃ (``>= 0``).
    initial_level, unsafe_level : float
        γ and λ of the certificate.
    horizon : int
        T, the number of steps of Theorem 3.3.
    max_gain : float, optional
        Only pairs with ``rho <= max_gain`` (default: no limit).
    grid : int, optional
        Points per axis of the ``p1 x p2`` grid (default 60).
    """
    max_form(decay_sum, gain_sum, offset_sum, 0.5, 1.0)  # validates the sum-form constants
    p1, p2 = np.meshgrid(np.logspace(-4, -1e-4, grid), np.logspace(-3, 4, grid), indexing="ij")
    m = 1.0 + decay_sum / (p1 * (1.0 - decay_sum))
    decay = 1.0 - (1.0 - p1) * (1.0 - decay_sum)
    gain, offset = (1.0 + p2) * m * gain_sum, (1.0 + 1.0 / p2) * m * offset_sum
    ok = (decay > 0) & (decay < 1) & (True if max_gain is None else gain <= max_gain)
    if not ok.any():
        return None
    values = np.where(ok, _theorem_3_3_values(initial_level, unsafe_level, decay, offset, horizon), np.inf)
    i, j = np.unravel_index(int(np.argmin(values)), values.shape)
    form = max_form(decay_sum, gain_sum, offset_sum, float(p1[i, j]), float(p2[i, j]))
    return form, theorem_3_3(initial_level, unsafe_level, form.decay, form.offset, horizon)


def _theorem_3_3_values(gamma, lam, kappa, psi, horizon) -> np.ndarray:
    """:func:`netbarrier.theory.bounds.theorem_3_3`'s clipped value over arrays of ``kappa`` and ``psi``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        first = 1.0 - (1.0 - gamma / lam) * (1.0 - psi / lam) ** horizon
        decay = (1.0 - kappa) ** horizon
        second = gamma / lam * decay + psi / (kappa * lam) * (1.0 - decay)
        raw = np.where(lam >= psi / kappa, first, second)
    return np.clip(np.where(gamma >= lam, 1.0, raw), 0.0, 1.0)
