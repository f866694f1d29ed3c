"""The exact rational closed loop ``F`` of ``z = (x, xh)`` (SPEC 2.4): :class:`ClosedLoop`.

:func:`closed_loop` composes ``f, fh, l, h2`` in exact rationals with every noise variable
replaced by ``mu + L xi`` (the whitened components of :mod:`netbarrier.certificates.tube.truncation`).
"""

from __future__ import annotations

from dataclasses import dataclass

from ...errors import ModelError
from ...models.systems import Controller, Estimator, Subsystem, hat
from ...math.intervals import RationalPolynomial, to_rational_polynomial
from .truncation import noise_substitutions

__all__ = ["ClosedLoop", "closed_loop"]


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The closed loop of ``z = (x, xh)`` with disturbances ``v = (w, wh, xi)``, exact rationals.

    ``x+ = f(x, l(xh, wh), w, s1)``, ``xh+ = fh(xh, l(xh, wh), wh, h2(x, s2))`` with every noise
    variable replaced by ``mu + L xi``.  A fully observed subsystem (``estimator.exact``) has
    ``xh+ = x+``, so ``xh = x`` along every trajectory that starts with ``xh = x``.

    Attributes
    ----------
    names : tuple of str
        ``x``, ``xh``, ``w``, ``wh``, then one name per noise component.
    n, p : int
        Number of states and of internal inputs.
    subsystem, estimator, controller : Subsystem, Estimator, Controller or None
        What the closed loop is made of (``controller`` None only without inputs).
    components : tuple of NoiseComponent
        The noise components that enter the closed loop (the others do not matter).
    true_next, est_next : tuple of exact polynomials
        ``x+`` and ``xh+`` over ``names``, one per state.
    law : tuple of exact polynomials
        ``u = l(xh, wh)`` over ``names``, one per input.
    outputs, est_outputs : tuple of exact polynomials
        ``h1(x)`` and ``h1(xh)``: what the neighbours receive, true and estimated.
    exact_estimate : bool
        A fully observed subsystem (``xh = x``).
    """

    subsystem: Subsystem
    estimator: Estimator
    controller: Controller | None
    names: tuple
    n: int
    p: int
    components: tuple
    true_next: tuple
    est_next: tuple
    law: tuple
    outputs: tuple
    est_outputs: tuple
    exact_estimate: bool

    @property
    def n_disturbances(self) -> int:
        """The number of disturbance coordinates ``v = (w, wh, xi)``: ``2 p`` plus the noise components."""
        return 2 * self.p + len(self.components)

    @property
    def affine(self) -> bool:
        """Whether every map of the closed loop has degree <= 1 (then the exact affine tube applies)."""
        return all(q.degree <= 1 for q in self.true_next + self.est_next + self.law + self.outputs + self.est_outputs)


def closed_loop(sub: Subsystem, est: Estimator, ctrl: Controller | None) -> ClosedLoop:
    """Compose the closed loop of ``sub`` with the estimator ``est`` and the controller ``ctrl`` exactly
    (rational coefficients) for the tube certificate; ``ctrl`` may be None only without inputs."""
    if sub.inputs and ctrl is None:
        raise ModelError(f"subsystem {sub.name!r} has inputs {list(sub.inputs)} but no controller; the tube "
                         f"certificate needs the closed loop u = l(xh, wh)")
    exact = bool(getattr(est, "exact", False))
    comps_p, subs_p = noise_substitutions(sub, "process")
    comps_m, subs_m = noise_substitutions(sub, "measurement")
    all_comps = comps_p + comps_m
    n, p = sub.n_states, len(sub.internal_inputs)
    xs, xhs = sub.states, tuple(hat(s) for s in sub.states)
    ws, whs = sub.internal_inputs, tuple(hat(w) for w in sub.internal_inputs)
    nv = 2 * n + 2 * p + len(all_comps)
    var = [RationalPolynomial.var(nv, i) for i in range(nv)]
    zero = RationalPolynomial(nv)
    base = 2 * n + 2 * p
    noise = {}
    for names, subs, offset in ((sub.process_noise, subs_p, 0), (sub.measurement_noise, subs_m, len(comps_p))):
        for name, (mu, terms) in zip(names, subs):
            q = RationalPolynomial.const(nv, mu)
            for k, coef in terms.items():
                q = q + var[base + offset + k] * coef
            noise[name] = q
    est_map = {}
    for k, name in enumerate(xhs):
        est_map[name] = var[n + k]
    for k, name in enumerate(whs):
        est_map[name] = var[2 * n + p + k]
    law_map = dict(est_map)
    for name in est.space:
        law_map.setdefault(name, zero)
    law = tuple(to_rational_polynomial(l, law_map, nv) for l in (ctrl.law if ctrl is not None else ()))
    sub_map = {}
    for k, name in enumerate(xs):
        sub_map[name] = var[k]
    for k, name in enumerate(sub.inputs):
        sub_map[name] = law[k]
    for k, name in enumerate(ws):
        sub_map[name] = var[2 * n + k]
    sub_map.update(noise)
    true_next = tuple(to_rational_polynomial(f, sub_map, nv) for f in sub.dynamics)
    if exact:
        est_next = true_next
    else:
        y2 = [to_rational_polynomial(h, sub_map, nv) for h in sub.measurement]
        if len(y2) != len(est.measurements):
            raise ModelError(f"estimator of {sub.name!r} has {len(est.measurements)} measurements, the subsystem "
                             f"{len(y2)}")
        full = dict(est_map)
        for k, name in enumerate(sub.inputs):
            full[name] = law[k]
        for k, name in enumerate(est.measurements):
            full[name] = y2[k]
        est_next = tuple(to_rational_polynomial(f, full, nv) for f in est.dynamics)
    outputs = tuple(to_rational_polynomial(h, sub_map, nv) for h in sub.internal_output)
    est_outputs = tuple(to_rational_polynomial(h, {s: var[n + k] for k, s in enumerate(xs)}, nv)
                        for h in sub.internal_output)
    # keep only the noise components the closed loop depends on (the others cannot cause a failure)
    used = [j for j in range(len(all_comps))
            if any(q.depends_on(base + j) for q in true_next + est_next)]
    if len(used) < len(all_comps):
        keep = list(range(base)) + [base + j for j in used]
        nv2 = len(keep)
        proj = [None] * nv
        for new, old in enumerate(keep):
            proj[old] = RationalPolynomial.var(nv2, new)
        for j in range(len(all_comps)):
            if j not in used:
                proj[base + j] = RationalPolynomial(nv2)

        def shrink(qs):
            return tuple(q.compose(proj) for q in qs)

        true_next, est_next, law = shrink(true_next), shrink(est_next), shrink(law)
        outputs, est_outputs = shrink(outputs), shrink(est_outputs)
        all_comps = [all_comps[j] for j in used]
    names = xs + xhs + ws + whs + tuple(c.name for c in all_comps)
    return ClosedLoop(sub, est, ctrl, names, n, p, tuple(all_comps), true_next, est_next, law, outputs,
                      est_outputs, exact)
