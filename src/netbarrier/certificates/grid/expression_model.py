"""The grid model of a non-polynomial closed loop (SPEC 2.5.3): :func:`expression_grid_model`.

The maps ``f, fh, l, h2`` are composed as expression trees (:mod:`netbarrier.math.expression`), the
noise must enter each coordinate of ``z+`` as ``sum_k g_k s_k`` with exact constant gains ``g_k``
(a sum, a difference or a product by a constant of noise variables, added to a noise-free part);
each noise variable is ``mu + L xi`` (the exact whitening of
:func:`~netbarrier.certificates.tube.closed_loop.noise_substitutions`), so the coordinate's noise is
``sum_j (sum_k g_k L_kj) xi_j`` and ``sum_k g_k mu_k`` joins the mean exactly.  The means and the
law are :class:`~netbarrier.math.expression.Expression` s over ``coordinates + w + wh``, enclosed
over cells by :func:`netbarrier.math.enclosure.enclose`.  A noise inside a function or multiplied by
a state: :class:`NoiseNotAdditive` (the grid kind does not apply).
"""

from __future__ import annotations

from fractions import Fraction

from ...errors import ModelError
from ...math.expression import ZERO, Expression, add, as_expression, const_node, used_indices
from ...models.systems import hat
from ..tube.closed_loop import noise_substitutions

__all__ = ["NoiseNotAdditive", "expression_grid_model", "is_expression_loop"]


class NoiseNotAdditive(Exception):
    """The noise does not enter a coordinate additively with a constant gain; ``str(exc)`` says where."""


def _noise_free(node, noise: set) -> bool:
    return not (used_indices(node) & noise)


def _split(node, noise: set, coordinate: str):
    """``(mean node, {noise index: Fraction gain})`` of ``node`` = mean + sum gain * noise."""
    if _noise_free(node, noise):
        return node, {}
    op = node[0]
    if op == "var":
        return ZERO, {node[1]: Fraction(1)}
    if op == "add":
        (m1, g1), (m2, g2) = _split(node[1], noise, coordinate), _split(node[2], noise, coordinate)
        gains = dict(g1)
        for k, g in g2.items():
            gains[k] = gains.get(k, Fraction(0)) + g
        return add(m1, m2), gains
    if op == "neg":
        m, g = _split(node[1], noise, coordinate)
        return ("neg", m) if m != ZERO else ZERO, {k: -v for k, v in g.items()}
    if op == "mul":
        for c, other in ((node[1], node[2]), (node[2], node[1])):
            if c[0] in ("const", "rconst"):
                m, g = _split(other, noise, coordinate)
                scale = c[1] if c[0] == "rconst" else Fraction(c[1])
                return (("mul", c, m) if m != ZERO else ZERO), {k: scale * v for k, v in g.items()}
    if op == "div" and node[2][0] in ("const", "rconst") and _exact_nonzero(node[2]):
        m, g = _split(node[1], noise, coordinate)
        scale = 1 / (node[2][1] if node[2][0] == "rconst" else Fraction(node[2][1]))
        return (("div", m, node[2]) if m != ZERO else ZERO), {k: scale * v for k, v in g.items()}
    raise NoiseNotAdditive(f"the noise does not enter {coordinate}+ additively with a constant gain (it is inside "
                          f"a function or multiplied by a state, an input or another noise)")


def _exact_nonzero(node) -> bool:
    return (node[1] if node[0] == "rconst" else Fraction(node[1])) != 0


def expression_grid_model(sub, est, ctrl, domain_box, build):
    """The grid model of ``sub`` with ``est`` and ``ctrl`` whose maps include an expression; ``domain_box`` is
    ``W`` (None: the subsystem's) and ``build(names, means, gains, law, components)`` the shared tail of
    :func:`~netbarrier.certificates.grid.model.grid_model` (the noise of each coordinate from its component
    gains, the sets)."""
    if sub.inputs and ctrl is None:
        raise ModelError(f"subsystem {sub.name!r} has inputs {list(sub.inputs)} but no controller")
    exact = bool(getattr(est, "exact", False))
    xs = sub.states
    xhs = xs if exact else tuple(hat(s) for s in xs)
    ws, whs = sub.internal_inputs, tuple(hat(w) for w in sub.internal_inputs)
    noise_names = sub.process_noise + sub.measurement_noise
    coords = xs if exact else xs + xhs
    space = coords + ws + whs + noise_names
    var = {name: Expression(space, ("var", j)) for j, name in enumerate(space)}
    zero = Expression(space, ZERO)
    est_map = {hat(s): var[x] for s, x in zip(xs, xhs)}
    est_map.update({hat(w): var[wh] for w, wh in zip(ws, whs)})
    law_map = {name: est_map.get(name, zero) for name in est.space}
    law = tuple(as_expression(l, est.space).compose(law_map) for l in (ctrl.law if ctrl is not None else ()))
    sub_map = {name: var[name] for name in xs + ws + noise_names}
    sub_map.update(dict(zip(sub.inputs, law)))
    true_next = tuple(as_expression(f, sub.space).compose(sub_map) for f in sub.dynamics)
    if exact:
        next_maps = true_next
    else:
        y2 = [as_expression(h, sub.space).compose(sub_map) for h in sub.measurement]
        full = dict(est_map)
        full.update(dict(zip(sub.inputs, law)))
        full.update(dict(zip(est.measurements, y2)))
        full = {name: full.get(name, zero) for name in est.space}
        next_maps = true_next + tuple(as_expression(f, est.space).compose(full) for f in est.dynamics)
    base = len(coords) + 2 * len(ws)
    noise = set(range(base, len(space)))
    comps_p, subs_p = noise_substitutions(sub, "process")
    comps_m, subs_m = noise_substitutions(sub, "measurement")
    components = comps_p + comps_m
    whitening = list(subs_p) + [(mu, {len(comps_p) + j: v for j, v in terms.items()}) for mu, terms in subs_m]
    means, gains_all = [], []
    target = coords + ws + whs
    for q, name in zip(next_maps, coords):
        mean, gains = _split(q.root, noise, name)
        shift, comp_gains = Fraction(0), {}
        for k, g in gains.items():
            mu, terms = whitening[k - base]
            shift += g * mu
            for j, l in terms.items():
                comp_gains[j] = comp_gains.get(j, Fraction(0)) + g * l
        comp_gains = {j: v for j, v in comp_gains.items() if v != 0}
        root = add(mean, const_node(shift)) if shift != 0 else mean
        means.append(Expression(space, root).embed(target))
        gains_all.append(comp_gains)
    law = tuple(Expression(space, l.root).embed(target) for l in law)
    return build(coords, tuple(means), gains_all, law, components)


def is_expression_loop(sub, est, ctrl) -> bool:
    """Whether a map of ``sub``, ``est`` or ``ctrl`` is an expression (then :func:`expression_grid_model` applies)."""
    maps = tuple(sub.dynamics) + tuple(sub.measurement) + tuple(est.dynamics) + tuple(ctrl.law if ctrl else ())
    return any(isinstance(m, Expression) for m in maps)

