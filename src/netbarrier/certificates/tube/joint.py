"""The network tube's joint bound (issue 21): one union over every instance's events, for small networks.

The per-cone path (:mod:`~netbarrier.certificates.tube.whole`) bounds each instance by its own worst
start and sums: ``sum_i sup_{z_0} P(∪ A_i)``.  In a strongly coupled ring or chain the instances'
worst starts conflict (a neighbour's worst start for one vehicle is not its own), so for a network
of at most :data:`JOINT_MAX_INSTANCES` instances the whole network is assembled as one affine
Gaussian system with every instance's rows, and the bound is

.. math::  P(\\text{failure}) \\le \\sup_{z_0 \\in I_0}\\ \\sum_e \\bar\\Phi\\big(c_e(z_0)\\big)
           \\;-\\; \\sum_{(e, e') \\in F} \\underline{P}\\big(A_e \\cap A_{e'}\\big),
           \\qquad c_e(z_0) = c_e + \\sum_p \\lambda_p \\cdot d_{e,p}

over every instance's events ``e`` (row, step, side).  **Levels.**  Each event's level at the start
``z_0`` is its worst level ``c_e`` (:func:`~netbarrier.certificates.tube.levels.row_levels`) plus, per
``I0`` polygon ``p`` with ``z_0``'s part written as the convex combination ``lambda_p`` of its
vertices, the vertices' deficits ``d_{e,p,v} = (max_u W_e u - W_e v) / s_e >= 0`` (``W_e = ±omega
A^k``, exact rationals rounded down): the mean is affine in ``z_0``, so the row stays inside its
limits outside ``A_e(z_0) = {N_e > c_e(z_0) s_e}``.  **The supremum.**  ``Phi-bar`` is convex on
``[0, inf)`` and ``c_e`` affine in the ``lambda``'s, so the sum is convex and its supremum is at a
vertex choice; a branch and bound over the polygons' vertices finds it: a node (some polygons'
vertices fixed) is bounded by each event's secant over its level range (a slope rounded down from
the convex tail's chord), minimised over the free polygons separably (:func:`node_bound`); nodes
below the best leaf are pruned, and after :data:`NODE_BUDGET` nodes the open ones count with their
bound (always an upper bound).  **Pairs.**  Hunter-Worsley's forest (any events, Hunter 1976) is
taken over every instance's events, so it may join two instances' rows at one step (their
covariance from the joint impulse responses) besides a row's consecutive steps, with every
threshold at the event's best level ``c_e + sum_p max_v d_{e,p,v}`` (rounded up), where the pair
lower bound holds for every start.

Validation (:func:`validate_joint`): the joint moments in exact rationals
(:func:`~netbarrier.certificates.tube.moments.check_moments`, every cross-instance covariance
included), every pair term's thresholds and correlation against the exact variances and covariances
(rational inequalities) and its orthant term in arb, the forest, the branch and bound's terminal
nodes cover every vertex choice (a prefix-free set of the right size), and the largest terminal
bounds plus a seeded sample recomputed in arb.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ...errors import ModelError
from ...math.intervals import round_down, round_up
from .levels import event_levels, row_levels, row_limits, tree_edges
from .moments import SCALE_LOW, _ints, _sparse_columns, _sparse_dot, exact_moments, float_moments, check_moments
from .levels import MAX_LEVEL, orthant_lower_arb, upper_tail

__all__ = ["JOINT_MAX_INSTANCES", "NODE_BUDGET", "joint_events", "branch_and_bound", "node_bound",
           "solve_joint", "validate_joint", "validate_pairs"]

JOINT_MAX_INSTANCES = 8
"""Networks of at most this many instances get the joint bound beside the per-cone one."""

NODE_BUDGET = 30_000
"""Branch-and-bound nodes expanded at most; the open ones then count with their bound."""

_ACTIVE = 1e-9
_PAD = 1e-12


# ------------------------------------------------------------------ events
def joint_events(network, nodes, keys, mom, domain, input_bounds, state_exits):
    """``(levels, cols, groups, s, failure)`` of the joint system of ``network``: every instance's rows' worst levels
    (:func:`~.levels.row_levels` with each instance's own limits, for the moments ``mom`` of the rows
    ``nodes`` with noise-part ``keys`` from :func:`~.whole.joint_system`, ``domain``, ``input_bounds``,
    ``state_exits``), merged per instance and noise part (:func:`~.levels.event_levels`); ``groups``
    the rows of each event column, ``s`` the rows' standard deviations; ``failure`` a message or None."""
    parts, off = [], 0
    for t, rows in nodes:
        sl = slice(off, off + len(rows))
        off += len(rows)
        sub = network.instances[t].subsystem
        lim = row_limits(sub, [r[0] for r in rows], [r[1] for r in rows], mom.mean_lo[:, sl], mom.mean_hi[:, sl],
                         mom.var_hi[:, sl], domain, input_bounds, state_exits)
        parts.append(row_levels(mom.mean_lo[:, sl], mom.mean_hi[:, sl], mom.var_hi[:, sl], *lim))
    c_lo, c_hi, s = (np.concatenate([p[i] for p in parts], axis=1) for i in range(3))
    if (c_lo < 0).any() or (c_hi < 0).any():
        return None, None, None, s, "a mean range of the joint system crosses a limit"
    levels, cols = event_levels(c_lo, c_hi, keys)
    rows_of = {key: [r for r, k in enumerate(keys) if k == key] for key in dict.fromkeys(keys)}
    groups = [rows_of[keys[c]] for c in cols]
    return levels, cols, groups, s, None


def _down(x: Fraction) -> float:
    if x > 10 ** 300:
        return 1e300
    f = float(x)
    return float(np.nextafter(f, -np.inf)) if Fraction(f) > x else f


def _row_powers(model, T):
    """Exact ``omega A^k`` for ``k = 0..T``: a list of ``(integer array (q, m), denominator)``."""
    A, dA = _ints(model.A)
    cols = _sparse_columns(A)
    W, dW = _ints(model.omega)
    out = [(W, dW)]
    for _ in range(T):
        W, dW = _sparse_dot(W, cols), dW * dA
        out.append((W, dW))
    return out


def deficits(model, levels, groups, s, T):
    """``(events, D)``: the finite events ``(k, j)`` of ``levels`` (shape (T+1, e), column ``j`` of the rows
    ``groups[j]``, upper sides first) whose rows have noise (``s``, the float standard deviations), and per
    polygon of ``model``'s ``I0`` (events from ``MAX_LEVEL`` on are left out: their tails count at that level) the level deficits ``D[p]`` (shape (E, vertices)), exact rationals
    rounded down: the smallest over the event's rows of ``(max_u W u - W v) / s``."""
    half = levels.shape[1] // 2
    powers = _row_powers(model, T)
    events = [(int(k), int(j)) for k, j in np.argwhere(np.isfinite(levels) & (levels < MAX_LEVEL))
              if all(s[k, r] > 0 for r in groups[j])]
    D = []
    for coords, verts in model.polygons:
        vs = [tuple(Fraction(x) for x in v) + (Fraction(0),) * (2 - len(v)) for v in verts]
        cs = tuple(coords) + (coords[0],) * (2 - len(coords))
        table = np.zeros((len(events), len(vs)))
        for e, (k, j) in enumerate(events):
            W, dW = powers[k]
            best = None
            for r in groups[j]:
                sign = 1 if j < half else -1
                val = [sign * Fraction(int(W[r, cs[0]]) * v[0] + int(W[r, cs[1]]) * v[1]) / dW for v in vs]
                top, sr = max(val), Fraction(float(s[k, r]))
                d = [(top - x) / sr for x in val]
                best = d if best is None else [min(a, b) for a, b in zip(best, d)]
            table[e] = [_down(x) for x in best]
        D.append(table)
    return events, D


# ------------------------------------------------------------------ the supremum
def lower_tail(c) -> np.ndarray:
    """A lower bound of ``P(Z > c)`` (elementwise, rounded down ``1e-12`` relative; 0 from ``MAX_LEVEL`` on)."""
    from scipy.special import erfc

    c = np.asarray(c, float)
    with np.errstate(invalid="ignore"):
        val = round_down(0.5 * erfc(np.minimum(c, MAX_LEVEL) / np.sqrt(2.0)) * (1 - _PAD))
    return np.where(c >= MAX_LEVEL, 0.0, np.maximum(val, 0.0))


def node_bound(lo, hi, Dfree) -> float:
    """A rigorous upper bound of ``max sum_e P(Z > c_e)`` over the node: levels ``c_e = lo_e + sum_p D_p[e, v_p]``
    (``lo`` rounded down) with ``v_p`` any vertex of each free polygon ``p`` (``Dfree``, shape (P, E, V)) and
    every level below ``hi``.

    .. math::  \\bar\\Phi(c) \\le \\bar\\Phi(\\ell) - \\sigma (c - \\ell),\\qquad
               0 \\le \\sigma \\le \\frac{\\bar\\Phi(\\ell) - \\bar\\Phi(h)}{h - \\ell}
               \\quad (\\ell \\le c \\le h,\\ \\bar\\Phi \\text{ convex on } [0, \\infty))

    so the node's sum is at most ``sum_e Phi-bar(lo_e) - sum_p min_v sum_e sigma_e D_p[e, v]``.
    """
    q_up = float(np.sum(upper_tail(lo))) * (1 + _PAD)
    if Dfree.shape[0] == 0:
        return float(round_up(q_up))
    gap = round_up(hi - lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = round_down(round_down(lower_tail(lo) - upper_tail(hi)) / gap)
    slope = np.where((gap > 0) & np.isfinite(slope), np.maximum(slope, 0.0), 0.0)
    red = float(np.einsum("e,pev->pv", slope, Dfree).min(axis=1).sum()) * (1 - _PAD)
    return float(round_up(q_up - red))


def _prepare(cmin, D):
    """Active events, the polygons in order of impact, their deficits stacked (P, E, V), the suffix maxima."""
    q0 = upper_tail(cmin)
    active = (q0 > _ACTIVE * float(q0.sum())) & (cmin < MAX_LEVEL)
    const = float(round_up(float(np.sum(q0[~active])) * (1 + _PAD)))
    order = sorted(range(len(D)), key=lambda p: -float((q0[active] * D[p][active].max(axis=1)).sum()))
    V = max(d.shape[1] for d in D)
    stack = np.stack([np.concatenate([D[p][active], np.repeat(D[p][active][:, :1], V - D[p].shape[1], axis=1)],
                                     axis=1) for p in order])
    suffix = np.zeros((len(D) + 1, int(active.sum())))
    for i in range(len(D) - 1, -1, -1):
        suffix[i] = round_up(suffix[i + 1] + stack[i].max(axis=1))
    return active, const, order, stack, suffix


def branch_and_bound(cmin, D, budget=NODE_BUDGET):
    """``(bound, terminals, info)``: an upper bound of ``max over vertex choices of sum_e P(Z > cmin_e + sum_p
    D[p][e, v_p])`` (``cmin``: the worst levels, ``D``: :func:`deficits`) by depth-first branch and bound with
    :func:`node_bound`, at most ``budget`` nodes expanded.  ``terminals`` lists ``(prefix, bound)``, a
    prefix being the vertex indices of the first polygons in ``info["order"]``."""
    active, const, order, stack, suffix = _prepare(np.asarray(cmin, float), D)
    sizes = [D[p].shape[1] for p in order]
    P = len(order)
    todo, terminals, best, expanded = [((), np.asarray(cmin, float)[active])], [], 0.0, 0
    while todo:
        prefix, lo = todo.pop()
        d = len(prefix)
        ub = node_bound(lo, round_up(lo + suffix[d]), stack[d:])
        if d == P or ub <= best or expanded >= budget:
            terminals.append((prefix, ub))
            best = max(best, ub) if d == P else best
            continue
        expanded += 1
        kids = [(prefix + (v,), round_down(lo + stack[d][:, v])) for v in range(sizes[d])]
        kids.sort(key=lambda kv: float(np.sum(upper_tail(kv[1]))))
        todo += kids
    top = max((b for _, b in terminals), default=0.0)
    bound = float(round_up((top + const) * (1 + _PAD)))
    return bound, terminals, {"order": order, "sizes": sizes, "expanded": expanded, "active": active,
                              "const": const, "terminals": len(terminals), "budget_hit": expanded >= budget}


# ------------------------------------------------------------------ solve
def _best_levels(levels, events, cmin, D):
    """``levels`` with every event at its best level ``cmin + sum_p max_v D[p]`` (rounded up)."""
    best = np.asarray(cmin, float).copy()
    for d in D:
        best = round_up(best + d.max(axis=1))
    out = np.where(levels < MAX_LEVEL, levels, np.inf)  # no pair terms beyond (they would be 0)
    for e, (k, j) in enumerate(events):
        out[k, j] = best[e]
    return out


def solve_joint(network, system, T, domain, input_bounds, state_exits=True, budget=NODE_BUDGET) -> dict:
    """The joint bound of ``network`` (see the module): a dict with ``bound`` (None with ``failure``), ``sum``
    (the supremum of the tails), ``pairs`` (``(a, b, rho, lower, ends)`` of the forest), the branch and
    bound's ``terminals`` and ``info`` and what the validation needs.  ``system``: ``(nodes, keys, model)`` of
    :func:`~.whole.joint_system`; ``T``, ``domain``, ``input_bounds``, ``state_exits`` as in
    :func:`~.whole.certify_whole_network_tube`; ``budget``: nodes expanded at most."""
    nodes, keys, model = system
    mom = float_moments(model, T)
    levels, cols, groups, s, failure = joint_events(network, nodes, keys, mom, domain, input_bounds, state_exits)
    if failure:
        return {"bound": None, "failure": failure}
    events, D = deficits(model, levels, groups, s, T)
    cmin = np.array([levels[k, j] for k, j in events])
    if not events:
        return {"bound": 0.0, "sum": 0.0, "failure": None, "model": model, "mom": mom, "events": events,
                "pairs": (np.zeros(0),) * 4 + ([],), "terminals": [((), 0.0)], "info": {"sizes": [], "order": []},
                "cmin": cmin, "D": D, "levels_max": levels, "cols": cols, "far": 0.0}
    total, terminals, info = branch_and_bound(cmin, D, budget)
    far = levels[np.isfinite(levels) & (levels >= MAX_LEVEL)]
    far = float(round_up(float(np.sum(upper_tail(far))) * (1 + _PAD)))
    total = float(round_up(total + far))
    levels_max = _best_levels(levels, events, cmin, D)
    pairs = tree_edges(levels_max, cols, mom, total)
    low = float(np.sum(pairs[3])) * (1 - 1e-15 * max(1, pairs[3].size))
    bound = float(min(1.0, round_up(total - low)))
    return {"bound": bound, "sum": total, "failure": None, "model": model, "mom": mom, "events": events,
            "cmin": cmin, "D": D, "terminals": terminals, "info": info, "levels_max": levels_max, "cols": cols,
            "pairs": pairs, "instances": len(network), "far": far}


# ------------------------------------------------------------------ validation
def _forest(ends):
    """Whether the edges ``ends`` form a forest (union-find)."""
    parent = {}

    def find(x):
        while parent.get(x, x) != x:
            x = parent[x]
        return x

    for u, v in ends:
        ru, rv = find(u), find(v)
        if ru == rv:
            return False
        parent[ru] = rv
    return True


def _pair_covariance(ex, cols, half, u, v):
    """A lower bound of the signed covariance of the events ``u``, ``v`` (exact rationals; None: no such edge)."""
    low2 = Fraction(SCALE_LOW) ** 2
    (k, j), (k2, j2) = u, v
    if k2 == k + 1 and j2 == j:
        x = ex["gg"][k][cols[j]]
        return min(x, x * low2)
    if k2 == k and cols[j] != cols[j2]:
        x = ex["cross"][k][cols[j], cols[j2]]
        return min(x, x * low2) if (j < half) == (j2 < half) else -max(x, x * low2)
    return None


def validate_pairs(levels, cols, mom, pairs, ex) -> list:
    """Problems of the Hunter-Worsley ``pairs`` (``(a, b, rho, lower, ends)``) over the events ``levels``
    (columns ``cols`` of the moments ``mom``), against the exact moments ``ex``
    (:func:`~.moments.exact_moments`): a forest of known edges (a row's consecutive steps, two rows at
    one step, of any instances), each threshold at least ``c s / sigma`` and each correlation at most
    ``cov / (sigma sigma')`` (rational inequalities with ``sigma^2 <= `` the exact variance), each term
    below its arb lower bound.  Empty when all hold."""
    a, b, rho, low, ends = pairs
    half, low2 = levels.shape[1] // 2, Fraction(SCALE_LOW) ** 2
    problems = [] if _forest(ends) else ["the Hunter-Worsley edges are not a forest"]
    s_up = round_up(np.sqrt(mom.var_hi))
    for t, (u, v) in enumerate(ends):
        cov = _pair_covariance(ex, cols, half, u, v)
        var = [ex["g2"][k][cols[j]] for k, j in (u, v)]
        if cov is None or not all(np.isfinite(levels[k, j]) for k, j in (u, v)):
            problems.append(f"pair {t}: not an edge between two events")
            continue
        for thr, (k, j), g2 in ((a[t], u, var[0]), (b[t], v, var[1])):
            need = Fraction(float(levels[k, j])) * Fraction(float(s_up[k, cols[j]]))
            if thr < 0 or Fraction(float(thr)) ** 2 * g2 * low2 < need ** 2:
                problems.append(f"pair {t}: threshold {thr} below the event's standardized level")
        r = Fraction(float(rho[t]))
        if low[t] > 0 and (r <= 0 or cov <= 0 or r * r * var[0] * var[1] > cov * cov):
            problems.append(f"pair {t}: correlation {rho[t]} above the exact one")
        if low[t] > orthant_lower_arb(float(a[t]), float(b[t]), float(rho[t])):
            problems.append(f"pair {t}: term {low[t]} exceeds its arb lower bound")
    return problems


def _cover(terminals, sizes):
    """Whether the terminal prefixes partition every vertex choice (prefix-free, with all leaves counted)."""
    prefixes = {p for p, _ in terminals}
    if len(prefixes) != len(terminals) or any(p[:i] in prefixes for p in prefixes for i in range(len(p))):
        return False
    if any(len(p) > len(sizes) or any(not 0 <= v < n for v, n in zip(p, sizes)) for p in prefixes):
        return False
    total = 1
    for n in sizes:
        total *= n
    counted = 0
    for p in prefixes:
        rest = 1
        for n in sizes[len(p):]:
            rest *= n
        counted += rest
    return counted == total


def node_bound_arb(lo, hi, Dfree) -> float:
    """:func:`node_bound` (``lo``, ``hi``, ``Dfree`` as there) in ball arithmetic with the exact chord slope: the
    upper end of its value (a float rounded up)."""
    from flint import arb, ctx

    ctx.prec = 80
    two = arb(2).sqrt()

    def q(c):
        return (arb(float(c)) / two).erfc() / 2

    total = sum((q(c) for c in lo), arb(0))
    slope = []
    for l, h in zip(lo, hi):
        sl = (q(l) - q(h)) / (arb(float(h)) - arb(float(l))) if h > l else arb(0)
        slope.append(max(float(round_down(float(sl.mid() - sl.rad()))), 0.0))
    red = arb(0)
    for p in range(Dfree.shape[0]):
        sums = [sum((arb(slope[e]) * arb(float(Dfree[p, e, v])) for e in range(len(lo)) if slope[e] > 0), arb(0))
                for v in range(Dfree.shape[2])]
        red += arb(min(float(round_down(float(x.mid() - x.rad()))) for x in sums))
    val = total - red
    return float(round_up(float(val.mid() + val.rad())))


def _terminal_lo(cmin, stack, prefix):
    lo = cmin
    for d, v in enumerate(prefix):
        lo = round_down(lo + stack[d][:, v])
    return lo


def validate_joint(sol, T, spots=12, rng=0) -> list:
    """Problems found by the independent checks of the joint bound ``sol`` (:func:`solve_joint`) over ``T``
    steps (see the module): exact moments, the pair terms (:func:`validate_pairs`), the cover of the
    branch and bound, every terminal bound recomputed (floats) and the ``spots`` largest plus ``spots``
    sampled (seed ``rng``) in arb (:func:`node_bound_arb`), and the final sum.  Empty when all hold."""
    model, mom = sol["model"], sol["mom"]
    ex = exact_moments(model, T)
    problems = check_moments(model, mom, T, exact=ex)
    problems += validate_pairs(sol["levels_max"], sol["cols"], mom, sol["pairs"], ex)
    if not sol["events"]:
        return problems
    info, terms = sol["info"], sol["terminals"]
    if not _cover(terms, info["sizes"]):
        problems.append("the branch and bound's terminal nodes do not cover every vertex choice")
    active, const, order, stack, suffix = _prepare(sol["cmin"], sol["D"])
    cmin = sol["cmin"][active]
    bounds = [node_bound(lo, round_up(lo + suffix[len(p)]), stack[len(p):])
              for p, lo in ((p, _terminal_lo(cmin, stack, p)) for p, _ in terms)]
    if any(claim < b for (_, claim), b in zip(terms, bounds)):
        problems.append("a terminal node's claimed bound is below its recomputation")
    pick = set(np.argsort([-c for _, c in terms])[:spots].tolist())
    pick |= set(np.random.default_rng(rng).choice(len(terms), size=min(spots, len(terms)), replace=False).tolist())
    for i in sorted(pick):
        p, claim = terms[i]
        lo = _terminal_lo(cmin, stack, p)
        if claim < node_bound_arb(lo, round_up(lo + suffix[len(p)]), stack[len(p):]):
            problems.append(f"terminal node {p}: bound {claim} below its arb recomputation")
    top = max(c for _, c in terms)
    need = Fraction(top) + Fraction(const) + Fraction(sol["far"]) - sum((Fraction(float(x)) for x in sol["pairs"][3]), Fraction(0))
    if Fraction(sol["bound"]) < need and sol["bound"] < 1.0:
        problems.append(f"the joint bound {sol['bound']} is below its terminals and pairs")
    return problems
