"""Gram bases for SOS constraints.

A polynomial ``p`` with support ``S`` can only be ``m(z)^T Q m(z)`` if every
monomial of ``m`` lies in ``conv(S) / 2`` (Reznick's Newton polytope rule).
:func:`gram_basis` starts from all half-degree monomials allowed by the
degree and per-variable bounds of ``S`` and prunes them:

=====================  ===========================================================
rule                   removes ``m`` when
=====================  ===========================================================
``newton``             ``2m`` is not in ``conv(S)`` (one small LP per candidate whose
                       ``2m`` is not itself in ``S``), then diagonal consistency
``diagonal``           diagonal consistency only: ``2m`` is not in ``S`` and no other
                       pair ``m_i + m_j`` (``i != j``) of the basis equals ``2m``;
                       then ``Q_mm = 0`` is forced and ``m`` can be dropped (iterated)
``none``               nothing
=====================  ===========================================================
"""

from __future__ import annotations

import numpy as np

from ..errors import SOSProgramError
from ..math.monomials import locate_rows, monomials_up_to, unique_rows

PRUNING_RULES = ("newton", "diagonal", "none")


def half_degree_candidates(support: np.ndarray) -> np.ndarray:
    """Monomials ``m`` with ``2m`` inside the degree and coordinate bounds of ``support``."""
    n = support.shape[1]
    degrees = support.sum(axis=1)
    top, bottom = int(degrees.max()) // 2, -(-int(degrees.min()) // 2)
    upper = support.max(axis=0) // 2
    lower = -(-support.min(axis=0) // 2)
    active = np.nonzero(upper > 0)[0]
    sub = monomials_up_to(active.size, top, bottom) if active.size else np.zeros((1, 0), np.int64)
    cand = np.zeros((sub.shape[0], n), dtype=np.int64)
    cand[:, active] = sub
    ok = np.all((cand >= lower) & (cand <= upper), axis=1)
    return cand[ok]


def _in_hull(point: np.ndarray, support: np.ndarray) -> bool:
    from scipy.optimize import linprog

    m = support.shape[0]
    a_eq = np.vstack([support.T.astype(float), np.ones((1, m))])
    b_eq = np.concatenate([point.astype(float), [1.0]])
    res = linprog(np.zeros(m), A_eq=a_eq, b_eq=b_eq, bounds=(0, None), method="highs")
    return res.status == 0


def _diagonal_consistent(basis: np.ndarray, support: np.ndarray) -> np.ndarray:
    while basis.shape[0]:
        doubled = 2 * basis
        in_support = locate_rows(support, doubled) >= 0
        k = basis.shape[0]
        sums = (basis[:, None, :] + basis[None, :, :]).reshape(-1, basis.shape[1])
        i, j = np.divmod(np.arange(k * k), k)
        offdiag_sums, _ = unique_rows(sums[i != j]) if k > 1 else (np.zeros((0, basis.shape[1]), np.int64), None)
        reachable = locate_rows(offdiag_sums, doubled) >= 0 if offdiag_sums.shape[0] else np.zeros(k, bool)
        keep = in_support | reachable
        if keep.all():
            break
        basis = basis[keep]
    return basis


def gram_basis(support: np.ndarray, rule: str = "newton") -> np.ndarray:
    """Half-degree Gram basis for a polynomial whose support is ``support``.

    ``support`` must be canonical (sorted, unique) exponent rows; ``rule`` is the pruning rule
    (``"newton"``, the default, ``"diagonal"`` or ``"none"``; see the module table).
    """
    if rule not in PRUNING_RULES:
        raise SOSProgramError(f"unknown basis pruning rule {rule!r}; expected one of {PRUNING_RULES}")
    if support.shape[0] == 0:
        return np.zeros((0, support.shape[1]), dtype=np.int64)
    cand = half_degree_candidates(support)
    if rule == "none":
        return cand
    if rule == "newton" and cand.shape[0]:
        doubled = 2 * cand
        direct = locate_rows(support, doubled) >= 0
        keep = direct.copy()
        for t in np.nonzero(~direct)[0]:
            keep[t] = _in_hull(doubled[t], support)
        cand = cand[keep]
    return _diagonal_consistent(cand, support)
