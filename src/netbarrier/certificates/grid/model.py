"""The subsystem as the grid kind sees it (SPEC 2.5): :class:`GridModel`, built by :func:`grid_model`.

The closed loop of ``z`` (approach A: ``z = (x, xh)``; fully observed: ``z = x``) must be

.. math::  z^+_d = m_d(z, w, \\hat w) + \\sum_j g_{dj} \\xi_j

with the independent noise components ``xi_j`` (the exact ``Sigma = L D L^T`` whitening of
:mod:`netbarrier.certificates.tube.closed_loop`) each entering one coordinate only, so the
coordinates of ``z+`` are independent given ``z`` and a transition probability into a box is a
product of one-dimensional probabilities.  A Gaussian coordinate's noise is ``N(0, v_d)`` with
the exact rational ``v_d = sum_j g_dj^2 D_j``; a uniform one is ``g_dj xi_j`` with ``xi_j`` uniform
on its support.  Anything else (a noise term multiplied by the state, a component shared by two
coordinates, a coordinate without noise, a mixture of uniform and Gaussian terms, a moment table)
makes the kind not apply: :class:`GridUnavailable` with the one-line reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ...errors import ModelError
from ...math.intervals import RationalPolynomial
from ...models.noise import GaussianNoise
from ..tube.closed_loop import closed_loop
from ..tube.closed_loop import exact_ldl
from .expression_model import NoiseNotAdditive, expression_grid_model, is_expression_loop

__all__ = ["GridUnavailable", "CoordinateNoise", "GridModel", "grid_model"]


class GridUnavailable(Exception):
    """The grid kind does not apply to this subsystem; ``str(exc)`` is the one-line reason."""


@dataclass(frozen=True)
class CoordinateNoise:
    """The additive noise of one coordinate of ``z+``.

    Attributes
    ----------
    gaussian : bool
        True: ``N(0, variance)``; False: uniform on ``[lower, upper]``.
    variance : Fraction
        The exact variance (Gaussian), else 0.
    lower, upper : Fraction
        The exact support (uniform), else 0.
    """

    gaussian: bool
    variance: Fraction = Fraction(0)
    lower: Fraction = Fraction(0)
    upper: Fraction = Fraction(0)


@dataclass(frozen=True, eq=False)
class GridModel:
    """One subsystem's closed loop in grid form.

    Attributes
    ----------
    name : str
        The subsystem's name.
    coordinates : tuple of str
        The grid's coordinates: the states, then (approach A with an estimator) their estimates.
    n : int
        The number of states (the first ``n`` coordinates are ``x``).
    lower, upper : ndarray
        The domain box of ``z`` (``X``, and ``X`` again for the estimate).
    mean : tuple of RationalPolynomial
        ``m_d`` over ``coordinates + w + wh``, one per coordinate (exact rationals).
    noise : tuple of CoordinateNoise
        The additive noise of each coordinate.
    law : tuple of RationalPolynomial
        ``u = l(xh, wh)`` over the same variables (for the input conditions).
    input_lower, input_upper : ndarray
        ``U``.
    w_lower, w_upper : ndarray
        ``W``, the box of the internal inputs ``w`` and of their estimates ``wh``.
    unsafe : tuple of (ndarray, ndarray)
        The unsafe boxes over ``x``.
    initial_state, initial_estimate : (ndarray, ndarray)
        ``X_a`` and ``X̂_a`` (the latter unused when fully observed).
    initial_error : (ndarray, ndarray) or None
        ``E0``, the box of ``xh - x`` (None: unbounded).
    target : tuple of (ndarray, ndarray)
        The boxes of the reach-avoid target ``G`` over ``x`` (empty: safety).
    """

    name: str
    coordinates: tuple
    n: int
    lower: np.ndarray
    upper: np.ndarray
    mean: tuple
    noise: tuple
    law: tuple
    input_lower: np.ndarray
    input_upper: np.ndarray
    w_lower: np.ndarray
    w_upper: np.ndarray
    unsafe: tuple
    initial_state: tuple
    initial_estimate: tuple
    initial_error: tuple | None
    target: tuple = ()

    @property
    def dimension(self) -> int:
        """The number of grid coordinates."""
        return len(self.coordinates)

    @property
    def fully_observed(self) -> bool:
        """Whether ``z = x`` (the estimate is the state)."""
        return self.dimension == self.n


def _exact_variances(sub) -> dict:
    """``{(kind, name): D}``: the exact pivot of every Gaussian component (:func:`exact_ldl`)."""
    out = {}
    for kind, names, model in (("process", sub.process_noise, sub.process_noise_model),
                               ("measurement", sub.measurement_noise, sub.measurement_noise_model)):
        if names and isinstance(model, GaussianNoise):
            _, D = exact_ldl(model.covariance.tolist())
            out.update({(kind, name): d for name, d in zip(names, D)})
    return out


def _split_noise(q: RationalPolynomial, base: int, coordinate: str):
    """``(m, {component: coefficient})`` of ``q = m + sum_j g_j xi_j`` (variables from ``base`` on are ``xi``)."""
    mean, gains = {}, {}
    for exps, coef in q.terms.items():
        noisy = [j for j, e in enumerate(exps[base:]) if e]
        if not noisy:
            mean[exps] = coef
        elif len(noisy) == 1 and exps[base + noisy[0]] == 1 and sum(exps) == 1:
            gains[noisy[0]] = coef
        else:
            raise GridUnavailable(f"the noise does not enter {coordinate}+ additively (a term multiplies it by "
                                  f"a state, an input or another noise)")
    return RationalPolynomial(q.nv, mean), gains


def _coordinate_noise(gains: dict, components, variances: dict, coordinate: str) -> CoordinateNoise:
    if not gains:
        raise GridUnavailable(f"{coordinate}+ has no noise (a deterministic coordinate; the grid needs a noise "
                              f"density in every coordinate)")
    comps = [components[j] for j in gains]
    if all(c.gaussian for c in comps):
        return CoordinateNoise(True, variance=sum((g * g * variances[(c.kind, c.name)]
                                                   for g, c in zip(gains.values(), comps)), Fraction(0)))
    if len(comps) == 1:
        g = next(iter(gains.values()))
        ends = sorted((g * Fraction(comps[0].lower), g * Fraction(comps[0].upper)))
        return CoordinateNoise(False, lower=ends[0], upper=ends[1])
    raise GridUnavailable(f"{coordinate}+ mixes several noise components that are not all Gaussian")


def grid_model(sub, est, ctrl, domain_box=None) -> GridModel:
    """The :class:`GridModel` of the subsystem ``sub`` with the estimator ``est`` and the controller ``ctrl``.

    ``domain_box`` is the internal-input box ``W`` (default: the subsystem's).  Raises
    :class:`GridUnavailable` when the kind does not apply (see the module docstring).  A closed loop with a
    non-polynomial map (SPEC 2.5.3) is built by
    :func:`~netbarrier.certificates.grid.expression_model.expression_grid_model`: its means are expressions.
    """
    def build(names, means, gains, law, components):
        return _assemble(sub, names, means, gains, law, components, domain_box)

    try:
        if is_expression_loop(sub, est, ctrl):
            return expression_grid_model(sub, est, ctrl, domain_box, build)
        cl = closed_loop(sub, est, ctrl)
    except (ModelError, NoiseNotAdditive) as exc:
        raise GridUnavailable(str(exc)) from None
    n, p = cl.n, cl.p
    base = 2 * n + 2 * p
    exact = cl.exact_estimate
    names = sub.states if exact else sub.states + tuple(f"{s}_hat" for s in sub.states)
    next_maps = cl.true_next if exact else cl.true_next + cl.est_next
    means, all_gains = [], []
    for q, name in zip(next_maps, names):
        mean, gains = _split_noise(q, base, name)
        means.append(mean)
        all_gains.append(gains)
    g = len(names)
    nv = g + 2 * p
    var = [RationalPolynomial.var(nv, i) for i in range(nv)]
    zero = RationalPolynomial(nv)
    xs = var[:n]
    xhs = xs if exact else var[n:2 * n]
    subs = xs + xhs + var[g:g + 2 * p] + [zero] * len(cl.components)
    project = (lambda q: q.compose(subs)) if len(subs) else (lambda q: q)
    return build(names, tuple(project(m) for m in means), all_gains, tuple(project(q) for q in cl.law),
                 cl.components)


def _assemble(sub, names, means, all_gains, law, components, domain_box) -> GridModel:
    """The :class:`GridModel` from the projected ``means`` and ``law`` and each coordinate's noise gains."""
    variances = _exact_variances(sub)
    noises, used = [], {}
    for gains, name in zip(all_gains, names):
        for j in gains:
            if j in used:
                raise GridUnavailable(f"the noise component {components[j].name!r} enters both {used[j]}+ and "
                                      f"{name}+ (correlated coordinates)")
            used[j] = name
        noises.append(_coordinate_noise(gains, components, variances, name))
    n, g = sub.n_states, len(names)
    W = domain_box if domain_box is not None else sub.internal_input_set
    X = sub.state_set
    for label, box in (("state set X", X), ("input set U", sub.input_set)):
        if not (np.all(np.isfinite(box.lower)) and np.all(np.isfinite(box.upper))):
            raise GridUnavailable(f"the {label} is not a finite box")
    pairs = sub.initial_pairs
    return GridModel(
        sub.name, names, n, np.tile(X.lower, g // n), np.tile(X.upper, g // n),
        tuple(means), tuple(noises), tuple(law),
        np.asarray(sub.input_set.lower, float), np.asarray(sub.input_set.upper, float),
        np.zeros(0) if W is None else np.asarray(W.lower, float), np.zeros(0) if W is None else np.asarray(W.upper, float),
        tuple((np.asarray(b.lower, float), np.asarray(b.upper, float)) for b in sub.unsafe_set.boxes),
        (pairs.state.lower, pairs.state.upper), (pairs.estimate.lower, pairs.estimate.upper),
        None if pairs.error is None else (pairs.error.lower, pairs.error.upper),
        () if sub.target_set is None else
        tuple((np.asarray(b.lower, float), np.asarray(b.upper, float)) for b in sub.target_set.boxes))
