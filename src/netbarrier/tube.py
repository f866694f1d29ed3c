"""Finite-horizon tube certificates (SPEC 2.4): rigorous reachable tubes under truncated noise.

Truncate every noise component to ``|xi_j| <= r_j sigma_j`` (``N_r``), enclose the reachable sets
``R_0 ⊇ I0``, ``R_{k+1} ⊇ F(R_k, W', N_r)`` of the closed loop ``z = (x, xh)`` in rigorous
arithmetic and check them.  If every check holds, no failure happens on the event that all
noise samples up to ``T`` lie in ``N_r``, so ``P(failure within T) <= T * sum_j P(|xi_j| > r_j)``.

==============================  ===========================================================================
condition / number              what proves it
==============================  ===========================================================================
closed loop ``F``               exact rational composition of ``f, fh, l, h2`` (:class:`ClosedLoop`,
                                ``fractions.Fraction``): no rounding in the coefficients
noise truncation ``N_r``        exact ``Sigma = L D L^T``: ``s = mu + L xi``, ``xi_j ~ N(0, D_j)`` independent,
                                ``|xi_j| <= r sqrt(D_j)`` (rounded up); uniform noise: its support, tail 0;
                                a moment table: refused (no tail formula)
``R_k`` (affine ``F``)          support functions of ``I0`` (exact polygon vertices per state component) and
                                of each step's disturbance box, by the row recurrence ``omega A^k`` in
                                outward-rounded interval arithmetic (``np.nextafter`` after every operation);
                                exact for affine maps (no wrapping)
``R_k`` (polynomial ``F``)      natural interval extension in ``(x, e = xh - x)``, outward rounded; ``I0``
                                subdivided into at most ``max_cells`` cells (default 4096), else unverified
strict: ``R_k ⊆ X x X``         the bounds of ``x`` and ``xh`` against each face of ``X``, ``k <= T``
``R_k ∩ X_b = ∅``               the box hull of ``x`` is separated from each unsafe box along a coordinate
                                (sound; conservative for tubes not aligned with the axes)
inputs ``l(xh, wh) ∈ U``        the input rows over ``R_k x W'``, ``k < T`` (``input_bounds`` only)
tail ``P(|xi_j| > r_j)``        ``erfc(r_j / sqrt 2)`` (scipy) times ``1 + 1e-12``; ``T`` samples of each
                                component that enters ``F``
network ``W'``                  fixed point: ``W'_i`` contains every source's ``h1`` over its tube (true and
                                estimated, ``k < T``) and every unfed ``w0``; induction over time (SPEC 2.4)
functional truncation           (opt-in, affine ``F``; an extension of SPEC 2.4) each bound's Gaussian noise
                                part ``omega sum_i A^i G xi ~ N(0, s^2)`` within ``c s``: on that event the
                                same induction holds, ``P <= (#one-sided events) erfc(c / sqrt 2) / 2``
==============================  ===========================================================================

Independent validation (:func:`validate_tube`, required for ``verified``): the bounds are
recomputed in exact rationals (affine: a forward column recurrence over integers with a common
denominator; polynomial: rational interval arithmetic rounded outward to ``2^-400``) and must lie
inside the float ones; closed-loop trajectories simulated with the model's own polynomials (from
the vertices of ``I0`` and random pairs, with ``w, wh`` in ``W'`` and truncated noise, half of the
draws at the extremes, and, for affine loops, the worst-case trajectory of every bound) must stay
inside, and the worst-case ones attain the bounds (reported).

A tube that fails is ``unverified`` with the step and the face (a result, not an exception);
its numbers other than the margin are not a probability.  A noise model with no tail formula
and bad arguments raise :class:`~netbarrier.errors.ModelError`.

The radius is one common number ``r`` in units of each whitened component's standard
deviation (or one per process/measurement kind, or per component), chosen by bisection as the
largest radius whose tube passes (the tube grows monotonically with ``r`` and with ``W'``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np

from .bounds import Bound
from .errors import ModelError
from .noise import GaussianNoise, MomentTableNoise, UniformNoise
from .sets import Box
from .systems import Controller, Estimator, Subsystem, hat
from .verify import CertificateStatus

__all__ = [
    "MAX_CELLS", "MAX_RADIUS", "TubeResult", "NetworkTubeResult", "ClosedLoop", "NoiseComponent",
    "closed_loop", "noise_components", "gaussian_tail", "tail_bound", "functional_tail_bound", "compute_tube",
    "validate_tube",
    "certify_tube", "certify_network_tubes",
]

MAX_CELLS = 4096
"""Default subdivision budget of ``I0`` for polynomial closed loops (cells of the interval tube)."""

MAX_RADIUS = 37.0
"""Largest truncation radius tried (in standard deviations); ``erfc(37/sqrt 2)`` is still a normal float."""

_TAIL_PAD = 1.0 + 1e-12  # relative error of scipy's erfc, rounded up generously
_SAMPLE_TOL = 1e-9       # relative tolerance of the sampling check (float simulation vs rigorous bounds)


# =============================================================== exact polynomials
class _Q:
    """A polynomial with exact rational coefficients over ``nv`` positional variables."""

    __slots__ = ("nv", "terms")

    def __init__(self, nv: int, terms=None):
        self.nv = nv
        self.terms = {k: v for k, v in (terms or {}).items() if v != 0}

    @staticmethod
    def const(nv, value) -> "_Q":
        value = Fraction(value)
        return _Q(nv, {(0,) * nv: value} if value else {})

    @staticmethod
    def var(nv, index) -> "_Q":
        e = [0] * nv
        e[index] = 1
        return _Q(nv, {tuple(e): Fraction(1)})

    def _lift(self, other) -> "_Q":
        return other if isinstance(other, _Q) else _Q.const(self.nv, other)

    def __add__(self, other):
        other = self._lift(other)
        out = dict(self.terms)
        for k, v in other.terms.items():
            out[k] = out.get(k, 0) + v
        return _Q(self.nv, out)

    __radd__ = __add__

    def __neg__(self):
        return _Q(self.nv, {k: -v for k, v in self.terms.items()})

    def __sub__(self, other):
        return self + (-self._lift(other))

    def __mul__(self, other):
        if not isinstance(other, _Q):
            c = Fraction(other)
            return _Q(self.nv, {k: v * c for k, v in self.terms.items()})
        out = {}
        for k1, v1 in self.terms.items():
            for k2, v2 in other.terms.items():
                k = tuple(a + b for a, b in zip(k1, k2))
                out[k] = out.get(k, 0) + v1 * v2
        return _Q(self.nv, out)

    __rmul__ = __mul__

    @property
    def degree(self) -> int:
        return max((sum(k) for k in self.terms), default=0)

    def depends_on(self, index: int) -> bool:
        return any(k[index] for k in self.terms)

    def linear(self) -> tuple[list, Fraction]:
        """Coefficients of an affine polynomial and its constant (degree <= 1 only)."""
        coef = [Fraction(0)] * self.nv
        const = Fraction(0)
        for k, v in self.terms.items():
            s = sum(k)
            if s == 0:
                const = v
            else:
                coef[k.index(1)] = v
        return coef, const

    def compose(self, subs: list["_Q"]) -> "_Q":
        """``p(subs[0], ..., subs[nv-1])`` (all substitutes over one space)."""
        nv = subs[0].nv if subs else 0
        total = _Q(nv)
        cache = {}
        for k, v in self.terms.items():
            term = _Q.const(nv, v)
            for j, e in enumerate(k):
                if e:
                    if (j, e) not in cache:
                        cache[(j, e)] = _power(subs[j], e)
                    term = term * cache[(j, e)]
            total = total + term
        return total


def _power(q: _Q, e: int) -> _Q:
    out = _Q.const(q.nv, 1)
    for _ in range(e):
        out = out * q
    return out


def _from_poly(poly, subs: dict, nv: int) -> _Q:
    """A model polynomial (float coefficients, taken exactly) with each used variable substituted."""
    total = _Q(nv)
    cache = {}
    for row, c in zip(poly.exponents.tolist(), poly.coefficients.tolist()):
        term = _Q.const(nv, Fraction(c))
        for j, e in enumerate(row):
            if e:
                name = poly.variables[j]
                if name not in subs:
                    raise ModelError(f"internal error: no substitute for variable {name!r}")
                if (name, e) not in cache:
                    cache[(name, e)] = _power(subs[name], e)
                term = term * cache[(name, e)]
        total = total + term
    return total


# ============================================================ outward interval floats
def _dn(a):
    return np.nextafter(a, -np.inf)


def _up(a):
    return np.nextafter(a, np.inf)


def _iadd(alo, ahi, blo, bhi):
    return _dn(alo + blo), _up(ahi + bhi)


def _imul(alo, ahi, blo, bhi):
    p1, p2, p3, p4 = alo * blo, alo * bhi, ahi * blo, ahi * bhi
    return (_dn(np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))),
            _up(np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))))


def _isum(lo, hi, axis=-1):
    """Outward-rounded sum along ``axis`` (sequential, one rounding step per addition)."""
    lo, hi = np.moveaxis(np.asarray(lo, float), axis, 0), np.moveaxis(np.asarray(hi, float), axis, 0)
    slo, shi = np.zeros(lo.shape[1:]), np.zeros(hi.shape[1:])
    for k in range(lo.shape[0]):
        slo, shi = _iadd(slo, shi, lo[k], hi[k])
    return slo, shi


def _imatmul(alo, ahi, blo, bhi):
    """Interval matrix product ``[A] [B]`` (outward rounded)."""
    out_lo = np.zeros((alo.shape[0], blo.shape[1]))
    out_hi = np.zeros_like(out_lo)
    for l in range(alo.shape[1]):
        plo, phi = _imul(alo[:, l:l + 1], ahi[:, l:l + 1], blo[l:l + 1, :], bhi[l:l + 1, :])
        out_lo, out_hi = _iadd(out_lo, out_hi, plo, phi)
    return out_lo, out_hi


def _q2f(q: Fraction) -> tuple[float, float]:
    """The tightest float interval around an exact rational."""
    f = float(q)
    fq = Fraction(f)
    lo = f if fq <= q else float(np.nextafter(f, -np.inf))
    hi = f if fq >= q else float(np.nextafter(f, np.inf))
    return lo, hi


def _qarray(values) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(values, dtype=object)
    lo, hi = np.empty(arr.shape), np.empty(arr.shape)
    for idx, q in np.ndenumerate(arr):
        lo[idx], hi[idx] = _q2f(Fraction(q))
    return lo, hi


# ================================================================== noise truncation
@dataclass(frozen=True)
class NoiseComponent:
    """One independent noise component after whitening.

    Attributes
    ----------
    name : str
        The noise variable it is named after (for a correlated Gaussian, the ``k``-th component of
        ``xi`` in ``s = mu + L xi``, ``L`` unit lower triangular).
    kind : {"process", "measurement"}
    gaussian : bool
        True: ``xi ~ N(0, D)`` with ``std <= scale``, truncated to ``|xi| <= r * scale``.
        False: bounded (uniform), ``xi`` in ``[lower, upper]`` exactly, no tail.
    scale : float
        Upper bound of the standard deviation (Gaussian), else 0.
    lower, upper : float
        The support (bounded components).
    """

    name: str
    kind: str
    gaussian: bool
    scale: float = 0.0
    lower: float = 0.0
    upper: float = 0.0


def _ldl(cov) -> tuple[list, list]:
    """Exact ``Sigma = L D L^T`` (``L`` unit lower triangular, ``D >= 0``) of a float covariance."""
    n = len(cov)
    S = [[Fraction(float(cov[i][j])) for j in range(n)] for i in range(n)]
    L = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    D = []
    for k in range(n):
        d = S[k][k] - sum(L[k][j] ** 2 * D[j] for j in range(k))
        if d < 0:
            raise ModelError(f"the noise covariance is not positive semidefinite in exact arithmetic (pivot {k} "
                             f"is {float(d):.3g}); the tube certificate needs an exact factor Sigma = L D L^T")
        for i in range(k + 1, n):
            off = S[i][k] - sum(L[i][j] * L[k][j] * D[j] for j in range(k))
            if d == 0:
                if off != 0:
                    raise ModelError(f"the noise covariance is not positive semidefinite in exact arithmetic "
                                     f"(zero pivot {k} with a nonzero column)")
            else:
                L[i][k] = off / d
        D.append(d)
    return L, D


def _sqrt_up(q: Fraction) -> float:
    s = math.sqrt(float(q))
    while Fraction(s) ** 2 < q:
        s = float(np.nextafter(s, np.inf))
    return s


def _noise_parts(sub: Subsystem, kind: str):
    """``(components, substitutions)``: each noise variable as ``mu + sum_k L_jk xi_k``."""
    names = sub.process_noise if kind == "process" else sub.measurement_noise
    model = sub.process_noise_model if kind == "process" else sub.measurement_noise_model
    key = f"types.{sub.name}.noise.{kind}"
    if not names:
        return [], []
    if isinstance(model, MomentTableNoise):
        raise ModelError(f"{key}: a moment-table noise model gives no tail formula, which the tube certificate "
                         f"(SPEC 2.4) needs for P(|noise| > r); use a Gaussian or uniform model for this subsystem, "
                         f"or only the barrier certificate")
    if isinstance(model, UniformNoise):
        comps, subs = [], []
        for j, name in enumerate(names):
            lo, hi = float(model.lower[j]), float(model.upper[j])
            if lo == hi:
                subs.append((Fraction(lo), {}))
            else:
                subs.append((Fraction(0), {len(comps): Fraction(1)}))
                comps.append(NoiseComponent(name, kind, False, 0.0, lo, hi))
        return comps, subs
    if isinstance(model, GaussianNoise):
        L, D = _ldl(model.covariance.tolist())
        index = {}
        comps = []
        for k, name in enumerate(names):
            if D[k] > 0:
                index[k] = len(comps)
                comps.append(NoiseComponent(name, kind, True, _sqrt_up(D[k])))
        subs = []
        for j in range(len(names)):
            terms = {index[k]: L[j][k] for k in range(len(names)) if k in index and L[j][k] != 0}
            subs.append((Fraction(float(model.mean[j])), terms))
        return comps, subs
    raise ModelError(f"{key}: the tube certificate does not know the noise model {type(model).__name__}")


def noise_components(sub: Subsystem) -> tuple[NoiseComponent, ...]:
    """The independent (whitened) noise components of the subsystem ``sub``, process first.

    Raises :class:`ModelError` for a noise model without a tail formula (a moment table).
    """
    return tuple(_noise_parts(sub, "process")[0] + _noise_parts(sub, "measurement")[0])


def gaussian_tail(radius: float) -> float:
    """``P(|eta| > radius)`` for ``eta ~ N(0, 1)``: ``erfc(radius / sqrt 2)``."""
    from scipy.special import erfc

    return float(erfc(float(radius) / math.sqrt(2.0)))


def tail_bound(components, radius, horizon: int) -> float:
    """``T * sum_j P(|xi_j| > r_j)`` over the Gaussian components (bounded ones contribute 0).

    .. math::  \\delta = T \\sum_{j\\ \\mathrm{Gaussian}} \\operatorname{erfc}(r_j/\\sqrt{2})

    ``components`` are :func:`noise_components`' and ``horizon`` is T.  ``radius`` is one number, a pair ``(r_process, r_measurement)`` or ``{component name: r}``, in
    standard deviations.  The value is padded by ``1e-12`` relative (scipy's ``erfc`` error) and
    clipped to 1.
    """
    radii = _radii(radius, components)
    total = sum(gaussian_tail(r) for c, r in zip(components, radii) if c.gaussian)
    return min(1.0, _horizon(horizon) * total * _TAIL_PAD)


def functional_tail_bound(events: int, radius: float) -> float:
    """``events * P(eta > c)`` for the functional truncation: each one-sided event
    ``{noise part of omega z_k > c s_{omega,k}}`` has probability ``erfc(c / sqrt 2) / 2`` exactly.

    .. math::  \\delta = m \\cdot \\tfrac12 \\operatorname{erfc}(c/\\sqrt{2})

    ``events`` is the number of one-sided events ``m`` and ``radius`` the one number ``c``.
    """
    c = _radii(float(radius), [NoiseComponent("c", "process", True, 1.0)])[0]
    return min(1.0, int(events) * 0.5 * gaussian_tail(c) * _TAIL_PAD)


def _radii(radius, components) -> list:
    """Per-component radii from a number, a pair ``(process, measurement)`` or ``{name: r}``."""
    names = [c.name for c in components]
    if radius is None:
        radius = 0.0
    if isinstance(radius, dict):
        unknown = sorted(set(radius) - set(names))
        if unknown:
            raise ModelError(f"radius names unknown noise components {unknown}; the components are {names}")
        out = [radius.get(name, 0.0) for name in names]
    elif np.isscalar(radius):
        out = [radius] * len(components)
    else:
        pair = tuple(radius)
        if len(pair) != 2:
            raise ModelError(f"radius must be a number, a pair (process, measurement) or a dict "
                             f"{{component: r}}, got {radius!r}")
        out = [pair[0] if c.kind == "process" else pair[1] for c in components]
    result = []
    for r in out:
        try:
            r = float(r)
        except (TypeError, ValueError):
            raise ModelError(f"truncation radius must be a number, got {r!r}") from None
        if not (np.isfinite(r) and 0 <= r <= MAX_RADIUS):
            raise ModelError(f"truncation radius must lie in [0, {MAX_RADIUS}] standard deviations, got {r!r}")
        result.append(r)
    return result


def _horizon(horizon) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ModelError(f"the tube horizon T must be a positive integer, got {horizon!r}")
    return int(horizon)


# ====================================================================== closed loop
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
    comps_p, subs_p = _noise_parts(sub, "process")
    comps_m, subs_m = _noise_parts(sub, "measurement")
    all_comps = comps_p + comps_m
    n, p = sub.n_states, len(sub.internal_inputs)
    xs, xhs = sub.states, tuple(hat(s) for s in sub.states)
    ws, whs = sub.internal_inputs, tuple(hat(w) for w in sub.internal_inputs)
    nv = 2 * n + 2 * p + len(all_comps)
    var = [_Q.var(nv, i) for i in range(nv)]
    zero = _Q(nv)
    base = 2 * n + 2 * p
    noise = {}
    for names, subs, offset in ((sub.process_noise, subs_p, 0), (sub.measurement_noise, subs_m, len(comps_p))):
        for name, (mu, terms) in zip(names, subs):
            q = _Q.const(nv, mu)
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
    law = tuple(_from_poly(l, law_map, nv) for l in (ctrl.law if ctrl is not None else ()))
    sub_map = {}
    for k, name in enumerate(xs):
        sub_map[name] = var[k]
    for k, name in enumerate(sub.inputs):
        sub_map[name] = law[k]
    for k, name in enumerate(ws):
        sub_map[name] = var[2 * n + k]
    sub_map.update(noise)
    true_next = tuple(_from_poly(f, sub_map, nv) for f in sub.dynamics)
    if exact:
        est_next = true_next
    else:
        y2 = [_from_poly(h, sub_map, nv) for h in sub.measurement]
        if len(y2) != len(est.measurements):
            raise ModelError(f"estimator of {sub.name!r} has {len(est.measurements)} measurements, the subsystem "
                             f"{len(y2)}")
        full = dict(est_map)
        for k, name in enumerate(sub.inputs):
            full[name] = law[k]
        for k, name in enumerate(est.measurements):
            full[name] = y2[k]
        est_next = tuple(_from_poly(f, full, nv) for f in est.dynamics)
    outputs = tuple(_from_poly(h, sub_map, nv) for h in sub.internal_output)
    est_outputs = tuple(_from_poly(h, {s: var[n + k] for k, s in enumerate(xs)}, nv) for h in sub.internal_output)
    # keep only the noise components the closed loop depends on (the others cannot cause a failure)
    used = [j for j in range(len(all_comps))
            if any(q.depends_on(base + j) for q in true_next + est_next)]
    if len(used) < len(all_comps):
        keep = list(range(base)) + [base + j for j in used]
        nv2 = len(keep)
        proj = [None] * nv
        for new, old in enumerate(keep):
            proj[old] = _Q.var(nv2, new)
        for j in range(len(all_comps)):
            if j not in used:
                proj[base + j] = _Q(nv2)

        def shrink(qs):
            return tuple(q.compose(proj) for q in qs)

        true_next, est_next, law = shrink(true_next), shrink(est_next), shrink(law)
        outputs, est_outputs = shrink(outputs), shrink(est_outputs)
        all_comps = [all_comps[j] for j in used]
    names = xs + xhs + ws + whs + tuple(c.name for c in all_comps)
    return ClosedLoop(sub, est, ctrl, names, n, p, tuple(all_comps), true_next, est_next, law, outputs,
                      est_outputs, exact)


# ================================================================= initial pairs I0
def _polygons(sub: Subsystem, exact_estimate: bool) -> list[list[tuple[Fraction, Fraction]]]:
    """Exact vertices ``(x_j, xh_j)`` of ``I0``'s polygon per state component (``I0`` is their product)."""
    pairs = sub.initial_pairs
    out = []
    for j in range(sub.n_states):
        xl, xu = Fraction(float(pairs.state.lower[j])), Fraction(float(pairs.state.upper[j]))
        if exact_estimate:
            out.append(sorted({(xl, xl), (xu, xu)}))
            continue
        hl, hu = Fraction(float(pairs.estimate.lower[j])), Fraction(float(pairs.estimate.upper[j]))
        if pairs.error is not None:
            el, eu = Fraction(float(pairs.error.lower[j])), Fraction(float(pairs.error.upper[j]))
            errs = (el, eu)
        else:
            el = eu = None
            errs = ()
        cand = {(a, b) for a in (xl, xu) for b in (hl, hu)}
        cand |= {(a, a + e) for a in (xl, xu) for e in errs}
        cand |= {(b - e, b) for b in (hl, hu) for e in errs}
        feas = sorted(c for c in cand if xl <= c[0] <= xu and hl <= c[1] <= hu
                      and (el is None or el <= c[1] - c[0] <= eu))
        if not feas:
            raise ModelError(f"subsystem {sub.name!r}: the initial set of pairs I0 is empty in component "
                             f"{sub.states[j]!r} (X_a, the initial-estimate box and E0 do not meet)")
        out.append(feas)
    return out


# ======================================================================== raw tubes
@dataclass
class _Raw:
    """Per-step rigorous bounds, shape (T+1, .) each; rows x, xh, y (true h1), yh (h1 of xh), u."""

    lo: dict
    hi: dict
    method: str
    cells: int = 1
    witness: dict | None = None
    cell_boxes: tuple | None = None  # interval path: (lo, hi) of (x, e) per cell, shape (C, T+1, 2n)
    events: int = 0  # functional truncation: number of one-sided tail events


def _rows(cl: ClosedLoop):
    """Affine row functionals: (name-group, index, omega over z, direct over v, constant)."""
    n = cl.n
    nz = 2 * n
    out = []
    for group, polys in (("y", cl.outputs), ("yh", cl.est_outputs), ("u", cl.law)):
        for k, q in enumerate(polys):
            coef, const = q.linear()
            out.append((group, k, coef[:nz], coef[nz:], const))
    rows = [("x", k, [Fraction(int(j == k)) for j in range(nz)], [Fraction(0)] * cl.n_disturbances, Fraction(0))
            for k in range(n)]
    rows += [("xh", k, [Fraction(int(j == n + k)) for j in range(nz)], [Fraction(0)] * cl.n_disturbances,
              Fraction(0)) for k in range(n)]
    return rows + out


def _affine_system(cl: ClosedLoop):
    nz = 2 * cl.n
    A, B, c = [], [], []
    for q in cl.true_next + cl.est_next:
        coef, const = q.linear()
        A.append(coef[:nz])
        B.append(coef[nz:])
        c.append(const)
    return A, B, c


def _split(cl, values_lo, values_hi, rows):
    lo, hi = {}, {}
    sizes = {"x": cl.n, "xh": cl.n, "y": len(cl.outputs), "yh": len(cl.est_outputs), "u": len(cl.law)}
    for g, size in sizes.items():
        idx = [r for r, row in enumerate(rows) if row[0] == g]
        lo[g] = values_lo[:, idx] if idx else np.zeros((values_lo.shape[0], 0))
        hi[g] = values_hi[:, idx] if idx else np.zeros((values_hi.shape[0], 0))
        assert len(idx) == size
    return lo, hi


def _guaranteed_rows(cl: ClosedLoop, rows, input_bounds) -> list:
    """Indices of the distinct row functionals (by ``omega``) whose bounds the certificate uses."""
    groups = ("x", "xh", "y", "yh") + (("u",) if input_bounds else ())
    seen, out = set(), []
    for r, row in enumerate(rows):
        key = tuple(row[2])
        if row[0] in groups and key not in seen:
            seen.add(key)
            out.append(r)
    return out


def _affine_float(cl: ClosedLoop, polygons, Vlo, Vhi, T, functional=None) -> _Raw:
    """Rigorous (outward-rounded) bounds of every row over ``R_k``, by the row recurrence ``omega A^k``.

    ``functional = (c, columns, scales, counted rows)``: the Gaussian columns are not boxed; each row
    gets ``± c * s_{omega,k}`` with ``s^2 = sum_{i<k} sum_j (omega A^i B)_j^2 scale_j^2`` (rounded up),
    and ``raw.events`` counts the one-sided events of the counted rows with ``s > 0``.
    """
    A, B, c = _affine_system(cl)
    rows = _rows(cl)
    n = cl.n
    Alo, Ahi = _qarray(A)
    Blo, Bhi = _qarray(B) if cl.n_disturbances else (np.zeros((2 * n, 0)), np.zeros((2 * n, 0)))
    clo, chi = _qarray(c)
    Wlo, Whi = _qarray([r[2] for r in rows])
    dv = cl.n_disturbances
    Dlo, Dhi = _qarray([r[3] for r in rows]) if dv else (np.zeros((len(rows), 0)), np.zeros((len(rows), 0)))
    k0lo, k0hi = _qarray([r[4] for r in rows])
    plo, phi = _imul(Dlo, Dhi, Vlo[None, :], Vhi[None, :])
    dlo, dhi = _isum(plo, phi, axis=1)
    direct_lo, direct_hi = _iadd(dlo, dhi, k0lo, k0hi)
    verts = [(_qarray([v[0] for v in poly]), _qarray([v[1] for v in poly])) for poly in polygons]
    q = len(rows)
    Slo, Shi = np.zeros(q), np.zeros(q)
    var = np.zeros(q)
    events = 0
    if functional is not None:
        fc, cols, scales, counted = functional
        scale2 = _up(np.asarray(scales, float) ** 2)
        # structural zeros (exact): a row's noise part is identically 0 until omega A^i B_gauss != 0
        a_pat = np.array([[x != 0 for x in row] for row in A], dtype=bool).reshape(2 * n, 2 * n)
        b_pat = np.array([[row[j] != 0 for j in cols] for row in B], dtype=bool).reshape(2 * n, len(cols))
        w_pat = np.array([[x != 0 for x in r[2]] for r in rows], dtype=bool).reshape(q, 2 * n)
        noisy = np.zeros(q, dtype=bool)
    out_lo, out_hi = np.zeros((T + 1, q)), np.zeros((T + 1, q))
    for k in range(T + 1):
        hlo, hhi = np.zeros(q), np.zeros(q)
        for j, ((alo, ahi), (blo, bhi)) in enumerate(verts):
            ulo, uhi = _imul(Wlo[:, j:j + 1], Whi[:, j:j + 1], alo[None, :], ahi[None, :])
            vlo, vhi = _imul(Wlo[:, n + j:n + j + 1], Whi[:, n + j:n + j + 1], blo[None, :], bhi[None, :])
            slo, shi = _iadd(ulo, uhi, vlo, vhi)
            hlo, hhi = _iadd(hlo, hhi, slo.min(axis=1), shi.max(axis=1))
        tlo, thi = _iadd(hlo, hhi, Slo, Shi)
        out_lo[k], out_hi[k] = _iadd(tlo, thi, direct_lo, direct_hi)
        if functional is not None:
            spread = _up(fc * _up(np.sqrt(var)))
            out_lo[k], out_hi[k] = _dn(out_lo[k] - spread), _up(out_hi[k] + spread)
            events += 2 * int(np.count_nonzero(noisy[counted]))
        if k == T:
            break
        if dv:
            glo, ghi = _imatmul(Wlo, Whi, Blo, Bhi)
            plo, phi = _imul(glo, ghi, Vlo[None, :], Vhi[None, :])
            splo, sphi = _isum(plo, phi, axis=1)
            Slo, Shi = _iadd(Slo, Shi, splo, sphi)
            if functional is not None and len(cols):
                live = (w_pat.astype(int) @ b_pat.astype(int)) > 0  # (q, gaussian columns)
                g2 = np.where(live, _up(np.maximum(glo[:, cols] ** 2, ghi[:, cols] ** 2)), 0.0)
                _, add = _isum(np.zeros_like(g2), np.where(live, _up(g2 * scale2[None, :]), 0.0), axis=1)
                var = np.where(live.any(axis=1), _up(var + add), var)
                noisy |= live.any(axis=1)
        cclo, cchi = _imatmul(Wlo, Whi, clo[:, None], chi[:, None])
        Slo, Shi = _iadd(Slo, Shi, cclo[:, 0], cchi[:, 0])
        Wlo, Whi = _imatmul(Wlo, Whi, Alo, Ahi)
        if functional is not None:
            w_pat = (w_pat.astype(int) @ a_pat.astype(int)) > 0
    lo, hi = _split(cl, out_lo, out_hi, rows)
    raw = _Raw(lo, hi, "affine (exact support functions, outward-rounded floats)")
    raw.events = events
    return raw


def _scaled_ints(values) -> tuple[np.ndarray, int]:
    """Rationals as integers over one common denominator: ``values = ints / den`` (object array)."""
    arr = np.asarray(values, dtype=object)
    den = 1
    for q in arr.flat:
        den = math.lcm(den, Fraction(q).denominator)
    ints = np.empty(arr.shape, dtype=object)
    for idx, q in np.ndenumerate(arr):
        q = Fraction(q)
        ints[idx] = q.numerator * (den // q.denominator)
    return ints, den


def _affine_exact(cl: ClosedLoop, polygons, Vq, T, cols=(), scales=()):
    """The same bounds in exact rationals, by an independent forward (column) recurrence:
    ``Phi_{k+1} = A Phi_k``, ``Psi_{k} = A^k B``, ``d_{k+1} = A d_k + c``, midpoint-radius disturbances.
    Also the exact variances ``sum_{i<k} sum_{j in cols} (omega Psi_i)_j^2 scale_j^2`` (functional mode).

    The matrix recurrences run on integers over a common denominator (no gcd per operation)."""
    A, B, c = _affine_system(cl)
    rows = _rows(cl)
    m, n, q = 2 * cl.n, cl.n, len(rows)
    dv = cl.n_disturbances
    Ai, dA = _scaled_ints(A)
    Oi, dO = _scaled_ints([r[2] for r in rows])
    Di, dD = _scaled_ints([r[3] for r in rows]) if dv else (np.zeros((q, 0), dtype=object), 1)
    const = [r[4] for r in rows]
    verts = [_scaled_ints([[a, b] for a, b in poly]) for poly in polygons]
    mid_i, dM = _scaled_ints([[(a + b) / 2 for a, b in Vq]]) if dv else (np.zeros((1, 0), dtype=object), 1)
    rad_i, dR = _scaled_ints([[(b - a) / 2 for a, b in Vq]]) if dv else (np.zeros((1, 0), dtype=object), 1)
    mid_i, rad_i = mid_i[0], rad_i[0]
    sc2 = [Fraction(float(s)) ** 2 for s in scales]
    s2i, dS = _scaled_ints([sc2]) if sc2 else (np.zeros((1, 0), dtype=object), 1)
    s2i = s2i[0]
    Phi, dPhi = np.array([[int(i == j) for j in range(m)] for i in range(m)], dtype=object), 1
    if dv:
        Psi, dPsi = _scaled_ints(B)
    d = [Fraction(0)] * m
    # direct terms (same for every step): const + D mid ± |D| rad
    direct_c = [const[r] + Fraction(int(sum(Di[r, l] * mid_i[l] for l in range(dv))), dD * dM) for r in range(q)]
    direct_s = [Fraction(int(sum(abs(Di[r, l]) * rad_i[l] for l in range(dv))), dD * dR) for r in range(q)]
    gen_lo = [Fraction(0)] * q
    gen_hi = [Fraction(0)] * q
    var = [Fraction(0)] * q
    out_lo, out_hi, out_var = [], [], []
    for k in range(T + 1):
        rowphi = Oi.dot(Phi) if m else np.zeros((q, 0), dtype=object)  # over dO * dPhi
        sup = [0] * q
        inf = [0] * q
        scale_v = 1
        for vi, dV in verts:
            scale_v = math.lcm(scale_v, dV)
        for j, (vi, dV) in enumerate(verts):
            f = scale_v // dV
            for r in range(q):
                vals = [rowphi[r, j] * a * f + rowphi[r, n + j] * b * f for a, b in vi]
                sup[r] += max(vals)
                inf[r] += min(vals)
        den = dO * dPhi * scale_v
        lo_k, hi_k = [], []
        for r in range(q):
            centre = sum((Fraction(int(Oi[r, i]), dO) * d[i] for i in range(m) if Oi[r, i]), Fraction(0))
            centre += direct_c[r]
            lo_k.append(Fraction(int(inf[r]), den) + centre - direct_s[r] + gen_lo[r])
            hi_k.append(Fraction(int(sup[r]), den) + centre + direct_s[r] + gen_hi[r])
        out_lo.append(lo_k)
        out_hi.append(hi_k)
        out_var.append(list(var))
        if k == T:
            break
        if dv:
            g = Oi.dot(Psi)  # over dO * dPsi
            for r in range(q):
                ctr = sum(g[r, l] * mid_i[l] for l in range(dv))
                spr = sum(abs(g[r, l]) * rad_i[l] for l in range(dv))
                gen_lo[r] += Fraction(int(ctr), dO * dPsi * dM) - Fraction(int(spr), dO * dPsi * dR)
                gen_hi[r] += Fraction(int(ctr), dO * dPsi * dM) + Fraction(int(spr), dO * dPsi * dR)
                if len(cols):
                    v2 = sum(g[r, l] ** 2 * s2i[t] for t, l in enumerate(cols))
                    var[r] += Fraction(int(v2), (dO * dPsi) ** 2 * dS)
            Psi, dPsi = Ai.dot(Psi), dPsi * dA
        d = [sum((Fraction(int(Ai[i, j]), dA) * d[j] for j in range(m) if Ai[i, j]), Fraction(0)) + c[i]
             for i in range(m)]
        Phi, dPhi = Ai.dot(Phi), dPhi * dA
    return rows, out_lo, out_hi, out_var


def _affine_witness(cl: ClosedLoop, polygons, Vlo, Vhi, group, index, step, upper) -> dict:
    """The initial pair (a vertex per component) and disturbance sequence that extremise one row at
    ``step`` (floats; an illustration of the failure, exact for an affine loop up to rounding)."""
    A, B, c = _affine_system(cl)
    rows = _rows(cl)
    r = next(i for i, row in enumerate(rows) if row[0] == group and row[1] == index)
    A = np.array(A, dtype=float)
    B = np.array(B, dtype=float).reshape(2 * cl.n, cl.n_disturbances)
    sign = 1.0 if upper else -1.0
    omega = sign * np.array(rows[r][2], dtype=float)
    n = cl.n
    seq = []
    powers = [omega]
    for _ in range(step):
        powers.append(powers[-1] @ A)
    final = powers[step]
    x0, xh0 = [], []
    for j, poly in enumerate(polygons):
        vals = [final[j] * float(a) + final[n + j] * float(b) for a, b in poly]
        a, b = poly[int(np.argmax(vals))]
        x0.append(float(a))
        xh0.append(float(b))
    for t in range(step):  # v_t enters through omega A^(step-1-t) B
        g = powers[step - 1 - t] @ B
        seq.append(np.where(g >= 0, Vhi, Vlo).tolist())
    return {"state": x0, "estimate": xh0, "disturbances": seq, "disturbance_names": list(cl.names[2 * n:])}


# --------------------------------------------------------- interval path (polynomial F)
class _Compiled:
    """A rational polynomial as float coefficient intervals, for outward-rounded evaluation."""

    def __init__(self, q: _Q):
        self.q = q
        self.exps = np.array(list(q.terms.keys()), dtype=np.int64).reshape(-1, q.nv)
        self.clo, self.chi = _qarray(list(q.terms.values())) if q.terms else (np.zeros(0), np.zeros(0))

    def __call__(self, powers, shape):
        tlo, thi = np.zeros(shape), np.zeros(shape)
        for t in range(self.exps.shape[0]):
            mlo, mhi = np.full(shape, self.clo[t]), np.full(shape, self.chi[t])
            for j, e in enumerate(self.exps[t]):
                if e:
                    plo, phi = powers(j, int(e))
                    mlo, mhi = _imul(mlo, mhi, plo, phi)
            tlo, thi = _iadd(tlo, thi, mlo, mhi)
        return tlo, thi


def _pow_nonneg(a, e, rnd):
    out = a
    for _ in range(e - 1):
        out = rnd(out * a)
    return np.maximum(out, 0.0)


def _ipow(lo, hi, e):
    if e == 1:
        return lo, hi
    alo, ahi = np.abs(lo), np.abs(hi)
    if e % 2 == 0:
        top = np.maximum(_pow_nonneg(alo, e, _up), _pow_nonneg(ahi, e, _up))
        bottom = np.where(lo > 0, _pow_nonneg(alo, e, _dn), np.where(hi < 0, _pow_nonneg(ahi, e, _dn), 0.0))
        return bottom, top
    lower = np.where(lo >= 0, _pow_nonneg(alo, e, _dn), -_pow_nonneg(alo, e, _up))
    upper = np.where(hi >= 0, _pow_nonneg(ahi, e, _up), -_pow_nonneg(ahi, e, _dn))
    return lower, upper


class _Powers:
    def __init__(self, lo, hi):
        self.lo, self.hi, self.cache = lo, hi, {}

    def __call__(self, j, e):
        if (j, e) not in self.cache:
            self.cache[(j, e)] = _ipow(self.lo[:, j], self.hi[:, j], e)
        return self.cache[(j, e)]


def _error_coordinates(cl: ClosedLoop):
    """The closed loop in ``(x, e = xh - x, v)``: polynomials for ``x+``, ``e+``, ``xh``, ``y``, ``yh``, ``u``."""
    n = cl.n
    nv = len(cl.names)
    var = [_Q.var(nv, i) for i in range(nv)]
    subs = [var[i] for i in range(n)] + [var[i] + var[n + i] for i in range(n)] + var[2 * n:]
    xn = [q.compose(subs) for q in cl.true_next]
    hn = [q.compose(subs) for q in cl.est_next]
    en = [h - x for h, x in zip(hn, xn)]
    xh = [var[i] + var[n + i] for i in range(n)]
    return {"x+": xn, "e+": en, "xh": xh, "y": [q.compose(subs) for q in cl.outputs],
            "yh": [q.compose(subs) for q in cl.est_outputs], "u": [q.compose(subs) for q in cl.law]}


def _interval_cells_float(comp, cells_lo, cells_hi, Vlo, Vhi, T, n):
    """Propagate cell boxes in ``(x, e)`` for T steps; per-step bounds of every row group."""
    C = cells_lo.shape[0]
    blo, bhi = cells_lo.copy(), cells_hi.copy()
    rec = {g: (np.zeros((C, T + 1, len(comp[g]))), np.zeros((C, T + 1, len(comp[g]))))
           for g in ("xh", "y", "yh", "u")}
    boxes_lo, boxes_hi = np.zeros((C, T + 1, 2 * n)), np.zeros((C, T + 1, 2 * n))
    for k in range(T + 1):
        boxes_lo[:, k], boxes_hi[:, k] = blo, bhi
        full_lo = np.concatenate([blo, np.broadcast_to(Vlo, (C, Vlo.size))], axis=1)
        full_hi = np.concatenate([bhi, np.broadcast_to(Vhi, (C, Vhi.size))], axis=1)
        powers = _Powers(full_lo, full_hi)
        for g in ("xh", "y", "yh", "u"):
            for i, p in enumerate(comp[g]):
                rec[g][0][:, k, i], rec[g][1][:, k, i] = p(powers, (C,))
        if k == T:
            break
        nlo, nhi = np.zeros_like(blo), np.zeros_like(bhi)
        for i, p in enumerate(comp["x+"] + comp["e+"]):
            nlo[:, i], nhi[:, i] = p(powers, (C,))
        blo, bhi = nlo, nhi
    lo = {"x": boxes_lo[:, :, :n], "xh": rec["xh"][0], "y": rec["y"][0], "yh": rec["yh"][0], "u": rec["u"][0]}
    hi = {"x": boxes_hi[:, :, :n], "xh": rec["xh"][1], "y": rec["y"][1], "yh": rec["yh"][1], "u": rec["u"][1]}
    return lo, hi, boxes_lo, boxes_hi


_GRID = 2 ** 400  # the rational validation rounds outward to multiples of 2^-400 (bounded sizes)


def _grid_dn(q: Fraction) -> Fraction:
    return Fraction(math.floor(q * _GRID), _GRID)


def _grid_up(q: Fraction) -> Fraction:
    return Fraction(math.ceil(q * _GRID), _GRID)


def _interval_cells_exact(polys, cell_lo, cell_hi, Vq, T, n):
    """Rational natural interval extension for one cell (validation of the float path): exact
    operations, each result rounded outward to the grid ``2^-400`` so the numbers stay small."""

    def ipow(lo, hi, e):
        cands = [lo ** e, hi ** e]
        if e % 2 == 0 and lo < 0 < hi:
            cands.append(Fraction(0))
        return _grid_dn(min(cands)), _grid_up(max(cands))

    def imul(a, b):
        prods = [a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]]
        return _grid_dn(min(prods)), _grid_up(max(prods))

    def ev(q, box):
        tlo = thi = Fraction(0)
        for k, c in q.terms.items():
            m = (c, c)
            for j, e in enumerate(k):
                if e:
                    m = imul(m, ipow(box[j][0], box[j][1], e))
            tlo, thi = tlo + m[0], thi + m[1]
        return tlo, thi

    box = [(Fraction(a), Fraction(b)) for a, b in zip(cell_lo, cell_hi)]
    out = {g: [] for g in ("x", "xh", "y", "yh", "u")}
    for k in range(T + 1):
        full = box + list(Vq)
        out["x"].append(box[:n])
        for g in ("xh", "y", "yh", "u"):
            out[g].append([ev(q, full) for q in polys[g]])
        if k == T:
            break
        box = [ev(q, full) for q in polys["x+"] + polys["e+"]]
    return out


# ============================================================ checks and margins
_EXIT, _UNSAFE, _INPUT = "exit", "unsafe", "input"


def _condition_margins(sub: Subsystem, lo, hi, domain, input_bounds):
    """Margins per step (leading axes kept): exits of x and xh, unsafe separation, inputs (k < T)."""
    X = sub.state_set
    xl, xh_ = lo["x"], hi["x"]
    el, eh = lo["xh"], hi["xh"]
    exit_m = np.minimum.reduce([np.min(xl - X.lower, axis=-1), np.min(X.upper - xh_, axis=-1),
                                np.min(el - X.lower, axis=-1), np.min(X.upper - eh, axis=-1)])
    seps = []
    for b in sub.unsafe_set.boxes:
        seps.append(np.max(np.maximum(b.lower - xh_, xl - b.upper), axis=-1))
    unsafe_m = np.min(np.stack(seps, axis=-1), axis=-1)
    if lo["u"].shape[-1]:
        U = sub.input_set
        input_m = np.minimum(np.min(lo["u"] - U.lower, axis=-1), np.min(U.upper - hi["u"], axis=-1))
        input_m[..., -1] = np.inf  # u(T) is never applied
    else:
        input_m = np.full(exit_m.shape, np.inf)
    fail = unsafe_m <= 0
    if domain == "strict":
        fail |= exit_m < 0
    if input_bounds:
        fail |= input_m < 0
    return {_EXIT: exit_m, _UNSAFE: unsafe_m, _INPUT: input_m}, fail


def _enforced_margin(margins, domain, input_bounds):
    parts = [margins[_UNSAFE]]
    if domain == "strict":
        parts.append(margins[_EXIT])
    if input_bounds:
        parts.append(margins[_INPUT])
    return np.minimum.reduce(parts)


def _fmt(v) -> str:
    return f"{float(v):.6g}"


def _describe_failure(sub: Subsystem, lo, hi, k, domain, input_bounds) -> str:
    """Text for the worst failing condition at step ``k`` (arrays of shape (T+1, .))."""
    X = sub.state_set
    worst = None  # (violation, text)

    def consider(amount, text):
        nonlocal worst
        if worst is None or amount > worst[0]:
            worst = (amount, text)

    if domain == "strict":
        for group, label in (("x", ""), ("xh", "estimate ")):
            names = sub.states if group == "x" else tuple(hat(s) for s in sub.states)
            for i, name in enumerate(names):
                below = X.lower[i] - lo[group][k, i]
                above = hi[group][k, i] - X.upper[i]
                if below > 0:
                    consider(below, f"step {k}: {label}{name} leaves X below {_fmt(X.lower[i])} by {_fmt(below)}")
                if above > 0:
                    consider(above, f"step {k}: {label}{name} leaves X above {_fmt(X.upper[i])} by {_fmt(above)}")
    for bi, b in enumerate(sub.unsafe_set.boxes):
        sep = np.max(np.maximum(b.lower - hi["x"][k], lo["x"][k] - b.upper))
        if sep <= 0:
            box = " x ".join(f"[{_fmt(a)}, {_fmt(c)}]" for a, c in zip(b.lower, b.upper))
            consider(-sep + 1e-300, f"step {k}: the state's tube (box hull) meets unsafe box {bi} {box} "
                                    f"(overlap {_fmt(-sep)} along every coordinate)")
    if input_bounds and k < lo["x"].shape[0] - 1:
        U = sub.input_set
        for j, name in enumerate(sub.inputs):
            below = U.lower[j] - lo["u"][k, j]
            above = hi["u"][k, j] - U.upper[j]
            if below > 0:
                consider(below, f"step {k}: input {name} leaves U below {_fmt(U.lower[j])} by {_fmt(below)}")
            if above > 0:
                consider(above, f"step {k}: input {name} leaves U above {_fmt(U.upper[j])} by {_fmt(above)}")
    return worst[1] if worst else f"step {k}: a condition fails"


def _failing_side(sub, lo, hi, k, domain, input_bounds):
    """(group, index, upper?) of the worst failing exit/input row at step k, or None (unsafe)."""
    X = sub.state_set
    best = None
    if domain == "strict":
        for group in ("x", "xh"):
            for i in range(sub.n_states):
                for upper, amount in ((False, X.lower[i] - lo[group][k, i]), (True, hi[group][k, i] - X.upper[i])):
                    if amount > 0 and (best is None or amount > best[0]):
                        best = (amount, group, i, upper)
    if input_bounds and k < lo["x"].shape[0] - 1:
        U = sub.input_set
        for j in range(len(sub.inputs)):
            for upper, amount in ((False, U.lower[j] - lo["u"][k, j]), (True, hi["u"][k, j] - U.upper[j])):
                if amount > 0 and (best is None or amount > best[0]):
                    best = (amount, "u", j, upper)
    return None if best is None else best[1:]


# ========================================================================= results
def _boxes(names, lo, hi) -> tuple:
    return tuple(Box(tuple(names), lo[k], np.maximum(lo[k], hi[k])) for k in range(lo.shape[0]))


@dataclass(frozen=True, eq=False)
class TubeResult:
    """A tube certificate of one subsystem (type) over the horizon ``T`` (SPEC 2.4).

    The probability is handed out only when ``status`` is verified (:attr:`delta`,
    :meth:`bound`); the tube's boxes and margins are kept for failed results too (they show
    where and by how much it fails).

    .. math::

        R_0 \\supseteq I_0,\\quad R_{k+1} \\supseteq F(R_k, W', N_r),\\quad
        R_k \\cap (X_b \\times X) = \\emptyset\\ \\text{and (strict)}\\ R_k \\subseteq X \\times X
        \\ (k \\le T)\\ \\Rightarrow\\ P(\\text{failure within } T) \\le T \\sum_j P(|\\xi_j| > r_j)

    Attributes
    ----------
    subsystem : str
        The subsystem (type) name.
    status : CertificateStatus
        ``verified`` only when every check and the independent validation passed.
    reason : str
        What passed, or why not.
    horizon, domain, input_bounds
        ``T``, ``"strict"``/``"assumed"``, whether ``l(xh, wh) in U`` was checked.
    method : str
        ``affine (...)`` or ``interval (... cells)``.
    truncation : {"box", "functional"}
        ``box``: SPEC 2.4's per-sample truncation; ``functional``: per-bound Gaussian tails (see
        :func:`compute_tube`).
    radius : float or None
        The common radius in standard deviations (None when the radii differ, or when no noise
        component is Gaussian: every noise is bounded and used whole).
    radii : dict
        ``{Gaussian noise component: radius}``.
    internal_box : Box or None
        ``W'``, the box of ``w`` and of ``wh`` (each internal input) the tube assumes.
    state_boxes, estimate_boxes : tuple of Box
        Outer boxes of ``x`` and of ``xh`` over ``R_k``, ``k = 0..T``.
    output_ranges, estimate_output_ranges : ndarray, shape (T+1, outputs, 2)
        Ranges of each ``h1(x)`` and ``h1(xh)`` over ``R_k`` (what the neighbours receive).
    input_ranges : ndarray, shape (T, inputs, 2)
        Ranges of ``l(xh, wh)`` over ``R_k x W'``, ``k < T``.
    margin : float
        The smallest margin of the enforced conditions (negative: by how much it fails).
    margins : dict
        Per condition: ``exit`` (distance of the x and xh bounds inside X), ``unsafe``
        (coordinate separation from the nearest unsafe box), ``input`` (inside U, ``k < T``).
    failure_step, failure : int or None, str or None
        The first step where a condition fails and the face/condition, e.g.
        ``"step 3: d leaves X below 0 by 0.02"``.
    witness : dict or None
        Affine tubes that fail: the initial pair and disturbances that attain the failing bound.
    components : int
        Number of Gaussian noise components (that enter the closed loop).
    events : int
        Number of terms of the tail bound (``T * components`` for the box truncation; the one-sided
        bound events for the functional one).
    cells : int
        Cells of ``I0`` (1 for the affine path).
    validation : dict
        ``rational`` (exact recomputation contained), ``max_rounding_slack``, ``samples``,
        ``sample_escapes``.
    timings : dict
        Seconds: ``tube``, ``search``, ``validation``.
    """

    subsystem: str
    status: CertificateStatus
    reason: str
    horizon: int
    domain: str
    input_bounds: bool
    method: str
    truncation: str
    radius: float | None
    radii: dict
    internal_box: Box | None
    state_boxes: tuple
    estimate_boxes: tuple
    output_ranges: np.ndarray
    estimate_output_ranges: np.ndarray
    input_ranges: np.ndarray
    margin: float
    margins: dict
    failure_step: int | None = None
    failure: str | None = None
    witness: dict | None = None
    components: int = 0
    events: int = 0
    cells: int = 1
    validation: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    _tail: float | None = None

    @property
    def verified(self) -> bool:
        """Whether the tube passed and was validated (:func:`validate_tube`)."""
        return self.status is CertificateStatus.VERIFIED

    @property
    def passed(self) -> bool:
        """Whether the tube checks hold (before or without the independent validation)."""
        return self.failure_step is None and self.failure is None

    @property
    def delta(self) -> float:
        """``T * sum_j P(|xi_j| > r_j)`` (verified results only; raises ModelError otherwise)."""
        if not self.verified:
            raise ModelError(f"no bound: the tube certificate of {self.subsystem!r} is {self.status.value} "
                             f"({self.reason})")
        return float(self._tail)

    def bound(self) -> Bound:
        """The verified tail bound as a labelled :class:`~netbarrier.bounds.Bound` ("tube, SPEC 2.4")."""
        value = self.delta
        event = "this subsystem's state enters X_b"
        if self.domain == "strict":
            event += " or its state or estimate leaves X"
        if self.input_bounds:
            event += " or an input leaves U"
        event += " within T, while its internal inputs stay in W'"
        branch = ("T * sum_j erfc(r_j / sqrt 2)" if self.truncation == "box"
                  else "(#bound events) * erfc(c / sqrt 2) / 2 (functional truncation)")
        return Bound(value, "tube, SPEC 2.4", branch, event,
                     {"horizon": self.horizon, "radii": dict(self.radii), "truncation": self.truncation,
                      "events": self.events, "gaussian_components": self.components, "margin": self.margin}, value)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the result: status, radii, δ (verified only), margins, the boxes per step, the validation and the timings."""
        return {"subsystem": self.subsystem, "status": self.status.value, "reason": self.reason,
                "kind": "tube", "theorem": "tube, SPEC 2.4", "horizon": self.horizon, "domain": self.domain,
                "input_bounds": self.input_bounds, "method": self.method, "truncation": self.truncation,
                "radius": self.radius, "radii": dict(self.radii), "events": self.events,
                "delta": self._tail if self.verified else None,
                "internal_box": None if self.internal_box is None else
                [self.internal_box.lower.tolist(), self.internal_box.upper.tolist()],
                "margin": self.margin, "margins": dict(self.margins), "failure_step": self.failure_step,
                "failure": self.failure, "components": self.components, "cells": self.cells,
                "state_boxes": [[b.lower.tolist(), b.upper.tolist()] for b in self.state_boxes],
                "estimate_boxes": [[b.lower.tolist(), b.upper.tolist()] for b in self.estimate_boxes],
                "output_ranges": self.output_ranges.tolist(),
                "estimate_output_ranges": self.estimate_output_ranges.tolist(),
                "validation": dict(self.validation), "timings": dict(self.timings)}


# ==================================================================== one tube
@dataclass
class _Setup:
    cl: ClosedLoop
    polygons: list
    Vlo: np.ndarray
    Vhi: np.ndarray
    radii: dict | None  # Gaussian component name -> radius (None: no Gaussian component)
    W: Box | None
    truncation: str = "box"
    functional: tuple | None = None  # (c, Gaussian columns of v, scales, counted rows)


def _setup(cl: ClosedLoop, internal_box, radius, truncation="box", input_bounds=False) -> _Setup:
    sub = cl.subsystem
    if cl.p:
        W = internal_box if internal_box is not None else sub.internal_input_set
        if not isinstance(W, Box) or W.variables != sub.internal_inputs:
            raise ModelError(f"the internal-input box W' of {sub.name!r} must be a Box over "
                             f"{list(sub.internal_inputs)}")
        wlo, whi = np.array(W.lower, float), np.array(W.upper, float)
    else:
        W, wlo, whi = None, np.zeros(0), np.zeros(0)
    if truncation not in ("box", "functional"):
        raise ModelError(f"truncation must be 'box' (SPEC 2.4) or 'functional', got {truncation!r}")
    radii = _radii(radius, cl.components)
    functional = None
    if truncation == "functional":
        if not cl.affine:
            raise ModelError(f"the functional truncation needs an affine closed loop (its noise part is then "
                             f"Gaussian); {sub.name!r} is polynomial: use truncation 'box'")
        values = {r for c, r in zip(cl.components, radii) if c.gaussian}
        if len(values) > 1:
            raise ModelError("the functional truncation takes one radius c (standard deviations of each bound's "
                             "noise part), not one per component")
        cols = [2 * cl.p + j for j, c in enumerate(cl.components) if c.gaussian]
        scales = [c.scale for c in cl.components if c.gaussian]
        functional = (values.pop() if values else 0.0, cols, scales,
                      _guaranteed_rows(cl, _rows(cl), input_bounds))
    lo, hi = [wlo, wlo], [whi, whi]
    for c, r in zip(cl.components, radii):
        if c.gaussian:
            rho = float(_up(r * c.scale)) if r > 0 and truncation == "box" else 0.0
            lo.append(np.array([-rho]))
            hi.append(np.array([rho]))
        else:
            lo.append(np.array([c.lower]))
            hi.append(np.array([c.upper]))
    gauss = {c.name: r for c, r in zip(cl.components, radii) if c.gaussian}
    return _Setup(cl, _polygons(sub, cl.exact_estimate), np.concatenate(lo), np.concatenate(hi),
                  gauss or None, W, truncation, functional)


def _initial_cells(cl: ClosedLoop):
    """The ``(x, e)`` box of ``I0`` (one cell) and the data to test whether a cell meets ``I0``."""
    pairs = cl.subsystem.initial_pairs
    xs = pairs.state_box()
    if cl.exact_estimate:
        el = eh = np.zeros(cl.n)
    else:
        eb = pairs.error_box()
        el, eh = eb.lower, eb.upper
    lo = np.concatenate([xs.lower, el])[None, :]
    hi = np.concatenate([xs.upper, eh])[None, :]
    return lo, hi


def _cells_meet_I0(cl, lo, hi):
    if cl.exact_estimate:
        return np.ones(lo.shape[0], dtype=bool)
    n = cl.n
    est = cl.subsystem.initial_pairs.estimate
    # exists x in [xl, xu], e in [el, eu] with x + e in [hl, hu]  (per component; I0 is a product)
    return np.all((lo[:, :n] + lo[:, n:] <= est.upper) & (hi[:, :n] + hi[:, n:] >= est.lower), axis=1)


def _interval_tube(setup: _Setup, T, domain, input_bounds, max_cells) -> tuple[_Raw, str | None, int | None]:
    cl = setup.cl
    sub = cl.subsystem
    n = cl.n
    comp = {g: [_Compiled(q) for q in qs] for g, qs in _error_coordinates(cl).items()}
    pending_lo, pending_hi = _initial_cells(cl)
    widths0 = np.maximum(pending_hi[0] - pending_lo[0], 1e-300)
    done = []  # (lo dict, hi dict, boxes_lo, boxes_hi, cells_lo, cells_hi)
    worst = None  # (margin, text, step)
    total = 1
    while pending_lo.shape[0]:
        lo, hi, blo, bhi = _interval_cells_float(comp, pending_lo, pending_hi, setup.Vlo, setup.Vhi, T, n)
        # the estimate at step 0 also lies in the initial-estimate box (I0)
        if not cl.exact_estimate:
            est = sub.initial_pairs.estimate
            lo["xh"][:, 0] = np.maximum(lo["xh"][:, 0], est.lower)
            hi["xh"][:, 0] = np.minimum(hi["xh"][:, 0], est.upper)
        margins, fail = _condition_margins(sub, lo, hi, domain, input_bounds)
        bad = fail.any(axis=1)
        good = ~bad
        if good.any():
            done.append(({g: v[good] for g, v in lo.items()}, {g: v[good] for g, v in hi.items()},
                         blo[good], bhi[good]))
        if not bad.any():
            break
        enforced = _enforced_margin(margins, domain, input_bounds)
        idx = np.flatnonzero(bad)
        cell_worst = idx[np.argmax(enforced[idx].min(axis=1))]  # the failing cell closest to passing
        step = int(np.flatnonzero(fail[cell_worst])[0])
        text = _describe_failure(sub, {g: v[cell_worst] for g, v in lo.items()},
                                 {g: v[cell_worst] for g, v in hi.items()}, step, domain, input_bounds)
        m = float(enforced[cell_worst].min())
        if worst is None or m > worst[0]:
            worst = (m, text, step)
        widths = (pending_hi[idx] - pending_lo[idx]) / widths0
        if np.all(widths.max(axis=1) <= 1e-9):
            raw = _hull_raw(done, lo, hi, total)
            return raw, (f"unverified: the tube fails even on degenerate cells of I0 (the failure comes from the "
                         f"disturbances or is real): {text}"), step
        total += idx.size  # each failing cell becomes two
        if total > max_cells:
            raw = _hull_raw(done, lo, hi, total)
            return raw, (f"unverified: subdivision budget exceeded ({total} cells of I0 needed, limit max_cells = "
                         f"{max_cells}); the closest failing cell: {worst[1]}"), worst[2]
        dim = np.argmax(widths, axis=1)
        lo_a, hi_a = pending_lo[idx].copy(), pending_hi[idx].copy()
        mid = (lo_a[np.arange(idx.size), dim] + hi_a[np.arange(idx.size), dim]) / 2
        hi_left, lo_right = hi_a.copy(), lo_a.copy()
        hi_left[np.arange(idx.size), dim] = mid
        lo_right[np.arange(idx.size), dim] = mid
        new_lo = np.concatenate([lo_a, lo_right])
        new_hi = np.concatenate([hi_left, hi_a])
        keep = _cells_meet_I0(cl, new_lo, new_hi)
        total -= int((~keep).sum())
        pending_lo, pending_hi = new_lo[keep], new_hi[keep]
    lo = {g: np.concatenate([d[0][g] for d in done]) for g in done[0][0]}
    hi = {g: np.concatenate([d[1][g] for d in done]) for g in done[0][1]}
    blo = np.concatenate([d[2] for d in done])
    bhi = np.concatenate([d[3] for d in done])
    hull_lo = {g: v.min(axis=0) for g, v in lo.items()}
    hull_hi = {g: v.max(axis=0) for g, v in hi.items()}
    raw = _Raw(hull_lo, hull_hi, f"interval (natural extension in (x, xh - x), {blo.shape[0]} cells of I0)",
               blo.shape[0], cell_boxes=(blo, bhi))
    return raw, None, None


def _hull_raw(done, lo, hi, total) -> _Raw:
    """The hull over the passed and the current cells (a failed interval tube, for reporting)."""
    los = [d[0] for d in done] + [lo]
    his = [d[1] for d in done] + [hi]
    hull_lo = {g: np.min(np.concatenate([d[g] for d in los]), axis=0) for g in lo}
    hull_hi = {g: np.max(np.concatenate([d[g] for d in his]), axis=0) for g in hi}
    return _Raw(hull_lo, hull_hi, f"interval (natural extension in (x, xh - x), {total} cells of I0)", total)


def _check_args(horizon, domain, max_cells):
    T = _horizon(horizon)
    if domain not in ("strict", "assumed"):
        raise ModelError(f"domain must be 'strict' or 'assumed', got {domain!r}")
    if isinstance(max_cells, bool) or not isinstance(max_cells, (int, np.integer)) or max_cells < 1:
        raise ModelError(f"max_cells (the subdivision budget) must be a positive integer, got {max_cells!r}")
    return T


def _compute(cl: ClosedLoop, T, radius, internal_box, domain, input_bounds, method, max_cells, truncation="box"):
    setup = _setup(cl, internal_box, radius, truncation, input_bounds)
    start = time.perf_counter()
    if method not in ("auto", "affine", "interval"):
        raise ModelError(f"method must be 'auto', 'affine' or 'interval', got {method!r}")
    if method == "affine" and not cl.affine:
        raise ModelError(f"the closed loop of {cl.subsystem.name!r} is not affine; use method 'interval' or 'auto'")
    if truncation == "functional" and method == "interval":
        raise ModelError("the functional truncation needs the affine method")
    use_affine = cl.affine and method != "interval"
    fail_text, fail_step = None, None
    if use_affine:
        raw = _affine_float(cl, setup.polygons, setup.Vlo, setup.Vhi, T, setup.functional)
    else:
        raw, fail_text, fail_step = _interval_tube(setup, T, domain, input_bounds, max_cells)
    sub = cl.subsystem
    margins_k, fail = _condition_margins(sub, raw.lo, raw.hi, domain, input_bounds)
    if fail_text is None and fail.any():
        fail_step = int(np.flatnonzero(fail)[0])
        fail_text = _describe_failure(sub, raw.lo, raw.hi, fail_step, domain, input_bounds)
        if use_affine:
            side = _failing_side(sub, raw.lo, raw.hi, fail_step, domain, input_bounds)
            if side is not None:
                raw.witness = _affine_witness(cl, setup.polygons, setup.Vlo, setup.Vhi, side[0], side[1],
                                              fail_step, side[2])
                w = raw.witness
                pair = ", ".join(f"{s}={_fmt(v)}" for s, v in zip(sub.states, w["state"]))
                pair += "; " + ", ".join(f"{hat(s)}={_fmt(v)}" for s, v in zip(sub.states, w["estimate"]))
                fail_text += f" (attained from the initial pair {pair} with extreme disturbances)"
    margins = {key: float(np.min(v)) for key, v in margins_k.items()}
    margin = float(np.min(_enforced_margin(margins_k, domain, input_bounds)))
    return setup, raw, margins, margin, fail_step, fail_text, time.perf_counter() - start


def _tail_of(cl, setup, raw, T) -> float:
    if setup.radii is None:
        return 0.0  # every noise component is bounded and used whole
    if setup.truncation == "functional":
        return functional_tail_bound(raw.events, setup.functional[0])
    return tail_bound(cl.components, {c.name: setup.radii.get(c.name, 0.0) for c in cl.components}, T)


def _result(cl, setup, raw, T, domain, input_bounds, margins, margin, fail_step, fail_text, status, reason,
            validation=None, timings=None) -> TubeResult:
    sub = cl.subsystem
    lo, hi = raw.lo, raw.hi
    radii = setup.radii
    common = None
    if radii is not None and len(set(radii.values())) == 1:
        common = next(iter(radii.values()))
    return TubeResult(
        subsystem=sub.name, status=status, reason=reason, horizon=T, domain=domain, input_bounds=input_bounds,
        method=raw.method, truncation=setup.truncation, radius=common, radii=dict(radii or {}),
        internal_box=setup.W,
        state_boxes=_boxes(sub.states, lo["x"], hi["x"]),
        estimate_boxes=_boxes(tuple(hat(s) for s in sub.states), lo["xh"], hi["xh"]),
        output_ranges=np.stack([lo["y"], hi["y"]], axis=-1),
        estimate_output_ranges=np.stack([lo["yh"], hi["yh"]], axis=-1),
        input_ranges=np.stack([lo["u"][:T], hi["u"][:T]], axis=-1),
        margin=margin, margins=margins, failure_step=fail_step, failure=fail_text, witness=raw.witness,
        components=sum(c.gaussian for c in cl.components),
        events=raw.events if setup.truncation == "functional" else T * sum(c.gaussian for c in cl.components),
        cells=raw.cells, validation=validation or {}, timings=timings or {}, _tail=_tail_of(cl, setup, raw, T))


def compute_tube(sub: Subsystem, est: Estimator, ctrl: Controller | None, horizon: int, radius=0.0,
                 internal_box: Box | None = None, domain: str = "strict", input_bounds: bool = False,
                 method: str = "auto", max_cells: int = MAX_CELLS, closed: ClosedLoop | None = None,
                 truncation: str = "box") -> TubeResult:
    """The rigorous tube at a fixed radius, checked but not validated (status ``unverified`` at best).

    Parameters
    ----------
    sub, est, ctrl
        The subsystem, its estimator and controller (``ctrl`` None only without inputs).
    horizon : int
        ``T``.
    radius : float, (float, float) or dict
        Truncation radius in standard deviations: common, ``(process, measurement)`` or
        ``{noise component: r}``.  Functional truncation: the one number ``c``.
    internal_box : Box, optional
        ``W'`` for ``w`` and ``wh`` (default: the subsystem's ``W``).
    domain : {"strict", "assumed"}
        Strict also requires ``R_k ⊆ X x X``.
    input_bounds : bool
        Also require ``l(xh, wh) in U`` for ``k < T``.
    method : {"auto", "affine", "interval"}
        ``auto``: the exact affine path when the closed loop is affine, else intervals.
    max_cells : int
        Subdivision budget of ``I0`` (interval path).
    closed : ClosedLoop, optional
        A precomputed :func:`closed_loop` (saves the exact composition in searches).
    truncation : {"box", "functional"}
        ``box`` (SPEC 2.4): every noise sample ``|xi_j(k)| <= r_j sigma_j``.  ``functional`` (affine
        closed loops, an extension): every bound's Gaussian noise part
        ``N_{omega,k} = omega sum_i A^i G xi`` (exactly ``N(0, s^2)``) within ``± c s``; on that
        event the same induction holds and ``P <= (#events) erfc(c/sqrt 2)/2``.

    Returns
    -------
    TubeResult
        ``unverified`` with reason "checks pass, not validated" or with the failing step and face.
    """
    T = _check_args(horizon, domain, max_cells)
    cl = closed or closed_loop(sub, est, ctrl)
    setup, raw, margins, margin, fstep, ftext, secs = _compute(cl, T, radius, internal_box, domain,
                                                               bool(input_bounds), method, max_cells, truncation)
    reason = "the tube checks pass; not yet validated (validate_tube)" if ftext is None else ftext
    res = _result(cl, setup, raw, T, domain, bool(input_bounds), margins, margin, fstep, ftext,
                  CertificateStatus.UNVERIFIED, reason, timings={"tube": secs})
    object.__setattr__(res, "_raw", (cl, setup, raw))
    return res


# ==================================================================== validation
def _sample_noise(c: NoiseComponent, rho_lo, rho_hi, shape, rng):
    extreme = rng.random(shape) < 0.5
    side = np.where(rng.random(shape) < 0.5, rho_lo, rho_hi)
    if c.gaussian:
        inner = np.clip(rng.standard_normal(shape) * c.scale, rho_lo, rho_hi)
    else:
        inner = rho_lo + (rho_hi - rho_lo) * rng.random(shape)
    return np.where(extreme, side, inner)


def _random_runs(cl: ClosedLoop, setup: _Setup, T, samples, rng):
    """Starts (the vertices of ``I0`` and ``samples`` random pairs) and disturbance sequences: ``w, wh``
    in ``W'`` and bounded noise in its support (half of the draws at the ends); Gaussian noise in
    ``[-r s, r s]`` (box mode, half at the ends) or, functional mode, ``scale_j * eta`` with the whole
    whitened sequence ``eta`` in the ball ``|eta|_2 <= c`` (half on its sphere), so every bound's noise
    part is within ``c s`` (Cauchy-Schwarz)."""
    pairs = cl.subsystem.initial_pairs
    if cl.exact_estimate:
        verts = pairs.state.corners()
        xs = pairs.state.sample(samples, rng)
        starts = np.concatenate([np.concatenate([verts, verts], axis=1), np.concatenate([xs, xs], axis=1)])
    else:
        verts = pairs.vertices(limit=256)
        x0, xh0 = pairs.sample((samples,), rng)
        starts = np.concatenate([verts, np.concatenate([np.stack(x0, 1), np.stack(xh0, 1)], axis=1)])
    M, p, dv = starts.shape[0], cl.p, setup.Vlo.size
    vseq = np.zeros((M, T + 1, dv))
    for j in range(dv):
        lo, hi = setup.Vlo[j], setup.Vhi[j]
        c = cl.components[j - 2 * p] if j >= 2 * p else NoiseComponent("w", "input", False, 0.0, lo, hi)
        vseq[:, :, j] = _sample_noise(c, lo, hi, (M, T + 1), rng)
    if setup.functional is not None:
        gj = [j for j, c in enumerate(cl.components) if c.gaussian]
        if gj:
            eta = rng.standard_normal((M, T * len(gj)))
            eta /= np.maximum(np.linalg.norm(eta, axis=1, keepdims=True), 1e-300)
            radius = setup.functional[0] * np.where(rng.random(M) < 0.5, 1.0,
                                                    rng.random(M) ** (1.0 / (T * len(gj))))
            eta *= radius[:, None] * (1.0 - 1e-12)
            scales = np.array([cl.components[j].scale for j in gj])
            vseq[:, :T, [2 * p + j for j in gj]] = eta.reshape(M, T, len(gj)) * scales
    return starts, vseq


def _witness_runs(cl: ClosedLoop, setup: _Setup, T):
    """Affine loops: for every row, side and step ``k >= 1`` the initial pair (a vertex per component)
    and disturbances that attain the bound (functional mode: the worst noise direction in the ball)."""
    A, B, _ = _affine_system(cl)
    rows = _rows(cl)
    n = cl.n
    A = np.array(A, dtype=float).reshape(2 * n, 2 * n)
    B = np.array(B, dtype=float).reshape(2 * n, cl.n_disturbances)
    gcols = list(setup.functional[1]) if setup.functional is not None else []
    scales = np.array(setup.functional[2]) if setup.functional is not None else np.zeros(0)
    verts = [np.array([[float(a), float(b)] for a, b in poly]) for poly in setup.polygons]
    starts, vseqs, labels = [], [], []
    for group, index, omega, direct, _ in rows:
        P = np.zeros((T + 1, 2 * n))
        P[0] = np.array(omega, dtype=float)
        for k in range(T):
            P[k + 1] = P[k] @ A
        PB = P @ B  # (T+1, dv): v_t enters omega z_k through P[k-1-t] B
        direct = np.array(direct, dtype=float)
        for sign in (1.0, -1.0):
            pick = []
            for j, V in enumerate(verts):
                vals = sign * (P[:, j, None] * V[None, :, 0] + P[:, n + j, None] * V[None, :, 1])
                pick.append(V[np.argmax(vals, axis=1)])  # (T+1, 2)
            for k in range(1, T + 1):
                if group == "u" and k == T:
                    continue
                v = np.tile(setup.Vlo, (T + 1, 1))
                g = sign * PB[k - 1::-1][:k]  # row t: P[k-1-t] B
                v[:k] = np.where(g >= 0, setup.Vhi, setup.Vlo)
                g_now = sign * direct
                v[k] = np.where(g_now > 0, setup.Vhi, np.where(g_now < 0, setup.Vlo, v[k]))
                if gcols:
                    G = g[:, gcols] * scales
                    norm = np.linalg.norm(G)
                    if norm > 0:
                        v[:k, gcols] = setup.functional[0] * G / norm * scales * (1.0 - 1e-12)
                starts.append([pk[k, 0] for pk in pick] + [pk[k, 1] for pk in pick])
                vseqs.append(v)
                labels.append((group, index, k, sign > 0))
    return np.array(starts), np.array(vseqs), labels


def _evaluate(poly, pts):
    """A model polynomial at many points, term by term over the variables it uses (its own exponents
    and coefficients; independent of the composed closed loop)."""
    out = np.zeros(pts.shape[0])
    for row, c in zip(poly.exponents, poly.coefficients):
        term = np.full(pts.shape[0], float(c))
        for j in np.flatnonzero(row):
            term = term * pts[:, j] ** int(row[j])
        out += term
    return out


def _simulate(cl: ClosedLoop, T, starts, vseq):
    """Closed-loop trajectories from ``starts`` (rows ``[x, xh]``) under the disturbance sequences
    ``vseq`` (runs x (T+1) x ``[w, wh, noise components]``), evaluated with the model's own
    polynomials (not the composed closed loop)."""
    sub, est, ctrl = cl.subsystem, cl.estimator, cl.controller
    M, n, p = starts.shape[0], cl.n, cl.p
    x, xh = starts[:, :n].copy(), starts[:, n:].copy()
    # noise substitution s = mu + L xi, as floats, for the model's polynomials
    comps_p, subs_p = _noise_parts(sub, "process")
    comps_m, subs_m = _noise_parts(sub, "measurement")
    used = {(c.kind, c.name): j for j, c in enumerate(cl.components)}
    base = 2 * p
    traj = {"x": [x], "xh": [xh], "u": [], "y": [], "yh": []}
    h1 = list(sub.internal_output)

    def outputs(states):
        pts = np.zeros((M, len(sub.space)))
        pts[:, :n] = states
        return np.stack([_evaluate(h, pts) for h in h1], axis=1) if h1 else np.zeros((M, 0))

    def noise_values(comps, subs, v):
        out = []
        for mu, terms in subs:
            val = np.full(M, float(mu))
            for kk, coef in terms.items():
                key = (comps[kk].kind, comps[kk].name)
                if key in used:
                    val = val + float(coef) * v[:, base + used[key]]
            out.append(val)
        return out

    for k in range(T + 1):
        traj["y"].append(outputs(x))
        traj["yh"].append(outputs(xh))
        v = vseq[:, k]
        w, wh = v[:, :p], v[:, p:2 * p]
        est_pts = np.zeros((M, len(est.space)))
        for i, s in enumerate(sub.states):
            est_pts[:, est.space.index(hat(s))] = xh[:, i]
        for i, name in enumerate(sub.internal_inputs):
            est_pts[:, est.space.index(hat(name))] = wh[:, i]
        u = np.stack([_evaluate(l, est_pts) for l in ctrl.law], axis=1) if ctrl is not None and ctrl.law \
            else np.zeros((M, 0))
        traj["u"].append(u)
        if k == T:
            break
        s1, s2 = noise_values(comps_p, subs_p, v), noise_values(comps_m, subs_m, v)
        pts = np.zeros((M, len(sub.space)))
        pts[:, :n] = x
        off = n
        pts[:, off:off + len(sub.inputs)] = u
        off += len(sub.inputs)
        pts[:, off:off + p] = w
        off += p
        for i, val in enumerate(s1 + s2):
            pts[:, off + i] = val
        x_next = np.stack([_evaluate(f, pts) for f in sub.dynamics], axis=1)
        if cl.exact_estimate:
            xh_next = x_next.copy()
        else:
            y2 = np.stack([_evaluate(h, pts) for h in sub.measurement], axis=1)
            est_pts[:, [est.space.index(name) for name in sub.inputs]] = u
            for i, name in enumerate(est.measurements):
                est_pts[:, est.space.index(name)] = y2[:, i]
            xh_next = np.stack([_evaluate(f, est_pts) for f in est.dynamics], axis=1)
        x, xh = x_next, xh_next
        traj["x"].append(x)
        traj["xh"].append(xh)
    return {g: np.stack(v, axis=1) for g, v in traj.items()}


def _escapes(raw, traj, T):
    """Runs leaving the bounds (relative tolerance ``_SAMPLE_TOL``) and the first one, in words."""
    bad = np.zeros(traj["x"].shape[0], dtype=bool)
    first = None
    for g in ("x", "xh", "y", "yh", "u"):
        vals = traj[g][:, :T + 1] if g != "u" else traj[g][:, :T]
        steps = vals.shape[1]
        lo, hi = raw.lo[g][:steps], raw.hi[g][:steps]
        tol = _SAMPLE_TOL * (1.0 + np.maximum(np.abs(lo), np.abs(hi)))
        out = (vals < lo[None] - tol[None]) | (vals > hi[None] + tol[None])
        if out.any():
            bad |= out.any(axis=(1, 2))
            run, k, i = np.argwhere(out)[0]
            first = first or (f"{g}[{i}] = {vals[run, k, i]:.12g} at step {k} outside "
                              f"[{lo[k, i]:.12g}, {hi[k, i]:.12g}]")
    return bad, first


def validate_tube(result: TubeResult, samples: int = 400, rng=0, validate_cells: int = 64) -> TubeResult:
    """Independent validation of the tube ``result`` from :func:`compute_tube` (SPEC 2.4); verified only if it passes.

    1. Recompute the bounds in exact rational arithmetic (affine: a forward recurrence with
       midpoint-radius disturbances; interval: exact interval arithmetic on up to
       ``validate_cells`` cells) and require the float bounds to contain them.
    2. Simulate closed-loop trajectories (seeded ``rng``) from the vertices of ``I0`` and ``samples``
       random points, with ``w, wh`` in ``W'`` (half of the draws at its ends) and truncated noise
       (half at ``±r``), using the model's own polynomials; every state, estimate, output and input
       must stay inside its bounds (relative tolerance 1e-9 for the float simulation).
    """
    if not hasattr(result, "_raw"):
        raise ModelError("validate_tube needs a result of compute_tube")
    cl, setup, raw = result._raw
    if not result.passed:
        return result
    T = result.horizon
    start = time.perf_counter()
    rng = np.random.default_rng(rng)
    Vq = [(Fraction(float(a)), Fraction(float(b))) for a, b in zip(setup.Vlo, setup.Vhi)]
    problems = []
    slack = 0.0
    if raw.cell_boxes is None:
        fun = setup.functional
        cols, scales = (fun[1], fun[2]) if fun is not None else ((), ())
        rows, ex_lo, ex_hi, ex_var = _affine_exact(cl, setup.polygons, Vq, T, cols, scales)
        c2 = Fraction(fun[0]) ** 2 if fun is not None else Fraction(0)
        idx = {}
        for r, row in enumerate(rows):
            idx.setdefault(row[0], []).append(r)
        for g, rs in idx.items():
            for col, r in enumerate(rs):
                for k in range(T + 1):
                    flo, fhi = raw.lo[g][k, col], raw.hi[g][k, col]
                    up_gap = Fraction(float(fhi)) - ex_hi[k][r]   # must cover c * s_{omega,k} (0 in box mode)
                    dn_gap = ex_lo[k][r] - Fraction(float(flo))
                    need = c2 * ex_var[k][r]
                    if up_gap < 0 or dn_gap < 0 or up_gap ** 2 < need or dn_gap ** 2 < need:
                        problems.append(f"rational recomputation: row {g}[{col}] at step {k} is "
                                        f"[{float(ex_lo[k][r])}, {float(ex_hi[k][r])}] ± {math.sqrt(need):.6g}, "
                                        f"outside the float bounds [{flo}, {fhi}]")
                    spread = math.sqrt(float(need))
                    slack = max(slack, float(dn_gap) - spread, float(up_gap) - spread)
        checked = "all rows"
    else:
        blo, bhi = raw.cell_boxes
        polys = _error_coordinates(cl)
        C = blo.shape[0]
        pick = np.unique(np.linspace(0, C - 1, min(C, validate_cells)).round().astype(int))
        comp = {g: [_Compiled(q) for q in qs] for g, qs in polys.items()}
        flo_all, fhi_all, _, _ = _interval_cells_float(comp, blo[pick, 0], bhi[pick, 0], setup.Vlo, setup.Vhi,
                                                       T, cl.n)
        for ci, c in enumerate(pick):
            ex = _interval_cells_exact(polys, blo[c, 0], bhi[c, 0], Vq, T, cl.n)
            for g in ("xh", "y", "yh", "u"):
                for k in range(T + 1):
                    for i, (a, b) in enumerate(ex[g][k]):
                        flo, fhi = flo_all[g][ci, k, i], fhi_all[g][ci, k, i]
                        if Fraction(float(flo)) > a or Fraction(float(fhi)) < b:
                            problems.append(f"rational recomputation: cell {c}, {g}[{i}] at step {k}")
                        slack = max(slack, float(a - Fraction(float(flo))), float(Fraction(float(fhi)) - b))
            for k in range(T + 1):
                for i, (a, b) in enumerate(ex["x"][k]):
                    if Fraction(float(blo[c, k, i])) > a or Fraction(float(bhi[c, k, i])) < b:
                        problems.append(f"rational recomputation: cell {c}, x[{i}] at step {k}")
        checked = f"{pick.size} of {C} cells"
    starts, vseq = _random_runs(cl, setup, T, samples, rng)
    traj = _simulate(cl, T, starts, vseq)
    bad, first = _escapes(raw, traj, T)
    escapes = int(bad.sum())
    attained = None
    if raw.cell_boxes is None:
        wstarts, wseq, labels = _witness_runs(cl, setup, T)
        wtraj = _simulate(cl, T, wstarts, wseq)
        wbad, wfirst = _escapes(raw, wtraj, T)
        if wbad.any():
            escapes += int(wbad.sum())
            first = first or wfirst
        gap = 0.0
        for run, (g, i, k, upper) in enumerate(labels):
            bound = raw.hi[g][k, i] if upper else raw.lo[g][k, i]
            gap = max(gap, abs(bound - wtraj[g][run, k, i]))
        attained = gap
    if raw.cell_boxes is not None:
        blo, bhi = raw.cell_boxes
        z = np.concatenate([traj["x"], traj["xh"] - traj["x"]], axis=2)  # (M, T+1, 2n) in (x, e)
        inside0 = np.all((z[:, None, 0] >= blo[None, :, 0] - 1e-12) & (z[:, None, 0] <= bhi[None, :, 0] + 1e-12),
                         axis=2)
        cell = np.where(inside0.any(axis=1), inside0.argmax(axis=1), -1)
        for run in np.flatnonzero(cell >= 0):
            c = cell[run]
            tol = _SAMPLE_TOL * (1.0 + np.maximum(np.abs(blo[c]), np.abs(bhi[c])))
            bad = (z[run] < blo[c] - tol) | (z[run] > bhi[c] + tol)
            if bad.any():
                escapes += 1
                k, i = np.argwhere(bad)[0]
                first = first or f"a sampled trajectory leaves its cell's tube at step {k} (coordinate {i})"
        if (cell < 0).any():
            problems.append(f"{int((cell < 0).sum())} sampled initial pairs lie in no cell of I0")
    if escapes:
        problems.append(f"{escapes} sampled trajectories leave the tube; first: {first}")
    validation = {"rational": not any(p.startswith("rational") for p in problems), "rational_checked": checked,
                  "max_rounding_slack": slack, "samples": int(starts.shape[0]), "sample_escapes": escapes,
                  "worst_case_runs": 0 if attained is None else len(labels),
                  "max_attainment_gap": None if attained is None else float(attained)}
    timings = dict(result.timings)
    timings["validation"] = time.perf_counter() - start
    if problems:
        status, reason = CertificateStatus.UNVERIFIED, "validation failed (a bug): " + "; ".join(problems[:3])
    else:
        status = CertificateStatus.VERIFIED
        if setup.radii is None:
            r = "no truncation (bounded noise)"
        elif setup.truncation == "functional":
            r = f"functional truncation c = {setup.functional[0]:.4g} ({raw.events} one-sided bound events)"
        else:
            r = "r = " + ", ".join(f"{v:.4g} ({k})" for k, v in setup.radii.items()) + " standard deviations"
        reason = (f"tube ({raw.method}) passes every check for T = {T} with {r}; smallest margin "
                  f"{result.margin:.4g}; exact recomputation contained ({checked}), {starts.shape[0]} "
                  f"sampled trajectories inside" + ("" if attained is None else
                                                    f", {len(labels)} worst-case trajectories attain the bounds "
                                                    f"(within {attained:.2g})"))
    res = _result(cl, setup, raw, T, result.domain, result.input_bounds, result.margins, result.margin,
                  result.failure_step, result.failure, status, reason, validation, timings)
    object.__setattr__(res, "_raw", (cl, setup, raw))
    return res


# =========================================================== radius search (one tube)
def _bisect(passes, tol=1e-3, top=MAX_RADIUS) -> tuple[float | None, list]:
    """Largest ``t`` in ``[0, top]`` with ``passes(t)`` (monotone; None if ``t = 0`` fails)."""
    history = []

    def ok(t):
        value = bool(passes(t))
        history.append((float(t), value))
        return value

    if not ok(0.0):
        return None, history
    if ok(top):
        return top, history
    lo, hi = 0.0, top
    for guess in (8.0, 4.0, 2.0, 1.0):  # a first bracket near the interesting range saves steps
        if guess >= hi:
            continue
        if ok(guess):
            lo = guess
            break
        hi = guess
    while hi - lo > tol:
        mid = (lo + hi) / 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, history


def _gauss_names(components) -> list:
    return [c.name for c in components if c.gaussian]


def _directions(components, radii: str, grid: int):
    """Per-component weight vectors (max weight 1) whose rays ``t * d`` the search bisects."""
    names = _gauss_names(components)
    if radii == "common" or len(names) <= 1:
        return [dict.fromkeys(names, 1.0)]
    if radii == "split":
        groups = [[c.name for c in components if c.gaussian and c.kind == k] for k in ("process", "measurement")]
        groups = [g for g in groups if g]
    else:  # "components"
        groups = [[n] for n in names]
    if len(groups) == 1:
        return [dict.fromkeys(names, 1.0)]
    from itertools import product

    out = []
    steps = np.linspace(0.0, 1.0, grid)
    for w in product(steps, repeat=len(groups)):
        if max(w) < 1.0 or min(w) <= 0.0:  # rays through the faces of the unit cube, weights > 0
            continue
        out.append({n: float(wi) for g, wi in zip(groups, w) for n in g})
    return out


def _search_radii(passes, components, T, radii="common", grid=7):
    """Minimise the tail bound over rays ``radius = t * d``: bisect ``t`` per direction ``d``."""
    history = []
    best = None
    for d in _directions(components, radii, grid):
        t, hist = _bisect(lambda t: passes({n: min(MAX_RADIUS, t * w) for n, w in d.items()}),
                          top=MAX_RADIUS / max(d.values()))
        history.extend((dict((n, t_ * w) for n, w in d.items()), ok) for t_, ok in hist)
        if t is None:
            continue
        rad = {n: min(MAX_RADIUS, t * w) for n, w in d.items()}
        value = tail_bound(components, rad, T)
        if best is None or value < best[0]:
            best = (value, rad)
    return (None if best is None else best[1]), history


def certify_tube(sub: Subsystem, est: Estimator, ctrl: Controller | None, horizon: int, *,
                 internal_box: Box | None = None, radius=None, radii: str = "common", domain: str = "strict",
                 input_bounds: bool = False, method: str = "auto", max_cells: int = MAX_CELLS,
                 truncation: str = "box", samples: int = 400, rng=0) -> TubeResult:
    """A validated tube certificate of one subsystem; the radius by bisection unless given.

    The largest common radius ``r`` (standard deviations) whose tube passes minimises the
    bound, since the tube grows with ``r``:

    .. math::  \\delta = T \\sum_j \\operatorname{erfc}(r / \\sqrt 2),\\qquad
               r = \\max\\{r : R_k(r) \\cap X_b = \\emptyset,\\ R_k(r) \\subseteq X \\times X,\\ k \\le T\\}

    Parameters
    ----------
    sub, est, ctrl
        The subsystem, its estimator and controller (``ctrl`` None only without inputs).
    horizon : int
        ``T``.
    internal_box : Box, optional
        ``W'`` for ``w`` and ``wh`` (default ``W``).
    radius : float, pair or dict, optional
        A fixed radius (default None: searched).
    radii : {"common", "split", "components"}
        How the radius is searched (below).
    domain, input_bounds, method, max_cells, truncation
        As for :func:`compute_tube`.
    samples : int
        Random starts of the sampling validation (:func:`validate_tube`, default 400).
    rng : int or Generator
        Seed of the sampling validation (default 0).

    ``radius=None`` searches it (``radii``:
    ``"common"``, ``"split"`` = one radius for process and one for measurement noise, or
    ``"components"`` = one per component; the last two bisect along rays and keep the best).  The
    internal inputs are assumed to stay in ``internal_box`` (default ``W``); in a network use
    :func:`certify_network_tubes`, which discharges that assumption.
    """
    T = _check_args(horizon, domain, max_cells)
    if radii not in ("common", "split", "components"):
        raise ModelError(f"radii must be 'common', 'split' or 'components', got {radii!r}")
    if truncation == "functional" and radii != "common":
        raise ModelError("the functional truncation has one radius c; use radii='common'")
    cl = closed_loop(sub, est, ctrl)
    start = time.perf_counter()
    history = []

    def run(r):
        return compute_tube(sub, est, ctrl, T, r, internal_box, domain, input_bounds, method, max_cells, cl,
                            truncation)

    if radius is None:
        if not any(c.gaussian for c in cl.components):
            radius = 0.0
        elif truncation == "functional":
            best, history = _bisect(lambda c: run(c).passed)
            radius = 0.0 if best is None else best
        else:
            best, history = _search_radii(lambda r: run(r).passed, cl.components, T, radii)
            radius = 0.0 if best is None else best
    res = run(radius)
    search = time.perf_counter() - start
    if res.passed:
        res = validate_tube(res, samples, rng)
    object.__setattr__(res, "timings", {**res.timings, "search": search})
    if history:
        object.__setattr__(res, "validation", {**res.validation, "search": history})
    return res


# ===================================================================== networks
@dataclass(frozen=True, eq=False)
class NetworkTubeResult:
    """Tube certificates of a network (SPEC 2.4, composed by the sound union of SPEC 4.2).

    .. math::  P(\\exists i:\\ \\text{failure}_i \\text{ within } T) \\le \\sum_i \\delta_i
               = T \\sum_i \\sum_j P(|\\xi_{ij}| > r_j)

    on the event that every noise sample lies in ``N_r`` every subsystem stays in its tube
    (induction over time: at each step its neighbours' outputs lie in its ``W'``).

    Attributes
    ----------
    status, reason
        Verified only if a ``W'`` fixed point was found and every group's tube passed and
        validated at the final radius.
    horizon : int
        ``T``.
    domain : {"strict", "assumed"}
        Whether exits from ``X`` count as failures.
    truncation : {"box", "functional"}
        The noise truncation of every group.
    radius : dict or None
        ``{Gaussian noise component: radius}`` (common to every group; None without Gaussian noise).
    groups : tuple of TubeResult
        One per group of instances with identical (subsystem, estimator, controller).
    members : tuple of tuple of str
        The instance names of each group.
    internal_boxes : tuple of (Box or None)
        The fixed point ``W'`` per group.
    needed_boxes : tuple of (Box or None)
        What the group's feeds need at the fixed point (``needed ⊆ W'``).
    iterations : int
        Fixed-point iterations at the final radius.
    search : list
        ``(radii, passed)`` evaluations of the search.
    timings : dict
        Seconds per phase.
    """

    status: CertificateStatus
    reason: str
    horizon: int
    domain: str
    truncation: str
    radius: dict | None
    groups: tuple
    members: tuple
    internal_boxes: tuple
    needed_boxes: tuple
    iterations: int
    search: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    @property
    def verified(self) -> bool:
        """Whether every group's tube was validated at a ``W'`` fixed point."""
        return self.status is CertificateStatus.VERIFIED

    @property
    def delta(self) -> float:
        """``sum_i delta_i`` over every instance (verified only; raises ModelError otherwise)."""
        if not self.verified:
            raise ModelError(f"no bound: the network tube certificate is {self.status.value} ({self.reason})")
        return min(1.0, sum(len(m) * g.delta for g, m in zip(self.groups, self.members)))

    def bound(self) -> Bound:
        """The sound-union :class:`~netbarrier.bounds.Bound` ``sum_i delta_i`` of the network, with its event (exits included in strict mode)."""
        value = self.delta
        return Bound(value, "tube, SPEC 2.4 + sound union (SPEC 4.2)", "sum_i delta_i",
                     "some subsystem enters its unsafe set" + (" or a state or estimate leaves its set"
                                                              if self.domain == "strict" else "") + " within T",
                     {"horizon": self.horizon, "per_group": [g.delta for g in self.groups],
                      "sizes": [len(m) for m in self.members], "truncation": self.truncation}, value)

    def to_dict(self) -> dict:
        """JSON-ready dictionary: status, radius, δ (verified only), the fixed point ``W'`` and what was needed, every group's result and the timings."""
        return {"status": self.status.value, "reason": self.reason, "kind": "tube", "horizon": self.horizon,
                "domain": self.domain, "truncation": self.truncation, "radius": self.radius,
                "delta": self.delta if self.verified else None, "iterations": self.iterations,
                "members": [list(m) for m in self.members],
                "internal_boxes": [None if b is None else [b.lower.tolist(), b.upper.tolist()]
                                   for b in self.internal_boxes],
                "needed_boxes": [None if b is None else [b.lower.tolist(), b.upper.tolist()]
                                 for b in self.needed_boxes],
                "groups": [g.to_dict() for g in self.groups], "timings": dict(self.timings)}


def _groups(network):
    keys, members = [], []
    for inst in network.instances:
        key = (id(inst.subsystem), id(inst.estimator), id(inst.controller))
        if key in keys:
            members[keys.index(key)].append(inst)
        else:
            keys.append(key)
            members.append([inst])
    return members


def _needed(network, groups, group_of, tubes, T, at_zero=False):
    """Per group, per internal input: the hull of every feed (sources' h1 over steps 0..T-1, true and
    estimated; unfed values).  ``at_zero``: only the outputs over I0 (the initial guess)."""
    incoming = network.incoming()
    out = []
    for members in groups:
        sub = members[0].subsystem
        p = len(sub.internal_inputs)
        lo, hi = [np.inf] * p, [-np.inf] * p
        for inst in members:
            fed = {e.input: e for e in incoming[inst.name]}
            for j in range(p):
                if j in fed:
                    e = fed[j]
                    src = tubes[group_of[e.source]]
                    steps = 1 if at_zero else T
                    for ranges in (src.output_ranges, src.estimate_output_ranges):
                        lo[j] = min(lo[j], float(ranges[:steps, e.output, 0].min()))
                        hi[j] = max(hi[j], float(ranges[:steps, e.output, 1].max()))
                else:
                    v = float(sub.unfed_values[j])
                    lo[j], hi[j] = min(lo[j], v), max(hi[j], v)
        out.append((np.array(lo), np.array(hi)) if p else None)
    return out


class _NetworkProblem:
    """The groups of a network and one tube evaluation per (radius, W') for the fixed point."""

    def __init__(self, network, T, domain, input_bounds, method, max_cells, truncation, max_iterations):
        self.network, self.T, self.domain, self.input_bounds = network, T, domain, input_bounds
        self.method, self.max_cells, self.truncation, self.max_iterations = method, max_cells, truncation, \
            max_iterations
        self.groups = _groups(network)
        self.group_of = {inst.name: gi for gi, g in enumerate(self.groups) for inst in g}
        self.closed = [closed_loop(g[0].subsystem, g[0].estimator, g[0].controller) for g in self.groups]
        names = {}
        for cl in self.closed:
            for c in cl.components:
                names.setdefault(c.name, c)
        self.components = list(names.values())  # one entry per component name (radii are shared by name)

    def tubes(self, radius, boxes, T=None):
        T = T or self.T
        out = []
        for gi, g in enumerate(self.groups):
            names = {c.name for c in self.closed[gi].components}
            r = {k: v for k, v in radius.items() if k in names} if isinstance(radius, dict) else radius
            out.append(compute_tube(g[0].subsystem, g[0].estimator, g[0].controller, T, r, boxes[gi], self.domain,
                                    self.input_bounds, self.method, self.max_cells, self.closed[gi],
                                    self.truncation))
        return out

    def needed(self, tubes, at_zero=False):
        return _needed(self.network, self.groups, self.group_of, tubes, self.T, at_zero)

    def fixed_point(self, radius, start_boxes):
        """Grow ``W'`` to the hull of what its feeds need until it contains it (overshooting the growth by
        half, then by a tenth, then not at all after a failure that an overshoot may have caused)."""
        for overshoot in (0.5, 0.1, 0.0):
            boxes = list(start_boxes)
            overshot = False
            for it in range(1, self.max_iterations + 1):
                tubes = self.tubes(radius, boxes)
                bad = [gi for gi, t in enumerate(tubes) if not t.passed]
                if bad:
                    gi = bad[0]
                    head = self.groups[gi][0]
                    why = f"group {head.name!r} ({head.subsystem.name}): {tubes[gi].failure}"
                    result = (False, why, tubes, boxes, None, it)
                    break
                needed = self.needed(tubes)
                grow, exceeded = False, None
                for gi, need in enumerate(needed):
                    if need is None:
                        continue
                    sub = self.groups[gi][0].subsystem
                    W = sub.internal_input_set
                    nlo, nhi = need
                    if np.any(nlo < W.lower) or np.any(nhi > W.upper):
                        j = int(np.flatnonzero((nlo < W.lower) | (nhi > W.upper))[0])
                        exceeded = (f"group {self.groups[gi][0].name!r}: internal input {sub.internal_inputs[j]!r} "
                                    f"needs [{_fmt(nlo[j])}, {_fmt(nhi[j])}] (its feeds over their tubes), which is "
                                    f"not inside W = [{_fmt(W.lower[j])}, {_fmt(W.upper[j])}]")
                        break
                    cur = boxes[gi]
                    if np.any(nlo < cur.lower) or np.any(nhi > cur.upper):
                        grow = True
                        lo = np.where(nlo < cur.lower, nlo - overshoot * (cur.lower - nlo)
                                      - 1e-12 * (1 + np.abs(nlo)), cur.lower)
                        hi = np.where(nhi > cur.upper, nhi + overshoot * (nhi - cur.upper)
                                      + 1e-12 * (1 + np.abs(nhi)), cur.upper)
                        overshot |= overshoot > 0
                        boxes[gi] = Box(sub.internal_inputs, np.maximum(lo, W.lower), np.minimum(hi, W.upper))
                if exceeded:
                    result = (False, exceeded, tubes, boxes, needed, it)
                    break
                if not grow:
                    return True, "fixed point", tubes, boxes, needed, it
            else:
                result = (False, f"no W' fixed point within max_iterations = {self.max_iterations}", tubes, boxes,
                          None, self.max_iterations)
            if not overshot:
                return result
        return result

    def tighten(self, radius, boxes, needed, tubes, rounds=3):
        """``W'' = needed(W')`` is again a post-fixed point (monotonicity); keep it while it checks."""
        for _ in range(rounds):
            cand = [None if nd is None else Box(self.groups[gi][0].subsystem.internal_inputs, nd[0], nd[1])
                    for gi, nd in enumerate(needed)]
            cand_tubes = self.tubes(radius, cand)
            if not all(t.passed for t in cand_tubes):
                break
            cand_needed = self.needed(cand_tubes)
            if not all(nd is None or (np.all(nd[0] >= c.lower) and np.all(nd[1] <= c.upper))
                       for nd, c in zip(cand_needed, cand)):
                break
            boxes, needed, tubes = cand, cand_needed, cand_tubes
        return boxes, needed, tubes


def certify_network_tubes(network, horizon: int, domain: str = "strict", input_bounds: bool = False,
                          initial_guess=None, max_iterations: int = 20, rng=0, *, radius=None,
                          radii: str = "common", method: str = "auto", max_cells: int = MAX_CELLS,
                          truncation: str = "box", samples: int = 400, grid: int = 7) -> NetworkTubeResult:
    """Tube certificates for every group of identical instances, with a ``W'`` fixed point.

    Groups are instances sharing the same (subsystem, estimator, controller) objects.  For a
    radius, ``W'_g`` starts from ``initial_guess`` (default: the feeds' outputs over ``I0`` and the
    unfed values, widened by 1 %) and grows to the hull of what the feeds need (every source's
    ``h1`` over its tube, true and estimated, at steps ``0..T-1``, and every unfed value ``w0``)
    until it contains it.  Needing more than ``W`` ends the search (unverified).  The fixed point
    is then tightened (``W'' = needed(W')`` is again one).  Soundness is by induction over time
    (SPEC 2.4):

    .. math::  \\forall g:\\ W'_g \\supseteq \\bigcup_{j \\to g} \\bigcup_{k<T} h_1(R^{(j)}_k)
               \\cup h_1(\\hat R^{(j)}_k) \\cup \\{w_0\\}

    Parameters
    ----------
    network : Network
        The closed-loop network (a controller on every instance with inputs).
    horizon : int
        ``T``.
    domain, input_bounds, method, max_cells, truncation
        As for :func:`compute_tube`.
    initial_guess : Box or dict, optional
        One Box for every group, or ``{subsystem name or instance name: Box}``.
    max_iterations : int
        Fixed-point iterations per radius.
    rng : seed
        For the sampling validation.
    radius : float, pair or dict, optional
        Fixed radius (default: searched), shared by every group (by noise-component name).
    radii : {"common", "split", "components"}
        The search (see :func:`certify_tube`).
    samples : int
        Random starts of each group's sampling validation (default 400).
    grid : int
        Points per ray coordinate of the ``split``/``components`` searches (default 7).
    """
    T = _check_args(horizon, domain, max_cells)
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 1:
        raise ModelError(f"max_iterations must be a positive integer, got {max_iterations!r}")
    if radii not in ("common", "split", "components"):
        raise ModelError(f"radii must be 'common', 'split' or 'components', got {radii!r}")
    if truncation == "functional" and radii != "common":
        raise ModelError("the functional truncation has one radius c; use radii='common'")
    start = time.perf_counter()
    prob = _NetworkProblem(network, T, domain, bool(input_bounds), method, max_cells, truncation, max_iterations)
    groups = prob.groups
    guess = []
    for g in groups:
        sub = g[0].subsystem
        user = None
        if isinstance(initial_guess, Box):
            user = initial_guess
        elif isinstance(initial_guess, dict):
            user = initial_guess.get(g[0].name, initial_guess.get(sub.name))
        elif initial_guess is not None:
            raise ModelError("initial_guess must be a Box or a dict {subsystem or instance name: Box}")
        if user is not None and sub.internal_inputs and (not isinstance(user, Box)
                                                         or user.variables != sub.internal_inputs):
            raise ModelError(f"initial_guess for {g[0].name!r} must be a Box over {list(sub.internal_inputs)}")
        guess.append(user)
    # default guess: the feeds over I0 (step 0 of any tube, which does not depend on W' or the radius)
    at0 = prob.needed(prob.tubes(0.0, [None] * len(groups), T=1), at_zero=True)
    for gi, g in enumerate(groups):
        sub = g[0].subsystem
        if not sub.internal_inputs:
            guess[gi] = None
        elif guess[gi] is None:
            lo, hi = at0[gi]
            pad = 0.01 * (hi - lo) + 1e-9 * (1 + np.abs(hi) + np.abs(lo))
            W = sub.internal_input_set
            guess[gi] = Box(sub.internal_inputs, np.maximum(lo - pad, W.lower), np.minimum(hi + pad, W.upper))
    search = []
    cache = {}

    def attempt(rad):
        key = tuple(sorted(rad.items())) if isinstance(rad, dict) else rad
        if key not in cache:
            # warm start: a fixed point at smaller radii is below the one needed now
            starts = list(guess)
            for k2, out in cache.items():
                if out[0] and isinstance(k2, tuple) and isinstance(key, tuple) and \
                        all(dict(k2).get(n, 0.0) <= v for n, v in key):
                    starts = [None if g is None else Box(g.variables, np.minimum(g.lower, b.lower),
                                                         np.maximum(g.upper, b.upper))
                              for g, b in zip(starts, out[3])]
            cache[key] = prob.fixed_point(rad, starts)
            search.append((dict(rad) if isinstance(rad, dict) else rad, bool(cache[key][0])))
        return cache[key]

    gauss = _gauss_names(prob.components)

    def as_dict(r):
        return {n: float(r) for n in gauss} if np.isscalar(r) else r

    if radius is not None:
        if isinstance(radius, dict) or np.isscalar(radius):
            rad = as_dict(radius)
        else:
            rad = dict(zip(gauss, _radii(radius, [c for c in prob.components if c.gaussian])))
    elif not gauss:
        rad = {}
    elif truncation == "functional":
        c, _ = _bisect(lambda c: attempt(as_dict(c))[0])
        rad = as_dict(0.0 if c is None else c)
    else:
        best, _ = _search_radii(lambda r: attempt(r)[0], prob.components, T, radii, grid)
        rad = best if best is not None else as_dict(0.0)
    ok, why, tubes, boxes, needed, iters = attempt(rad)
    if ok:
        boxes, needed, tubes = prob.tighten(rad, boxes, needed, tubes)
    search_s = time.perf_counter() - start
    results = tuple(validate_tube(t, samples, rng) if ok else t for t in tubes)
    needed_boxes = tuple(None if nd is None else Box(groups[gi][0].subsystem.internal_inputs, nd[0], nd[1])
                         for gi, nd in enumerate(needed or [None] * len(groups)))
    zero = all(v == 0 for v in rad.values())
    if not ok:
        status = CertificateStatus.UNVERIFIED
        reason = f"unverified: {why}" + (" (even with zero noise)" if zero and gauss else "")
    elif not all(r.verified for r in results):
        status = CertificateStatus.UNVERIFIED
        reason = "; ".join(r.reason for r in results if not r.verified)
    else:
        status = CertificateStatus.VERIFIED
        reason = (f"W' fixed point after {iters} iterations; every group's tube passes and validates at "
                  + (", ".join(f"{n} = {v:.4g}" for n, v in rad.items()) or "the full noise support"))
    return NetworkTubeResult(status, reason, T, domain, truncation, dict(rad) if gauss else None, results,
                             tuple(tuple(i.name for i in g) for g in groups), tuple(boxes), needed_boxes, iters,
                             search, {"search": search_s, "total": time.perf_counter() - start})
