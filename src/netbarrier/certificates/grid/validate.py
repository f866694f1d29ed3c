"""The independent check of a grid certificate (SPEC 2.5, SPEC 5): :func:`validate_grid`.

Nothing of the construction's float arithmetic is reused.  For a sample of rows (the cells that
meet ``I0`` and give the bound first, then random ones):

1. the mean's natural interval extension over the cell and ``W x W`` is recomputed in exact
   rationals (``fractions.Fraction``, no rounding; a non-polynomial mean's functions in ``arb`` at
   128 bits, :func:`~netbarrier.math.enclosure.enclose_exact`) and must lie inside the float enclosure;
2. the bounds of :data:`SAMPLED_ENTRIES` stored entries (the largest, then random ones) are recomputed at the float mean range's ends in ``arb`` ball
   arithmetic (python-flint, 128 bits; ``erfc`` with rigorous error bounds) for a Gaussian
   coordinate, in exact rationals for a uniform one: the stored lower bound must not exceed the
   recomputed minimum, the stored upper bound must not be below the recomputed maximum; the exit
   mass likewise;
3. the last Bellman step (``V_1 -> V_0``) is redone in exact rationals by the sorted greedy on the
   stored intervals (the exact optimum): the stored ``V_0`` must not be below it, the claimed bound
   must be the largest ``V_0`` over the cells that meet ``I0``, and ``V_0 = 1`` on the unsafe
   cells and ``FAIL``.

With factored transitions (SPEC 2.5.1, :mod:`.factored`): every marginal of a sampled row (each
window slab, the tail's upper bound, the exit's interval) is recomputed with rigorous rational
ends (exact for a uniform noise, the ends of ``arb`` balls for a Gaussian), every row's windows
and sums are checked, and a sampled ``V_0`` below the exact joint step must be at least the exact
nested step (the sorted greedy in rationals per level, :func:`exact_factored`).

On every row: ``sum p_lo <= 1 <= sum p_hi`` (float sums with their rounding error allowed for
in the unfavourable direction).  Finally the bounds of the refinement history must not increase
where the partition got finer (a coarser partition never gives a lower bound) beyond ``1e-9``
relative.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ...math.enclosure import enclose_exact
from ...math.expression import Expression
from .reach import effective_reach, exits_fail, value_chain

__all__ = ["SAMPLED_ROWS", "SAMPLED_ENTRIES", "FACTORED_EXACT_LIMIT", "exact_bellman", "exact_factored",
           "validate_grid"]

SAMPLED_ROWS = 24
SAMPLED_ENTRIES = 48
"""Per sampled row, the entries recomputed in ``arb``: the largest upper bounds and random ones."""
_PREC = 128


def _arb():
    from flint import arb, ctx, fmpq

    ctx.prec = _PREC
    return arb, fmpq


def _exact_power(lo: Fraction, hi: Fraction, e: int):
    ends = (lo ** e, hi ** e)
    if e % 2 == 0 and lo <= 0 <= hi:
        return Fraction(0), max(ends)
    return min(ends), max(ends)


def _exact_enclosure(q, box):
    """The natural interval extension of the rational polynomial ``q`` over ``box`` (exact ``Fraction`` ends)."""
    lo_sum, hi_sum = Fraction(0), Fraction(0)
    for exps, coef in q.terms.items():
        t_lo, t_hi = coef, coef
        for j, e in enumerate(exps):
            if e:
                p_lo, p_hi = _exact_power(box[j][0], box[j][1], e)
                products = (t_lo * p_lo, t_lo * p_hi, t_hi * p_lo, t_hi * p_hi)
                t_lo, t_hi = min(products), max(products)
        lo_sum, hi_sum = lo_sum + t_lo, hi_sum + t_hi
    return lo_sum, hi_sum


def _gaussian_p(arb, fmpq, variance: Fraction, a: Fraction, b: Fraction, mu: Fraction):
    """``P(a <= mu + s <= b)``, ``s ~ N(0, variance)``, as an ``arb`` ball; ``erfc`` of non-negative arguments
    only (no cancellation against 2)."""
    ball = lambda q: arb(fmpq(q.numerator, q.denominator))  # noqa: E731 (exact for dyadic rationals)
    sd = ball(variance).sqrt() * arb(2).sqrt()
    tail = lambda gap: (ball(gap) / sd).erfc() / 2  # noqa: E731  P(s > gap) for gap >= 0
    if a >= mu:
        return tail(a - mu) - tail(b - mu)
    if b <= mu:
        return tail(mu - b) - tail(mu - a)
    return 1 - tail(mu - a) - tail(b - mu)


def _uniform_p(noise, a: Fraction, b: Fraction, mu: Fraction) -> Fraction:
    overlap = min(b, mu + noise.upper) - max(a, mu + noise.lower)
    return max(overlap, Fraction(0)) / (noise.upper - noise.lower)


def _coordinate_range(arb, fmpq, noise, a, b, mu_lo, mu_hi):
    """Exact-or-ball ``(min, max)`` of ``P(a <= mu + s <= b)`` over ``mu`` in ``[mu_lo, mu_hi]`` (quasi-concave)."""
    a, b, mu_lo, mu_hi = (Fraction(float(v)) for v in (a, b, mu_lo, mu_hi))
    centre = (noise.lower + noise.upper) / 2 if not noise.gaussian else Fraction(0)
    star = (a + b) / 2 - centre
    peak = min(max(star, mu_lo), mu_hi)
    if noise.gaussian:
        p = lambda mu: _gaussian_p(arb, fmpq, noise.variance, a, b, mu)  # noqa: E731
        low = [p(mu_lo), p(mu_hi)]
        return min(float(v.lower()) for v in low), float(p(peak).upper())
    vals = [_uniform_p(noise, a, b, mu) for mu in (mu_lo, mu_hi)]
    return min(vals), _uniform_p(noise, a, b, peak)


def _point(x) -> Fraction:
    """The exact value of an ``arb`` point (an endpoint of a ball), or a ``Fraction`` as it is."""
    if isinstance(x, Fraction):
        return x
    mantissa, exponent = x.man_exp()
    return Fraction(int(mantissa)) * Fraction(2) ** int(exponent)


def _exact_range(arb, fmpq, noise, a, b, mu_lo, mu_hi) -> tuple[Fraction, Fraction]:
    """Rational ``(lo, hi)`` with ``lo <= P(a <= mu + s <= b) <= hi`` for every ``mu`` in ``[mu_lo, mu_hi]``: the
    ends of :func:`_coordinate_range`'s balls taken exactly (no rounding to floats)."""
    a, b, mu_lo, mu_hi = (Fraction(float(v)) for v in (a, b, mu_lo, mu_hi))
    if not noise.gaussian:
        centre = (noise.lower + noise.upper) / 2
        peak = min(max((a + b) / 2 - centre, mu_lo), mu_hi)
        return min(_uniform_p(noise, a, b, mu) for mu in (mu_lo, mu_hi)), _uniform_p(noise, a, b, peak)
    peak = min(max((a + b) / 2, mu_lo), mu_hi)
    p = lambda mu: _gaussian_p(arb, fmpq, noise.variance, a, b, mu)  # noqa: E731
    low = min(_point(p(mu).lower()) for mu in (mu_lo, mu_hi))
    return max(low, Fraction(0)), min(_point(p(peak).upper()), Fraction(1))


def _check_marginals_shape(m, slack_ulps: float = 2.0 ** -52) -> str | None:
    """The failure text of the structural checks of every row's marginals (windows inside the partition, the
    lower bounds summing to at most 1 and the upper ones to at least 1, float sums allowed for), or None."""
    shape = np.asarray(m.shape)[:, None]
    if np.any(m.first < 0) or np.any(m.length < 1) or np.any(m.first + m.length > shape):
        return "a marginal's window leaves the partition"
    if np.any(m.lower < 0) or np.any(m.width < 0) or np.any(m.tail < 0) or np.any(m.exit_lo < 0) \
            or np.any(m.exit_width < 0):
        return "a marginal has a negative bound"
    slack = (m.length + 4) * slack_ulps
    low = m.lower.sum(axis=2) + m.exit_lo
    high = low + m.width.sum(axis=2) + m.tail + m.exit_width
    if np.any(low > 1 + slack) or np.any(high < 1 - slack):
        return "a marginal's lower bounds sum above 1 or its upper bounds below 1"
    return None


def _check_marginals(model, chain, r, arb, fmpq) -> str | None:
    """The failure text of row ``r``'s marginals (SPEC 2.5.1) recomputed rigorously (exact rationals, the ends
    of ``arb`` balls): every window slab, the tail's upper bound, the exit's interval; or None."""
    m, cell = chain.marginals, chain.row_states[r]
    for d in range(model.dimension):
        edges, noise = chain.partition.edges[d], model.noise[d]
        mu = (chain.mean_lo[r, d], chain.mean_hi[r, d])
        first, L = int(m.first[d, r]), int(m.length[d, r])
        for k in range(L):
            lo, hi = _exact_range(arb, fmpq, noise, edges[first + k], edges[first + k + 1], *mu)
            stored_lo = Fraction(float(m.lower[d, r, k]))
            if stored_lo > lo or stored_lo + Fraction(float(m.width[d, r, k])) < hi:
                return (f"cell {cell}: the marginal of {model.coordinates[d]} on slab {first + k} does not enclose "
                        f"the recomputed [{float(lo):.6g}, {float(hi):.6g}]")
        tail = Fraction(0)
        if first > 0:
            tail += _exact_range(arb, fmpq, noise, model.lower[d], edges[first], *mu)[1]
        if first + L < edges.size - 1:
            tail += _exact_range(arb, fmpq, noise, edges[first + L], model.upper[d], *mu)[1]
        if Fraction(float(m.tail[d, r])) < tail:
            return f"cell {cell}: the marginal of {model.coordinates[d]} understates the mass outside its window"
        in_lo, in_hi = _exact_range(arb, fmpq, noise, model.lower[d], model.upper[d], *mu)
        exit_lo = Fraction(float(m.exit_lo[d, r]))
        if exit_lo > 1 - in_hi or exit_lo + Fraction(float(m.exit_width[d, r])) < 1 - in_lo:
            return f"cell {cell}: the marginal of {model.coordinates[d]} does not enclose the exit mass"
    return None


def _sampled_rows(chain, values, rng) -> np.ndarray:
    cells = chain.partition.cells
    v0 = values[:cells][chain.row_states]
    start = chain.initial[chain.row_states]
    worst = np.flatnonzero(start)[np.argsort(-v0[start])][:SAMPLED_ROWS // 2]
    rest = np.setdiff1d(np.arange(chain.row_states.size), worst)
    picked = rng.choice(rest, size=min(rest.size, SAMPLED_ROWS - worst.size), replace=False) if rest.size else rest
    return np.concatenate([worst, picked]).astype(int)


def _entries_to_check(chain, r, rng):
    start, stop = chain.rows.indptr[r], chain.rows.indptr[r + 1]
    ks = np.arange(start, stop)
    ks = ks[chain.rows.indices[ks] < chain.partition.cells]
    if ks.size <= SAMPLED_ENTRIES:
        return ks
    upper = chain.rows.lower[ks] + chain.rows.width[ks]
    top = ks[np.argsort(-upper)[:SAMPLED_ENTRIES // 2]]
    rest = np.setdiff1d(ks, top)
    return np.concatenate([top, rng.choice(rest, SAMPLED_ENTRIES - top.size, replace=False)])


def _check_mean(model, chain, r, bounds):
    """The failure text of row ``r``'s mean enclosure (check 1), or None."""
    lo, hi = bounds
    cell = chain.row_states[r]
    box = [(Fraction(float(lo[cell, d])), Fraction(float(hi[cell, d]))) for d in range(model.dimension)]
    box += [(Fraction(float(a)), Fraction(float(b))) for a, b in zip(model.w_lower, model.w_upper)] * 2
    for d, q in enumerate(model.mean):
        if isinstance(q, Expression):  # SPEC 2.5.3: exact rationals, the functions in arb at 128 bits
            exact = enclose_exact(q, box)
            if exact is None:
                return f"cell {cell}: the mean of coordinate {model.coordinates[d]} leaves a function's domain"
            m_lo, m_hi = exact
        else:
            m_lo, m_hi = _exact_enclosure(q, box)
        if Fraction(float(chain.mean_lo[r, d])) > m_lo or Fraction(float(chain.mean_hi[r, d])) < m_hi:
            return f"cell {cell}: the float mean enclosure of coordinate {model.coordinates[d]} misses the exact one"
    return None


def _check_row(model, chain, r, strict, arb, fmpq, bounds, rng):
    """The failure text of row ``r`` (checks 1 and 2; check 1 alone without joint rows), or None."""
    failure = _check_mean(model, chain, r, bounds)
    if failure or chain.rows is None:
        return failure
    cell = chain.row_states[r]
    shape, edges = chain.partition.shape, chain.partition.edges
    start, stop = chain.rows.indptr[r], chain.rows.indptr[r + 1]
    for k in _entries_to_check(chain, r, rng):
        col = chain.rows.indices[k]
        index = np.unravel_index(col, shape)
        p_min, p_max = 1.0, 1.0
        for d in range(model.dimension):
            s = index[d]
            c_min, c_max = _coordinate_range(arb, fmpq, model.noise[d], edges[d][s], edges[d][s + 1],
                                             chain.mean_lo[r, d], chain.mean_hi[r, d])
            p_min, p_max = p_min * float(c_min), p_max * float(c_max)
        stored_lo, stored_hi = chain.rows.lower[k], chain.rows.lower[k] + chain.rows.width[k]
        if stored_lo > p_min * (1 + 1e-13) or stored_hi < p_max * (1 - 1e-13):
            return (f"cell {cell} -> cell {col}: stored [{stored_lo:.6g}, {stored_hi:.6g}] does not enclose "
                    f"the recomputed [{p_min:.6g}, {p_max:.6g}]")
    inside_min, inside_max = 1.0, 1.0
    for d in range(model.dimension):
        c_min, c_max = _coordinate_range(arb, fmpq, model.noise[d], model.lower[d], model.upper[d],
                                         chain.mean_lo[r, d], chain.mean_hi[r, d])
        inside_min, inside_max = inside_min * float(c_min), inside_max * float(c_max)
    exit_col = chain.fail if strict else chain.stop
    k = start + int(np.flatnonzero(chain.rows.indices[start:stop] == exit_col)[0])
    exit_hi = chain.rows.lower[k] + chain.rows.width[k]
    if chain.rows.lower[k] > (1 - inside_max) + 1e-12 or exit_hi < (1 - inside_min) - 1e-12:
        return f"cell {cell}: the stored exit mass does not enclose the recomputed one"
    return None


def exact_bellman(rows, r, values) -> Fraction:
    """The exact optimum of the robust Bellman step of row ``r`` of ``rows`` at the next ``values`` (the sorted
    greedy in rationals, on the stored floats taken exactly)."""
    start, stop = rows.indptr[r], rows.indptr[r + 1]
    cols = rows.indices[start:stop]
    lo = [Fraction(float(v)) for v in rows.lower[start:stop]]
    width = [Fraction(float(v)) for v in rows.width[start:stop]]
    vals = [Fraction(float(values[c])) for c in cols]
    total = sum(l * v for l, v in zip(lo, vals))
    remaining = 1 - sum(lo)
    for j in sorted(range(len(cols)), key=lambda j: -vals[j]):
        if remaining <= 0:
            break
        q = min(width[j], remaining)
        total, remaining = total + q * vals[j], remaining - q
    return total + max(remaining, Fraction(0))  # unplaced mass (impossible for sound rows) counted as failure


def _greedy(lower, width, values) -> Fraction:
    """The exact one-dimensional robust step (the sorted greedy in rationals), at most 1; unplaced mass
    (impossible for sound intervals) counted as failure."""
    total = sum(l * v for l, v in zip(lower, values))
    remaining = 1 - sum(lower)
    for j in sorted(range(len(values)), key=lambda j: -values[j]):
        if remaining <= 0:
            break
        q = min(width[j], remaining)
        total, remaining = total + q * values[j], remaining - q
    return min(total + max(remaining, Fraction(0)), Fraction(1))


FACTORED_EXACT_LIMIT = 200_000
"""The largest window product (``prod_d L_d``) whose nested step the check redoes in rationals."""


def exact_factored(marginals, r, values) -> Fraction:
    """The exact nested maximum (SPEC 2.5.1) of row ``r`` of ``marginals`` at the next ``values``: the sorted
    greedy in rationals per level, the last coordinate first, on the stored floats taken exactly (each level
    capped at 1, as the true values are)."""
    m = marginals
    dims = len(m.shape)
    lengths = [int(m.length[d, r]) for d in range(dims)]
    stride = np.ones(dims, np.int64)
    for d in range(dims - 2, -1, -1):
        stride[d] = stride[d + 1] * m.shape[d + 1]
    index = np.indices(lengths).reshape(dims, -1)
    cols = sum((int(m.first[d, r]) + index[d]) * int(stride[d]) for d in range(dims))
    level = [Fraction(float(values[c])) for c in cols]
    exit_value = Fraction(1 if m.strict else 0)
    for d in range(dims - 1, -1, -1):
        L = lengths[d]
        lower = [Fraction(float(x)) for x in m.lower[d, r, :L]] + [Fraction(0), Fraction(float(m.exit_lo[d, r]))]
        width = [Fraction(float(x)) for x in m.width[d, r, :L]] + [Fraction(float(m.tail[d, r])),
                                                                  Fraction(float(m.exit_width[d, r]))]
        level = [_greedy(lower, width, level[o * L:(o + 1) * L] + [Fraction(1), exit_value])
                 for o in range(len(level) // L)]
    return level[0]


def validate_grid(model, chain, bound: float, first_values, next_values, options, history=(), rng=0) -> dict:
    """Check the grid certificate of ``model`` on the abstraction ``chain`` with the claimed ``bound``,
    the values ``V_0`` (``first_values``) and ``V_1`` (``next_values``) the iteration reached, under
    ``options`` (domain, T, inputs); ``history`` is the refinement's list of ``{cells, bound}`` and
    ``rng`` picks the random rows and entries.

    Where ``chain`` has marginals (SPEC 2.5.1), every row's are checked for shape and sums, the sampled
    rows' recomputed (:func:`_check_marginals`), and a sampled ``V_0`` below the exact joint step must be at
    least the exact nested step (:func:`exact_factored`): ``V_0 >= min(joint, factored)``, both exact.

    Returns ``{"passed", "failure", "rows_checked", "entries_checked", "bellman_checked", "marginals_checked",
    "factored_checked"}``.
    """
    rng = np.random.default_rng(rng)
    arb, fmpq = _arb()
    reach = effective_reach(model, options)
    strict = exits_fail(options, reach)
    rows, factored = chain.rows, getattr(chain, "marginals", None)
    report = {"passed": False, "failure": None, "rows_checked": 0, "entries_checked": 0, "bellman_checked": 0,
              "marginals_checked": 0, "factored_checked": 0}
    if rows is None and factored is None:
        report["failure"] = "the abstraction has neither joint rows nor marginals"
        return report
    if rows is not None:
        slack = (np.diff(rows.indptr) + 2) * 2.0 ** -52
        if np.any(rows.lower_sums() > 1 + slack) or np.any(rows.upper_sums() < 1 - slack):
            report["failure"] = "a row's lower bounds sum above 1 or its upper bounds below 1"
            return report
    if factored is not None:
        failure = _check_marginals_shape(factored)
        if tuple(factored.shape) != tuple(chain.partition.shape) or factored.rows != chain.row_states.size:
            failure = "the marginals do not match the partition"
        elif factored.strict != strict:
            failure = "the marginals' exit value is not the domain mode's"
        if failure:
            report["failure"] = failure
            return report
    failing = chain.input_violation if options.input_bounds else np.zeros(chain.partition.cells, bool)
    v0, v1 = np.asarray(first_values, float), np.asarray(next_values, float)
    vc = value_chain(chain, reach, options.input_bounds)  # the states and rows the values were iterated on
    if np.any(v0[:chain.partition.cells][chain.unsafe] < 1) or v0[chain.fail] < 1:
        report["failure"] = "an unsafe cell or the failure state has a value below 1"
        return report
    sample = _sampled_rows(chain, v0, rng)
    bounds = chain.partition.bounds()
    for r in sample:
        failure = _check_row(model, chain, int(r), strict, arb, fmpq, bounds, rng)
        if failure:
            report["failure"] = failure
            return report
        if factored is not None:
            failure = _check_marginals(model, chain, int(r), arb, fmpq)
            if failure:
                report["failure"] = failure
                return report
            report["marginals_checked"] += 1
        report["rows_checked"] += 1
        if rows is not None:
            report["entries_checked"] += int(min(SAMPLED_ENTRIES, rows.indptr[r + 1] - rows.indptr[r]))
        cell = chain.row_states[r]
        # each copy of the abstraction's row in the iterated chain: safety one, a network's reach-avoid two
        # (joint step only), a single system's reach-avoid one or none (a target cell is absorbing at 0)
        for q in np.flatnonzero(vc.base_rows == r).tolist():
            state = int(vc.row_states[q])
            if failing[cell]:
                if v0[state] < 1:
                    report["failure"] = f"cell {cell}: an input may leave U there, yet its value is below 1"
                    return report
                continue
            stored = Fraction(float(v0[state]))
            if vc.rows is None or stored < exact_bellman(vc.rows, q, v1):  # then the factored step must hold it
                if reach == "network" or factored is None \
                        or np.prod(factored.length[:, r], dtype=float) > FACTORED_EXACT_LIMIT \
                        or stored < exact_factored(factored, int(r), v1):
                    report["failure"] = f"cell {cell}: the value iteration is below the exact Bellman step"
                    return report
                report["factored_checked"] += 1
            report["bellman_checked"] += 1
    start = v0[vc.starts]
    if start.size and float(start.max()) > bound:
        report["failure"] = f"the claimed bound {bound!r} is below the recomputed {float(start.max())!r}"
        return report
    # the value iteration's padding (module value) grows with the row lengths: allowed for, as it is sound
    longest = np.diff(rows.indptr).max() if rows is not None else 0
    if factored is not None:  # each of the nested levels pads its own step
        longest = max(longest, len(factored.shape) * (factored.lower.shape[2] + 4))
    padding = 16.0 * (longest + 2) * 2.0 ** -53 * options.horizon
    for earlier, later in zip(history, history[1:]):
        if earlier.get("factored_only", False) != later.get("factored_only", False):
            continue  # the joint rows' step may be the lower one on the coarser partition: no order between them
        if later["cells"] > earlier["cells"] and earlier["bound"] < later["bound"] * (1 - 1e-9) - padding:
            report["failure"] = (f"a coarser partition ({earlier['cells']} cells) gave a lower bound "
                                 f"{earlier['bound']:.6g} than a finer one ({later['cells']} cells, "
                                 f"{later['bound']:.6g})")
            return report
    report["passed"] = True
    return report
