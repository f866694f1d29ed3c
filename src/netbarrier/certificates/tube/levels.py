"""Per-row, per-step truncation levels ``c_{omega,k}`` of the functional truncation (SPEC 2.4).

Each counted row ``r_k = omega z_k + ...`` of an affine Gaussian closed loop is its mean part (in
``[m_lo, m_hi]`` over ``I0`` and the bounded disturbances) plus a noise part ``N_k ~ N(0, s_k^2)``
(:mod:`~netbarrier.certificates.tube.moments`).  The row must stay inside its limits ``[L, U]``
(the faces of ``X`` in strict mode, one separating face per unsafe box, ``U`` for inputs).  With
the one-sided events ``A^+_k = {N_k > c^+_k s_k}``, ``A^-_k = {N_k < -c^-_k s_k}`` and

.. math::  c^+_k = (U - m_{hi}) / s_k,\\qquad c^-_k = (m_{lo} - L) / s_k ,

outside their union every row stays inside its limits, so no failure occurs and
``P(failure) <= P(∪ A)``.  These levels minimise ``sum ½ erfc(c/√2)`` subject to the mean range
widened by ``c s`` staying inside the limits: each term decreases in its own ``c`` and the
constraints are independent (one per row, step and side), so each level is its largest admissible
value.  Rows that are the same random variable (same ``omega``, the x and xh rows of an exact
estimator) are one event with the smallest of their levels.  The union is bounded by the sum, or
by Hunter-Worsley along time (:mod:`~netbarrier.certificates.tube.orthant`).

Where rows feed neighbours (the ``W'`` of the local tube), their level is also capped by the common
``c_W`` that sets the neighbours' boxes; that is the one coupling, searched outside (one number).
"""

from __future__ import annotations

import numpy as np

from ...enums import DomainMode
from ...math.intervals import round_down, round_up
from .orthant import chain_union, orthant_lower, upper_tail

__all__ = ["PAIR_FLOOR", "row_limits", "row_levels", "event_levels", "pair_terms", "significant_pairs",
           "tree_pairs", "tree_edges", "union_bound", "union_tail", "validate_union"]

_SHRINK = 1.0 - 1e-12
PAIR_FLOOR = 1e-5
"""Pair terms below this fraction of the tail sum are not subtracted (see :func:`significant_pairs`)."""


def _x_row(groups, index, i):
    return next(r for r, (g, j) in enumerate(zip(groups, index)) if g == "x" and j == i)


def row_limits(sub, groups, index, mean_lo, mean_hi, var_hi, domain, input_bounds, state_exits=True):
    """``(L, U, strict)``, arrays of shape (T+1, q): the limits each row must keep at each step.

    ``groups`` / ``index`` name each row (``"x"``, ``"xh"``, ``"y"``, ``"yh"``, ``"u"`` and the
    coordinate); the moments choose, per unsafe box and step, the face of the box that the state
    keeps the most standard deviations away from (``strict``: that limit must hold strictly).
    ``sub`` is the subsystem, ``[mean_lo, mean_hi]`` and ``var_hi`` the rows' moments, ``domain``
    and ``input_bounds`` the conditions in force; ``state_exits`` False (approach B's event) leaves the
    true state's exits from ``X`` uncounted (only the estimate's).
    """
    T1, q = mean_lo.shape
    L, U = np.full((T1, q), -np.inf), np.full((T1, q), np.inf)
    strict = np.zeros((T1, q), dtype=bool)
    X = sub.state_set
    for r, (g, j) in enumerate(zip(groups, index)):
        if (g == "xh" or (g == "x" and state_exits)) and domain == DomainMode.STRICT:
            L[:, r], U[:, r] = X.lower[j], X.upper[j]
        elif g == "u" and input_bounds:
            L[:-1, r], U[:-1, r] = sub.input_set.lower[j], sub.input_set.upper[j]
    s = np.sqrt(var_hi)
    xrows = [_x_row(groups, index, i) for i in range(sub.n_states)]
    for b in sub.unsafe_set.boxes:
        for k in range(T1):
            best = None
            for i, r in enumerate(xrows):
                for above, num in ((True, mean_lo[k, r] - b.upper[i]), (False, b.lower[i] - mean_hi[k, r])):
                    score = np.inf * np.sign(num) if s[k, r] == 0 else num / s[k, r]
                    if num > 0 and (best is None or score > best[0]):
                        best = (score, r, above, i)
            if best is None:  # the mean range meets the box: fail at this step (a level below 0)
                L[k, xrows[0]], strict[k, xrows[0]] = np.inf, True
                continue
            _, r, above, i = best
            if above:
                L[k, r] = max(L[k, r], b.upper[i])
            else:
                U[k, r] = min(U[k, r], b.lower[i])
            strict[k, r] = True
    return L, U, strict


def row_levels(mean_lo, mean_hi, var_hi, L, U, strict):
    """``(c_lo, c_hi, s)``: the largest admissible levels of each row and side (rounded down) and the
    standard deviations ``s = sqrt(var_hi)`` rounded up that they multiply, for the mean range
    ``[mean_lo, mean_hi]`` and the limits ``[L, U]`` of :func:`row_limits` (``strict``: must hold strictly).

    ``+inf``: no event (an infinite limit, or no noise with the mean inside); a negative level: the
    mean range itself leaves the limit (the tube fails there).
    """
    s = round_up(np.sqrt(var_hi))

    def level(num):
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            c = round_down(round_down(num / np.where(s > 0, s, 1.0)) * _SHRINK)
        ok0 = (num > 0) | ((num == 0) & ~strict)
        return np.where(np.isposinf(num), np.inf, np.where(s > 0, np.where(ok0, c, -1.0),
                                                           np.where(ok0, np.inf, -1.0)))

    with np.errstate(invalid="ignore"):
        num_lo = np.where(np.isneginf(L), np.inf, round_down(mean_lo - L))
        num_hi = np.where(np.isposinf(U), np.inf, round_down(U - mean_hi))
    return level(num_lo), level(num_hi), s


def event_levels(c_lo, c_hi, keys):
    """The levels per event from the row levels ``c_lo``, ``c_hi`` (:func:`row_levels`): rows with the same ``keys`` (the same noise part) are one random variable;
    its event on each side has the smallest of their levels.  Returns ``(levels (T+1, e), event key
    per column)`` with the upper sides first, then the lower ones."""
    distinct = list(dict.fromkeys(keys))
    cols = {key: [r for r, k in enumerate(keys) if k == key] for key in distinct}
    up = np.stack([c_hi[:, cols[key]].min(axis=1) for key in distinct], axis=1)
    dn = np.stack([c_lo[:, cols[key]].min(axis=1) for key in distinct], axis=1)
    first = [cols[key][0] for key in distinct]
    return np.concatenate([up, dn], axis=1), first + first


def pair_terms(levels, rows, var_lo, var_hi, cov_lo):
    """``(a, b, rho, lower)`` per consecutive pair of steps (shape (T, e)) of the event columns ``levels``
    (column ``j`` a side of row ``rows[j]`` of the moments ``var_lo``, ``var_hi``, ``cov_lo``):
    the standardized thresholds rounded up (``c s_up / sqrt(var_lo)``), the correlation rounded down
    and the lower bound of ``P(A_k ∩ A_{k+1})`` (0 where a threshold is infinite or ``rho <= 0``)."""
    vl, vh, cv = var_lo[:, rows], var_hi[:, rows], cov_lo[:, rows]
    s_up = round_up(np.sqrt(vh))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        thr = round_up(round_up(levels * s_up) / round_down(np.sqrt(vl)))
        denom = np.where(cv[:-1] > 0, round_up(s_up[:-1] * s_up[1:]),
                         round_down(round_down(np.sqrt(vl[:-1])) * round_down(np.sqrt(vl[1:]))))
        rho = round_down(cv[:-1] / denom)
    a, b = thr[:-1], thr[1:]
    good = np.isfinite(a) & np.isfinite(b) & (vl[:-1] > 0) & (vl[1:] > 0) & np.isfinite(rho)
    rho = np.where(good, np.clip(rho, -1.0, 1.0), 0.0)
    pairs = np.zeros(a.shape)
    if good.any():
        pairs[good] = orthant_lower(a[good], b[good], rho[good])
    return a, b, rho, pairs


def _thresholds(levels, rows, mom):
    """Standardized thresholds rounded up, ``c s_up / sqrt(var_lo)``, per step and event column (inf where
    the variance has no positive lower bound or the level is infinite)."""
    vl, vh = mom.var_lo[:, rows], mom.var_hi[:, rows]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        thr = round_up(round_up(levels * round_up(np.sqrt(vh))) / round_down(np.sqrt(vl)))
    return np.where(np.isfinite(levels) & (vl > 0) & np.isfinite(thr), thr, np.inf)


def _rho(cov_lo, sl_a, su_a, sl_b, su_b):
    """A lower bound of the correlation from a lower bound of the covariance and bounds of both stds."""
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = round_down(cov_lo / round_up(su_a * su_b))
        neg = round_down(cov_lo / round_down(sl_a * sl_b))
    return np.where(cov_lo > 0, pos, np.where(np.isfinite(neg), neg, -1.0))


def tree_pairs(levels, rows, mom, plain) -> tuple:
    """:func:`tree_edges` without the edges' end points: ``(a, b, rho, lower)`` (``levels``, ``rows``, ``mom``,
    ``plain`` as there)."""
    return tree_edges(levels, rows, mom, plain)[:4]


def tree_edges(levels, rows, mom, plain) -> tuple:
    """The pair terms of a Hunter-Worsley tree over the events: ``(a, b, rho, lower)`` arrays, one per edge.

    The events are the finite entries of ``levels`` (shape (T+1, e); column ``j`` is the upper side of
    row ``rows[j]`` of the moments ``mom`` for ``j < e/2``, its lower side after).  Candidate edges: the
    same column at consecutive steps (correlation from ``mom.cov_lo``) and two columns of different
    rows at one step (from ``mom.cross_lo`` / ``cross_hi``; opposite sides flip the sign).  Each
    candidate's lower bound comes from :func:`~netbarrier.certificates.tube.orthant.orthant_lower`;
    those above ``PAIR_FLOOR`` times the tail sum ``plain`` enter a maximum-weight spanning forest
    (Kruskal), whose edges are returned: subtracting them is Hunter-Worsley for that forest.
    Returns ``(a, b, rho, lower, ends)``, ``ends`` a list of ``((k, j), (k', j'))`` event pairs.
    """
    T1, e = levels.shape
    half = e // 2
    thr = _thresholds(levels, rows, mom)
    vl, vh = mom.var_lo[:, rows], mom.var_hi[:, rows]
    sl, su = round_down(np.sqrt(vl)), round_up(np.sqrt(vh))
    cand = []  # (node a, node b, threshold a, threshold b, rho)
    if T1 >= 2:
        rho = _rho(mom.cov_lo[:-1][:, rows], sl[:-1], su[:-1], sl[1:], su[1:])
        for k, j in zip(*np.nonzero(np.isfinite(thr[:-1]) & np.isfinite(thr[1:]) & (rho > 0))):
            cand.append(((k, j), (k + 1, j), thr[k, j], thr[k + 1, j], rho[k, j]))
    if mom.cross_lo is not None:
        for j in range(e):
            for j2 in range(j + 1, e):
                ra, rb = rows[j], rows[j2]
                if ra == rb:
                    continue
                same = (j < half) == (j2 < half)
                cov = mom.cross_lo[:, ra, rb] if same else -mom.cross_hi[:, ra, rb]
                rho = _rho(cov, sl[:, j], su[:, j], sl[:, j2], su[:, j2])
                for k in np.nonzero(np.isfinite(thr[:, j]) & np.isfinite(thr[:, j2]) & (rho > 0))[0]:
                    cand.append(((k, j), (k, j2), thr[k, j], thr[k, j2], rho[k]))
    if not cand:
        return np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), []
    a = np.array([c[2] for c in cand])
    b = np.array([c[3] for c in cand])
    rho = np.clip(np.array([c[4] for c in cand]), -1.0, 1.0)
    low = orthant_lower(a, b, rho)
    parent = {}

    def find(x):
        while parent.get(x, x) != x:
            parent[x] = parent.get(parent[x], parent[x])
            x = parent[x]
        return x

    keep = []
    for idx in np.argsort(-low, kind="stable"):
        if low[idx] <= PAIR_FLOOR * plain:
            break
        ra, rb = find(cand[idx][0]), find(cand[idx][1])
        if ra != rb:
            parent[ra] = rb
            keep.append(idx)
    keep = np.array(keep, dtype=int)
    ends = [(tuple(int(x) for x in cand[i][0]), tuple(int(x) for x in cand[i][1])) for i in keep]
    return a[keep], b[keep], rho[keep], low[keep], ends


def union_bound(levels, rows, mom, hunter_worsley=True) -> tuple[float, float]:
    """``(sum of the tails, union bound)`` of the one-sided events ``levels`` (shape (T+1, e); column ``j`` a
    side of row ``rows[j]`` of the moments ``mom``): the union by Hunter-Worsley over the forest of
    :func:`tree_pairs`, or by the sum without ``hunter_worsley``."""
    tails = upper_tail(levels)
    plain = float(round_up(np.sum(tails) * (1 + 1e-15 * max(1, tails.size))))
    if not hunter_worsley:
        return plain, plain
    return plain, chain_union(tails.ravel(), tree_pairs(levels, rows, mom, plain)[3])


def union_tail(levels, rows, var_lo, var_hi, cov_lo, hunter_worsley=True) -> tuple[float, float]:
    """``(sum of the tails, union bound)`` of the one-sided events ``levels`` (shape (T+1, e); column ``j``
    is a side of row ``rows[j]`` of the moments ``var_lo``, ``var_hi``, ``cov_lo``).

    The union bound is Hunter-Worsley along each column's steps (``k``, ``k+1``) with the pair
    terms of :func:`pair_terms`; without ``hunter_worsley`` it is the sum.
    """
    tails = upper_tail(levels)
    plain = float(round_up(np.sum(tails) * (1 + 1e-15 * max(1, tails.size))))
    if not hunter_worsley or levels.shape[0] < 2:
        return plain, plain
    pairs = significant_pairs(pair_terms(levels, rows, var_lo, var_hi, cov_lo)[3], plain)
    return plain, chain_union(tails.ravel(), pairs.ravel())


def significant_pairs(pairs, plain):
    """The pair terms ``pairs`` worth subtracting: those above ``PAIR_FLOOR`` times the tail sum ``plain`` (the others
    are set to 0, which only weakens the bound; each kept one is validated in arb)."""
    return np.where(pairs > PAIR_FLOOR * plain, pairs, 0.0)


def validate_union(levels, rows, mom, plain, hunter_worsley=True) -> list:
    """Problems found by recomputing in ball arithmetic (python-flint ``arb``) every tail of the event columns
    ``levels`` (rows ``rows`` of the moments ``mom``) and every pair term that :func:`union_bound`
    subtracts with ``hunter_worsley`` (tail sum ``plain``): the float tails must lie above arb's upper
    ends, the pair terms below arb's lower ends (the same cells).  Empty when all hold."""
    from .orthant import orthant_lower_arb, upper_tail_arb

    problems = []
    tails = upper_tail(levels)
    for (k, e), c in np.ndenumerate(levels):
        if np.isfinite(c) and upper_tail_arb(float(min(c, 37.0))) > tails[k, e]:
            problems.append(f"tail at level {c} exceeds its float bound (arb)")
    if hunter_worsley:
        a, b, rho, low = tree_pairs(levels, rows, mom, plain)
        for t in range(low.size):
            if low[t] > orthant_lower_arb(float(a[t]), float(b[t]), float(rho[t])):
                problems.append(f"pair term {t} exceeds its arb lower bound")
    return problems
