"""Rigorous enclosures of an :class:`~netbarrier.math.expression.Expression` over boxes (SPEC 2.5.3).

Two independent implementations of the same natural interval extension:

* :func:`enclose` -- vectorised over ``M`` boxes: sums, products, quotients and integer powers in
  float interval arithmetic rounded outward (``np.nextafter``, :mod:`netbarrier.math.intervals`),
  every elementary function evaluated at the interval's ends in python-flint ``arb`` balls (each
  distinct end once), the ball's ends rounded outward to floats; never a float evaluation.
* :func:`enclose_exact` -- one box: exact ``Fraction`` arithmetic, the functions in ``arb`` at
  128 bits, ball ends taken exactly.  The grid's validation recomputes sampled cells with it.

Rules per function: ``exp, log, sqrt, tanh, atan`` and a real power are monotone (ends); ``sin``
and ``cos`` take ``-1`` / ``1`` when the interval may hold a minimum / maximum point (an
integer ``k`` with ``phase + 2 k pi`` inside, decided with rigorous balls, erring towards "may");
``tan`` is monotone between its poles and unbounded when the interval may hold one; ``abs``,
``min``, ``max`` are exact; ``piecewise(c, a, b)`` is ``a``'s enclosure where ``c >= 0`` on the
box, ``b``'s where ``c < 0``, else the hull of both.  A box outside a function's domain (``log``
of an interval reaching 0, ``sqrt`` or a real power of one reaching below 0, ``tan`` across a
pole, a quotient by an interval holding 0) gives ``nan``; :func:`domain_violation` names the
offending sub-expression.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from .expression import Expression, _show
from .intervals import enclose_rational, interval_multiply, interval_power, round_down, round_up

__all__ = ["enclose", "enclose_exact", "domain_violation", "centred_form_applies", "enclose_on_subdivision"]

_PREC = 128
_MONOTONE = ("exp", "log", "sqrt", "tanh", "atan")
# (phase of the maximum, phase of the minimum) in units of pi, period 2 pi
_PHASES = {"sin": (Fraction(1, 2), Fraction(-1, 2)), "cos": (Fraction(0), Fraction(1))}


def _flint():
    from flint import arb, ctx, fmpq

    ctx.prec = _PREC
    return arb, fmpq


def _ball_fn(name, arb):
    if name == "rpow":
        return None
    return {"sin": arb.sin, "cos": arb.cos, "tan": arb.tan, "exp": arb.exp, "log": arb.log, "sqrt": arb.sqrt,
            "tanh": arb.tanh, "atan": arb.atan}[name]


def _in_domain(name, lo, hi):
    """Where ``[lo, hi]`` lies inside the domain of ``name`` (elementwise)."""
    if name == "log":
        return lo > 0
    if name == "sqrt":
        return lo >= 0
    return np.isfinite(lo) & np.isfinite(hi) if name in ("sin", "cos", "tan") else ~(np.isnan(lo) | np.isnan(hi))


def _arb_values(values, fn, arb):
    """Outward float ends ``(lo, hi)`` of the ball ``fn(arb(v))`` for each float ``v`` (each distinct value once)."""
    values = np.asarray(values, float)
    uniq, inverse = np.unique(values, return_inverse=True)
    lo, hi = np.full(uniq.size, np.nan), np.full(uniq.size, np.nan)
    for k, v in enumerate(uniq.tolist()):
        if not math.isfinite(v):
            continue
        ball = fn(arb(v))
        if ball.is_finite():
            lo[k], hi[k] = float(ball.lower()), float(ball.upper())
    return round_down(lo)[inverse].reshape(values.shape), round_up(hi)[inverse].reshape(values.shape)


def _extremum_possible(lo, hi, phase: Fraction, period: Fraction, arb):
    """Where ``[lo, hi]`` may hold a point ``(phase + k period) pi`` (elementwise, erring towards True)."""
    pi = arb.pi()
    shift = arb(phase.numerator) / phase.denominator * pi
    width = arb(period.numerator) / period.denominator * pi
    first = _arb_values(lo, lambda x: (x - shift) / width, arb)[0]   # lower end of t(lo)
    last = _arb_values(hi, lambda x: (x - shift) / width, arb)[1]    # upper end of t(hi)
    with np.errstate(invalid="ignore"):
        return ~(np.ceil(first) > np.floor(last))


def _float_call(name, args, arb):
    if name == "abs":
        lo, hi = args[0]
        return (np.where(lo >= 0, lo, np.where(hi <= 0, -hi, 0.0)),
                np.where(lo >= 0, hi, np.where(hi <= 0, -lo, np.maximum(-lo, hi))))
    if name in ("min", "max"):
        pick = np.minimum if name == "min" else np.maximum
        lo, hi = args[0]
        for a_lo, a_hi in args[1:]:
            lo, hi = pick(lo, a_lo), pick(hi, a_hi)
        return lo, hi
    if name == "piecewise":
        (c_lo, c_hi), (a_lo, a_hi), (b_lo, b_hi) = args
        shape = np.broadcast(c_lo, c_hi, a_lo, a_hi, b_lo, b_hi).shape
        lo = np.where(c_lo >= 0, a_lo, np.where(c_hi < 0, b_lo, np.minimum(a_lo, b_lo)))
        hi = np.where(c_lo >= 0, a_hi, np.where(c_hi < 0, b_hi, np.maximum(a_hi, b_hi)))
        bad = np.isnan(c_lo) | np.isnan(c_hi)
        return np.broadcast_to(np.where(bad, np.nan, lo), shape), np.broadcast_to(np.where(bad, np.nan, hi), shape)
    lo, hi = (np.asarray(v, float) for v in np.broadcast_arrays(*args[0]))
    ok = _in_domain(name, lo, hi)
    fn = _ball_fn(name, arb)
    if name in _MONOTONE:
        out_lo, out_hi = _arb_values(lo, fn, arb)[0], _arb_values(hi, fn, arb)[1]
    elif name == "tan":
        ok &= ~_extremum_possible(lo, hi, Fraction(1, 2), Fraction(1), arb)
        out_lo, out_hi = _arb_values(lo, fn, arb)[0], _arb_values(hi, fn, arb)[1]
    else:
        a_lo, a_hi = _arb_values(lo, fn, arb)
        b_lo, b_hi = _arb_values(hi, fn, arb)
        top, bottom = _PHASES[name]
        out_hi = np.where(_extremum_possible(lo, hi, top, Fraction(2), arb), 1.0, np.maximum(a_hi, b_hi))
        out_lo = np.where(_extremum_possible(lo, hi, bottom, Fraction(2), arb), -1.0, np.minimum(a_lo, b_lo))
        out_lo, out_hi = np.maximum(out_lo, -1.0), np.minimum(out_hi, 1.0)
    return np.where(ok, out_lo, np.nan), np.where(ok, out_hi, np.nan)


def _rpow_float(lo, hi, p: float, arb):
    exponent = arb(p)  # the float p, exactly
    fn = lambda x: x ** exponent  # noqa: E731  (monotone in x >= 0: increasing for p > 0, else decreasing)
    ok = lo >= 0 if p > 0 else lo > 0
    f_lo, f_hi = _arb_values(np.maximum(lo, 0.0), fn, arb)
    g_lo, g_hi = _arb_values(np.maximum(hi, 0.0), fn, arb)
    out_lo, out_hi = (f_lo, g_hi) if p > 0 else (g_lo, f_hi)
    return np.where(ok, np.maximum(out_lo, 0.0), np.nan), np.where(ok, out_hi, np.nan)


def _enc(node, lo, hi, memo, arb):
    key = id(node)
    if key in memo:
        return memo[key][1]
    op = node[0]
    if op == "const":
        value = (node[1], node[1])
    elif op == "rconst":
        value = enclose_rational(node[1])
    elif op == "var":
        value = (lo[:, node[1]], hi[:, node[1]])
    elif op == "add":
        (a, b), (c, d) = _enc(node[1], lo, hi, memo, arb), _enc(node[2], lo, hi, memo, arb)
        value = (round_down(a + c), round_up(b + d))
    elif op == "neg":
        a, b = _enc(node[1], lo, hi, memo, arb)
        value = (-b, -a)
    elif op == "mul":
        value = interval_multiply(*_enc(node[1], lo, hi, memo, arb), *_enc(node[2], lo, hi, memo, arb))
    elif op == "div":
        a, b = _enc(node[1], lo, hi, memo, arb)
        c, d = (np.asarray(v, float) for v in _enc(node[2], lo, hi, memo, arb))
        ok = (c > 0) | (d < 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            r_lo, r_hi = round_down(1.0 / d), round_up(1.0 / c)
        p_lo, p_hi = interval_multiply(a, b, r_lo, r_hi)
        value = (np.where(ok, p_lo, np.nan), np.where(ok, p_hi, np.nan))
    elif op == "pow":
        a, b = _enc(node[1], lo, hi, memo, arb)
        value = (1.0, 1.0) if node[2] == 0 else interval_power(a, b, node[2])
    elif op == "rpow":
        a, b = (np.asarray(v, float) for v in np.broadcast_arrays(*_enc(node[1], lo, hi, memo, arb)))
        value = _rpow_float(a, b, node[2], arb)
    else:
        value = _float_call(node[1], [_enc(a, lo, hi, memo, arb) for a in node[2]], arb)
    memo[key] = (node, value)
    return value


def centred_form_applies(expr: Expression) -> bool:
    """Whether the mean-value form may be used for ``expr``: it is continuous wherever defined (no
    ``piecewise``, whose branches may not meet; ``abs``, ``min`` and ``max`` are Lipschitz, their
    derivatives' enclosures hold the one-sided derivatives at a kink, so the mean-value theorem holds with
    the interval derivative)."""
    def has_piecewise(node):
        if node[0] == "call":
            return node[1] == "piecewise" or any(has_piecewise(a) for a in node[2])
        if node[0] in ("const", "rconst", "var"):
            return False
        if node[0] in ("pow", "rpow"):
            return has_piecewise(node[1])
        return any(has_piecewise(a) for a in node[1:])
    return not has_piecewise(expr.root)


def _centre(lo, hi):
    """A point of each box: the float midpoint, inside ``[lo, hi]`` for finite ends."""
    with np.errstate(over="ignore", invalid="ignore"):
        c = lo + (hi - lo) / 2
    return np.clip(c, lo, hi)


def enclose(expr: Expression, lo, hi, centred: bool = True):
    """Outward enclosures ``(lo, hi)`` (shape ``(M,)``) of ``expr`` over the boxes ``[lo, hi]`` (shape
    ``(M, nvars)``); ``nan`` where a box leaves a function's domain (see the module docstring).

    With ``centred`` (and :func:`centred_form_applies`) the natural extension is intersected with the
    mean-value form ``f(c) + sum_j f_j'([box]) [box_j - c_j]`` at the box's midpoint ``c`` (tighter on small
    boxes: the dependency of repeated variables cancels to first order)."""
    natural = _enclose_natural(expr, lo, hi)
    if not centred or not centred_form_applies(expr):
        return natural
    lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
    c = _centre(lo, hi)
    f_lo, f_hi = _enclose_natural(expr, c, c)
    for name in expr.used_variables():
        j = expr.variables.index(name)
        d_lo, d_hi = _enclose_natural(expr.diff(name), lo, hi)
        with np.errstate(over="ignore", invalid="ignore"):
            t_lo, t_hi = interval_multiply(d_lo, d_hi, round_down(lo[:, j] - c[:, j]), round_up(hi[:, j] - c[:, j]))
            f_lo, f_hi = round_down(f_lo + t_lo), round_up(f_hi + t_hi)
    n_lo, n_hi = natural
    ok = ~(np.isnan(f_lo) | np.isnan(f_hi))
    out_lo = np.where(ok, np.maximum(n_lo, f_lo), n_lo)
    out_hi = np.where(ok, np.minimum(n_hi, f_hi), n_hi)
    return out_lo, out_hi


def enclose_on_subdivision(expr: Expression, lower, upper, cells: int = 4096):
    """An outward enclosure ``(lo, hi)`` of ``expr``'s range over the box ``[lower, upper]`` (one end per
    variable): the hull of :func:`enclose` on a uniform subdivision into about ``cells`` sub-boxes (every point
    of the box lies in one of them); ``(nan, nan)`` when some sub-box leaves a function's domain."""
    lower, upper = np.asarray(lower, float).reshape(-1), np.asarray(upper, float).reshape(-1)
    n = max(1, lower.size)
    per = max(1, int(round(cells ** (1.0 / n))))
    edges = [np.linspace(a, b, per + 1) for a, b in zip(lower, upper)]
    for e, a, b in zip(edges, lower, upper):  # the ends exactly, the cuts inside
        e[0], e[-1] = a, b
    index = np.indices((per,) * len(edges)).reshape(len(edges), -1)
    lo = np.stack([e[i] for e, i in zip(edges, index)], axis=1) if edges else np.zeros((1, 0))
    hi = np.stack([e[i + 1] for e, i in zip(edges, index)], axis=1) if edges else np.zeros((1, 0))
    e_lo, e_hi = enclose(expr, lo, hi)
    if np.any(np.isnan(e_lo)) or np.any(np.isnan(e_hi)):
        return float("nan"), float("nan")
    return float(e_lo.min()), float(e_hi.max())


def _enclose_natural(expr: Expression, lo, hi):
    arb, _ = _flint()
    lo, hi = np.atleast_2d(np.asarray(lo, float)), np.atleast_2d(np.asarray(hi, float))
    with np.errstate(over="ignore", invalid="ignore"):
        out_lo, out_hi = _enc(expr.root, lo, hi, {}, arb)
        shape = (lo.shape[0],)
        out_lo = np.broadcast_to(np.asarray(out_lo, float), shape).copy()
        out_hi = np.broadcast_to(np.asarray(out_hi, float), shape).copy()
    bad = np.isnan(out_lo) | np.isnan(out_hi)
    out_lo[bad], out_hi[bad] = np.nan, np.nan
    return out_lo, out_hi


def domain_violation(expr: Expression, lo, hi) -> str | None:
    """The text of the first sub-expression of ``expr`` whose function leaves its domain somewhere on the
    box ``[lo, hi]`` (one box, shape ``(nvars,)``), with the reason; None when there is none."""
    arb, _ = _flint()
    lo2, hi2 = np.asarray(lo, float).reshape(1, -1), np.asarray(hi, float).reshape(1, -1)  # natural extension
    memo = {}
    found = []

    def visit(node):
        op = node[0]
        children = node[2] if op == "call" else node[1:2] if op in ("pow", "rpow") else \
            () if op in ("const", "rconst", "var") else node[1:]
        for child in children:
            visit(child)
            if found:
                return
        with np.errstate(all="ignore"):
            if op in ("rpow", "div") or op == "call" and node[1] in ("log", "sqrt", "tan"):
                args = [_enc(a, lo2, hi2, memo, arb) for a in children]
                a_lo, a_hi = (float(np.asarray(v).ravel()[0]) for v in args[-1 if op == "div" else 0])
                text = _show(node, expr.variables)
                name = node[1] if op == "call" else op
                reason = None
                shown = f"[{a_lo:.6g}, {a_hi:.6g}]" if abs(a_lo) > 1e-300 else f"[0, {a_hi:.6g}]"
                if name == "log" and not a_lo > 0:
                    reason = f"its argument's range {shown} reaches 0 or below"
                elif name == "sqrt" and not a_lo >= 0:
                    reason = f"its argument's range {shown} reaches below 0"
                elif name == "rpow" and not (a_lo >= 0 if node[2] > 0 else a_lo > 0):
                    reason = f"a non-integer power of a base whose range {shown} reaches below 0"
                elif name == "div" and not (a_lo > 0 or a_hi < 0):
                    reason = f"the divisor's range [{a_lo:.6g}, {a_hi:.6g}] holds 0"
                elif name == "tan" and bool(_extremum_possible(np.array([a_lo]), np.array([a_hi]), Fraction(1, 2),
                                                                Fraction(1), arb)[0]):
                    reason = "its argument may reach a pole pi/2 + k pi"
                if reason:
                    found.append(f"{text}: {reason}")

    visit(expr.root)
    return found[0] if found else None


# ---------------------------------------------------------------------------- exact (validation)
def _to_fraction(ball_end) -> Fraction | None:
    if not ball_end.is_finite():
        return None
    m, e = ball_end.man_exp()
    m, e = int(m), int(e)
    return Fraction(m) * (Fraction(2) ** e)


def _ends(ball) -> tuple:
    return _to_fraction(ball.lower()), _to_fraction(ball.upper())


def _exact_call(name, args, arb, fmpq):
    if name == "piecewise":
        (cond, a, b) = args
        if cond is None:
            return None
        if cond[0] >= 0 or cond[1] < 0:
            return a if cond[0] >= 0 else b
        return None if a is None or b is None else (min(a[0], b[0]), max(a[1], b[1]))
    if any(a is None for a in args):
        return None
    if name == "abs":
        lo, hi = args[0]
        return (lo, hi) if lo >= 0 else (-hi, -lo) if hi <= 0 else (Fraction(0), max(-lo, hi))
    if name in ("min", "max"):
        pick = min if name == "min" else max
        return pick(a[0] for a in args), pick(a[1] for a in args)
    lo, hi = args[0]
    ball = lambda q: arb(fmpq(q.numerator, q.denominator))  # noqa: E731
    fn = _ball_fn(name, arb)

    def may_hold(phase, period):
        t = lambda q, end: getattr((ball(q) - arb(phase.numerator) / phase.denominator * arb.pi())  # noqa: E731
                                   / (arb(period.numerator) / period.denominator * arb.pi()), end)()
        first, last = _to_fraction(t(lo, "lower")), _to_fraction(t(hi, "upper"))
        return math.ceil(first) <= math.floor(last)

    if (name == "log" and not lo > 0) or (name == "sqrt" and not lo >= 0):
        return None
    if name in _MONOTONE or name == "tan":
        if name == "tan" and may_hold(Fraction(1, 2), Fraction(1)):
            return None
        out = _ends(fn(ball(lo)))[0], _ends(fn(ball(hi)))[1]
        return None if None in out else out
    (a_lo, a_hi), (b_lo, b_hi) = _ends(fn(ball(lo))), _ends(fn(ball(hi)))
    top, bottom = _PHASES[name]
    out_hi = Fraction(1) if may_hold(top, Fraction(2)) else max(a_hi, b_hi)
    out_lo = Fraction(-1) if may_hold(bottom, Fraction(2)) else min(a_lo, b_lo)
    return max(out_lo, Fraction(-1)), min(out_hi, Fraction(1))


def _exact(node, box, arb, fmpq, memo):
    key = id(node)
    if key in memo:
        return memo[key][1]
    op = node[0]
    if op in ("const", "rconst"):
        q = Fraction(node[1])
        value = (q, q)
    elif op == "var":
        value = box[node[1]]
    elif op == "call":
        value = _exact_call(node[1], [_exact(a, box, arb, fmpq, memo) for a in node[2]], arb, fmpq)
    else:
        args = [_exact(a, box, arb, fmpq, memo) for a in ((node[1],) if op in ("neg", "pow", "rpow") else node[1:])]
        if any(a is None for a in args):
            value = None
        elif op == "add":
            value = (args[0][0] + args[1][0], args[0][1] + args[1][1])
        elif op == "neg":
            value = (-args[0][1], -args[0][0])
        elif op in ("mul", "div"):
            (a, b), (c, d) = args
            if op == "div":
                c, d = (None, None) if c <= 0 <= d else (1 / d, 1 / c)
            value = None if c is None else (min(a * c, a * d, b * c, b * d), max(a * c, a * d, b * c, b * d))
        elif op == "pow":
            lo, hi, k = args[0][0], args[0][1], node[2]
            ends = (lo ** k, hi ** k)
            value = (Fraction(1), Fraction(1)) if k == 0 else \
                (Fraction(0), max(ends)) if k % 2 == 0 and lo <= 0 <= hi else (min(ends), max(ends))
        else:  # rpow
            lo, hi, p = args[0][0], args[0][1], node[2]
            if not (lo >= 0 if p > 0 else lo > 0):
                value = None
            else:
                f = lambda q, end: Fraction(0) if q == 0 else _ends(  # noqa: E731
                    arb(fmpq(q.numerator, q.denominator)) ** arb(p))[end]
                value = (f(lo, 0), f(hi, 1)) if p > 0 else (f(hi, 0), f(lo, 1))
                value = None if None in value else value
    memo[key] = (node, value)
    return value


def enclose_exact(expr: Expression, box, centred: bool = True) -> tuple | None:
    """The enclosure ``(lo, hi)`` (exact ``Fraction`` ends) of ``expr`` over ``box`` (one ``(lo, hi)`` pair of
    numbers per variable, taken exactly), in exact arithmetic with ``arb`` functions; None outside a
    function's domain.  ``centred``: intersected with the mean-value form at the same midpoint as
    :func:`enclose`'s (checked to lie in the box), computed here exactly."""
    arb, fmpq = _flint()
    box = [(Fraction(a), Fraction(b)) for a, b in box]
    natural = _exact(expr.root, box, arb, fmpq, {})
    if natural is None or not centred or not centred_form_applies(expr):
        return natural
    floats = [(float(a), float(b)) for a, b in box]
    if any(not (math.isfinite(a) and math.isfinite(b)) for a, b in floats):
        return natural
    centre = [Fraction(float(_centre(np.array([a]), np.array([b]))[0])) for a, b in floats]
    if not all(a <= c <= b for (a, b), c in zip(box, centre)):
        return natural
    value = _exact(expr.root, [(c, c) for c in centre], arb, fmpq, {})
    if value is None:
        return natural
    lo, hi = value
    for name in expr.used_variables():
        j = expr.variables.index(name)
        d = _exact(expr.diff(name).root, box, arb, fmpq, {})
        if d is None:
            return natural
        a, b = box[j][0] - centre[j], box[j][1] - centre[j]
        products = (d[0] * a, d[0] * b, d[1] * a, d[1] * b)
        lo, hi = lo + min(products), hi + max(products)
    return max(natural[0], lo), min(natural[1], hi)
