"""Stochastic pseudo-simulation functions for the estimation error (SPEC 2.1, Thm 3.6).

For a linear subsystem with a Luenberger estimator the error ``e = x - xh`` obeys

.. math::  e^+ = (A - KC) e + A_w (w - \\hat w) + G s_1 - K H s_2

and ``phi(e) = e^T M e`` satisfies, by Young's inequality with ``pi > 0``,

.. math::  E[\\phi^+] \\le (1+\\pi) \\phi((A-KC)e) + (1 + 1/\\pi) \\phi(A_w \\delta) + \\mathrm{tr}(M \\Sigma_e)
           \\le \\mu \\phi(e) + \\varrho \\|\\delta\\|_2^2 + c

when ``mu M - (1+pi)(A-KC)^T M (A-KC) >= 0`` (an SOS condition on a quadratic form).
The neighbours' deviation ``delta = w - wh = h1(x_j) - h1(xh_j)`` ranges over
``D = {h1(xh + e) - h1(xh) : xh in X_j, |e|_inf <= eps_j}`` (SPEC 4.2, bounded soundly by
interval arithmetic, :func:`deviation_bounds`), not over the epsilon-box.  With
``phi >= eps_phi |e|^2``, ``phi0 = max phi`` over the initial errors of ``I0`` and
``|delta|_2^2 <= max_D |delta|_2^2``, the probability that ``|e|_inf`` reaches
``epsilon`` within ``T`` is at most the c-martingale bound
``(phi0 + T (c + varrho max_D |delta|^2)) / (eps_phi eps^2)``, or Theorem 3.6 after the
sum-to-max conversion; the smaller is reported.  When some initial pair already has
``|x - xh|_inf >= epsilon`` the probability is 1 and no search is made.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from ..theory.bounds import Bound, c_martingale, theorem_3_6
from ..theory.convert import max_form
from ..enums import CertificateStatus
from ..errors import ModelError
from ..math import Polynomial
from ..sos import SOSProgram, solve_program
from ..math.sets import Box
from ..models.systems import Estimator, Subsystem, hat, linearize
from ..validate.verify import verify_certificate


@dataclass(frozen=True)
class SPSFResult:
    """An SPSF search for one subsystem: the bound θ on its estimation error reaching ε.

    Attributes
    ----------
    status : CertificateStatus
        ``"verified"``, ``"unverified"``, ``"no-useful-bound"`` or ``"unavailable"``.
    reason : str
        One line on why.
    epsilon : float
        ε, the estimation-error radius.
    matrix : ndarray or None
        ``M`` of the quadratic SPSF ``phi(e) = e^T M e`` (None for a polynomial SPSF).
    eps_phi : float or None
        ``eps_phi`` in ``phi >= eps_phi |e|^2``.
    mu : float or None
        μ, the decay rate.
    varrho : float or None
        ϱ, the gain on the neighbours' deviation ``|w - wh|^2``.
    c : float or None
        c, the additive constant.
    young : float or None
        π of Young's inequality (quadratic SPSF).
    theta : Bound or None
        θ, the validated bound (c-martingale or Theorem 3.6, the smaller).
    candidates : tuple of dict
        Every grid point tried, with its status (and θ when verified).
    initial_value : float or None
        φ0, the maximum of φ over the initial errors of ``I0``.
    """

    status: str
    reason: str
    epsilon: float
    matrix: np.ndarray | None = None
    eps_phi: float | None = None
    mu: float | None = None
    varrho: float | None = None
    c: float | None = None
    young: float | None = None
    theta: Bound | None = None
    candidates: tuple = field(default=())
    initial_value: float | None = None  # phi0: the maximum of phi over the initial errors of I0

    def __post_init__(self):
        object.__setattr__(self, "status", CertificateStatus.parse(self.status, "status"))

    def to_dict(self) -> dict:
        """JSON-ready dictionary with the paper's names (``M``, ``eps_phi``, ``mu``, ``varrho``, ``c``, ``pi``, ``phi0``, ``theta``)."""
        return {"status": self.status.value, "reason": self.reason, "epsilon": self.epsilon,
                "M": None if self.matrix is None else self.matrix.tolist(), "eps_phi": self.eps_phi, "mu": self.mu,
                "varrho": self.varrho, "c": self.c, "pi": self.young, "phi0": self.initial_value,
                "theta": None if self.theta is None else self.theta.to_dict()}


def deviation_bounds(source: Subsystem, epsilon: float, output: int) -> tuple[float, float]:
    r"""An outer interval of ``h1(xh + e) - h1(xh)`` over ``xh in X``, ``|e|_inf <= epsilon``.

    .. math::  D = \{h_1(\hat x + e) - h_1(\hat x) : \hat x \in X,\ \|e\|_\infty \le \epsilon\}

    for output ``output`` of ``source`` (exact for a linear ``h1 = C x``: ``|C| epsilon``
    row-wise, since the difference is formed symbolically before the interval bound).
    """
    from ..models.network import polynomial_range

    n = source.n_states
    xh = tuple(hat(s) for s in source.states)
    errs = tuple(f"err_{s}" for s in source.states)
    space = xh + errs
    h = source.internal_output[output]
    to_sum = {name: Polynomial.variable(hat(name), space) + Polynomial.variable(f"err_{name}", space)
              if name in source.states else Polynomial.zero(space) for name in source.space}
    to_hat = {name: Polynomial.variable(hat(name), space) if name in source.states else Polynomial.zero(space)
              for name in source.space}
    difference = h.compose(to_sum) - h.compose(to_hat)
    box = Box(space, np.concatenate([source.state_set.lower, -epsilon * np.ones(n)]),
              np.concatenate([source.state_set.upper, epsilon * np.ones(n)]))
    lo, hi = polynomial_range(difference, box)
    return float(lo), float(hi)


def self_deviation(sub: Subsystem, epsilon: float) -> Box | None:
    """The deviation box when every internal input is fed by output ``k`` of an identical neighbour
    (``k`` = the input's index, clipped to the outputs): the default of the SPSF searches.

    ``sub`` is the subsystem and ``epsilon`` the neighbours' estimation-error radius ε; None without
    internal inputs.
    """
    if not sub.internal_inputs:
        return None
    bounds = [deviation_bounds(sub, epsilon, min(k, len(sub.internal_output) - 1))
              for k in range(len(sub.internal_inputs))]
    return Box(tuple(sub.internal_inputs), [b[0] for b in bounds], [b[1] for b in bounds])


def _initial_error_reach(sub: Subsystem, epsilon: float) -> tuple[Box, bool]:
    """The box of initial errors ``x(0) - xh(0)`` over ``I0`` and whether it reaches ``|e| >= epsilon``."""
    d = sub.initial_pairs.error_box()  # xh - x
    errors = Box(d.variables, -d.upper, -d.lower)
    return errors, bool(np.max(np.maximum(np.abs(errors.lower), np.abs(errors.upper))) >= epsilon)


def _trivial(epsilon, errors: Box) -> SPSFResult:
    worst = float(np.max(np.maximum(np.abs(errors.lower), np.abs(errors.upper))))
    return SPSFResult(CertificateStatus.NO_USEFUL_BOUND, f"some initial pair of I0 has |x(0) - xh(0)|_inf = {worst:.4g} >= epsilon = "
                      f"{epsilon:g}: the estimation error starts at the threshold, theta = 1 (bound the initial "
                      f"error with sets.initial_error)", epsilon)


def error_dynamics(sub: Subsystem, est: Estimator):
    """``(A - KC, A_w, G, K H)`` of a linear subsystem ``sub`` with a Luenberger estimator ``est``.

    ModelError when ``est`` has no gain or the dynamics or measurements are not linear.
    """
    if est.gain is None:
        raise ModelError("the quadratic SPSF needs a Luenberger estimator (a gain K)")
    if any(p.degree > 1 for p in sub.dynamics + sub.measurement):
        raise ModelError("the quadratic SPSF needs linear dynamics and measurements")
    A, _, G, C, H = linearize(sub)
    zero = np.zeros(len(sub.space))
    Aw = np.array([[f.diff(w).evaluate(zero) for w in sub.internal_inputs] for f in sub.dynamics]).reshape(
        sub.n_states, len(sub.internal_inputs))
    K = est.gain
    return A - K @ C, Aw, G, K @ H


def _noise_covariance(sub, G, KH):
    cov1 = getattr(sub.process_noise_model, "covariance", None)
    cov2 = getattr(sub.measurement_noise_model, "covariance", None)
    if cov1 is None or cov2 is None:
        moments1 = sub.process_noise_model.moments
        moments2 = sub.measurement_noise_model.moments
        cov1 = _second_moments(moments1, sub.process_noise_model.dim)
        cov2 = _second_moments(moments2, sub.measurement_noise_model.dim)
    return G @ cov1 @ G.T + KH @ cov2 @ KH.T


def _second_moments(moments, dim):
    out = np.zeros((dim, dim))
    for i, j in itertools.product(range(dim), range(dim)):
        idx = np.zeros((1, dim), dtype=np.int64)
        idx[0, i] += 1
        idx[0, j] += 1
        out[i, j] = moments(idx)[0]
    return out


def quadratic_spsf(sub: Subsystem, est: Estimator, epsilon: float, horizon: int, deviation: Box | None = None,
                   decays=(0.2, 0.4, 0.6, 0.8, 0.9), youngs=(0.25, 1.0, 4.0), solver: str = "clarabel",
                   rng=0) -> SPSFResult:
    """Search ``M`` for each ``(mu, pi)`` on the grid and keep the smallest validated ``theta``.

    ``phi0`` is the maximum of ``phi`` over the initial errors of the subsystem's ``I0``;
    ``deviation`` bounds the neighbours' ``w - wh`` per internal input (default: identical
    neighbours, :func:`self_deviation`).

    Parameters
    ----------
    sub, est : Subsystem, Estimator
        A linear subsystem and its Luenberger estimator.
    epsilon : float
        ε (``> 0``), the estimation-error radius.
    horizon : int
        T.
    deviation : Box, optional
        The neighbours' ``w - wh`` per internal input.
    decays : sequence of float, optional
        The grid of μ.
    youngs : sequence of float, optional
        The grid of Young's π.
    solver : str, optional
        SDP backend (default ``"clarabel"``).
    rng : int or Generator, optional
        Seed of the validator (default 0).
    """
    if epsilon <= 0:
        raise ModelError(f"epsilon must be > 0, got {epsilon}")
    errors, reaches = _initial_error_reach(sub, epsilon)
    if reaches:
        return _trivial(epsilon, errors)
    deviation = self_deviation(sub, epsilon) if deviation is None else deviation
    deviation_energy = 0.0 if deviation is None else float(np.sum(np.maximum(deviation.lower**2,
                                                                              deviation.upper**2)))
    closed, Aw, G, KH = error_dynamics(sub, est)
    n = closed.shape[0]
    names = tuple(f"e{k}" for k in range(n))
    e = [Polynomial.variable(v, names) for v in names]
    cov = _noise_covariance(sub, G, KH)
    if np.any(np.asarray(getattr(sub.process_noise_model, "mean", 0.0)) != 0) or \
            np.any(np.asarray(getattr(sub.measurement_noise_model, "mean", 0.0)) != 0):
        raise ModelError("the quadratic SPSF assumes zero-mean noise")
    best, candidates = None, []
    for mu, young in itertools.product(decays, youngs):
        prog = SOSProgram(names)
        phi = prog.new_sos_polynomial("M", np.eye(n, dtype=np.int64))
        t = prog.new_scalar("eps_phi", nonnegative=True)
        prog.add_sos(phi - t * sum((v * v for v in e), Polynomial.zero(names)), "lower")
        mapped = [sum((closed[i, j] * e[j] for j in range(n)), Polynomial.zero(names)) for i in range(n)]
        prog.add_sos(mu * phi - (1 + young) * phi.compose(mapped), "decrease")
        gram_block = prog.blocks[0]  # tr(M Sigma_e) <= 1 (phi is homogeneous: only the ratios matter)
        lin = np.zeros(prog.width)
        from ..conic.problem import svec_indices

        rows, cols = svec_indices(n)
        lin[gram_block.start:gram_block.start + rows.size] = np.where(rows == cols, cov[rows, cols],
                                                                      np.sqrt(2.0) * cov[rows, cols])
        trace_expr = _linear_scalar(prog, lin)
        prog.add_inequality(1.0 - trace_expr, "trace-normalisation")
        prog.maximize(t)
        result = solve_program(prog, solver=solver)
        check = verify_certificate(result, rng=rng)
        if not check.verified:
            candidates.append({"mu": mu, "pi": young, "status": check.status.value})
            continue
        M = _quadratic_form(phi.with_decisions(check.decisions), n)  # from the validated decisions
        eps_phi = float(t.with_decisions(check.decisions).constant_term())
        c = float(np.sum(M * cov)) * (1 + 1e-9)
        varrho = (1 + 1 / young) * float(np.linalg.eigvalsh(Aw.T @ M @ Aw)[-1]) * (1 + 1e-9) if Aw.size else 0.0
        offset = c + varrho * deviation_energy
        level = eps_phi * epsilon**2
        corners = errors.corners()  # phi is convex (M validated PSD): its maximum on the box is at a vertex
        phi0 = float(np.max(np.einsum("ki,ij,kj->k", corners, M, corners))) * (1 + 1e-9)
        event = "the estimation error |x - xh|_inf reaches epsilon within T"
        bounds = [c_martingale(phi0, level, offset, horizon, event)]
        if 0 < mu < 1:  # sum form -> max form (SPEC 2.3); with no gain term p2 only scales psi-bar
            for p1 in (0.1, 0.3, 0.5, 0.7, 0.9):
                f = max_form(mu, 0.0, offset, p1, 1e6)
                if f.decay < 1:
                    bounds.append(theorem_3_6(phi0, level, f.decay, f.offset, horizon, event))
        theta = min(bounds, key=lambda b: b.value)
        candidates.append({"mu": mu, "pi": young, "status": CertificateStatus.VERIFIED.value, "theta": theta.value})
        if best is None or theta.value < best.theta.value:
            best = SPSFResult(CertificateStatus.VERIFIED, "validated SOS certificate", epsilon, M, eps_phi, mu, varrho, c, young, theta,
                              initial_value=phi0)
    if best is None:
        return SPSFResult(CertificateStatus.UNVERIFIED, "no (mu, pi) on the grid gave a validated certificate", epsilon,
                          candidates=tuple(candidates))
    return SPSFResult(best.status, best.reason, epsilon, best.matrix, best.eps_phi, best.mu, best.varrho, best.c,
                      best.young, best.theta, tuple(candidates), best.initial_value)


def _quadratic_form(phi: Polynomial, n: int) -> np.ndarray:
    """``M`` with ``phi(e) = e^T M e`` for a homogeneous quadratic over ``n`` variables."""
    M = np.zeros((n, n))
    for row, coef in zip(phi.exponents, phi.coefficients):
        idx = [j for j in range(n) for _ in range(int(row[j]))]
        if len(idx) != 2:
            raise ModelError("the SPSF is not a homogeneous quadratic form")
        i, j = idx
        if i == j:
            M[i, i] += coef
        else:
            M[i, j] += coef / 2
            M[j, i] += coef / 2
    return M


def _linear_scalar(prog: SOSProgram, coefficients: np.ndarray):
    """The scalar ``coefficients @ d`` as a constant parametric polynomial of ``prog``."""
    import scipy.sparse as sp

    from ..math import ParametricPolynomial

    return ParametricPolynomial(prog.variables, np.zeros((1, len(prog.variables)), dtype=np.int64), [0.0],
                                sp.csr_matrix(coefficients.reshape(1, -1)))



def polynomial_spsf(sub: Subsystem, est: Estimator, ctrl, epsilon: float, horizon: int, degree: int = 4,
                    decays=(1.0, 0.5, 0.2), solver: str = "clarabel", rng=0,
                    deviation: Box | None = None) -> SPSFResult:
    """An SPSF ``phi(e)`` of even degree ``2k`` in the error ``e = x - xh``, for any polynomial subsystem.

    In error coordinates (``x = xh + e``, ``w = wh + d`` with the neighbours' error ``d``):

    .. math::  \\phi(e) - |e|_2^{2k}\\ \\text{SOS}, \\qquad
               \\phi(e) + c - E[\\phi(e^+)] \\ge 0 \\ \\text{on}\\ |e|_\\infty, |d|_\\infty \\le \\epsilon,\\
               xh \\in X,\\ wh \\in W

    with ``d`` in the neighbours' deviation box ``deviation`` (default: identical neighbours,
    :func:`self_deviation`), minimising ``phi0 + T c`` where ``phi0 >= phi`` on the initial
    errors of ``I0`` (a Putinar certificate on their box).  Stopping the error process when it
    leaves the ``epsilon``-box, ``P(|e|_inf reaches epsilon within T) <= (phi0 + T c) /
    epsilon^{2k}`` (c-martingale; ``phi >= |e|_2^{2k} >= epsilon^{2k}`` outside the box), for
    neighbours whose errors stay in their boxes.

    Parameters
    ----------
    sub, est, ctrl : Subsystem, Estimator, Controller
        The subsystem, its estimator and its controller (the error dynamics of a nonlinear
        subsystem depend on the input).
    epsilon : float
        ε (``> 0``), the estimation-error radius.
    horizon : int
        T.
    degree : int, optional
        ``2k``, the SPSF's degree (even, ``>= 2``; default 4).
    decays : sequence of float, optional
        The grid of μ (one SDP each; default ``(1.0, 0.5, 0.2)``).
    solver : str, optional
        SDP backend (default ``"clarabel"``).
    rng : int or Generator, optional
        Seed of the validator (default 0).
    deviation : Box, optional
        The neighbours' ``w - wh`` per internal input.
    """
    from .barrier import closed_loop_successors, expect_over_noise
    from ..math import monomials_up_to

    if degree < 2 or degree % 2:
        raise ModelError(f"SPSF degree must be an even integer >= 2, got {degree}")
    initial_errors, reaches = _initial_error_reach(sub, epsilon)
    if reaches:
        return _trivial(epsilon, initial_errors)
    deviation = self_deviation(sub, epsilon) if deviation is None else deviation
    n, p = sub.n_states, len(sub.internal_inputs)
    errs = tuple(f"err_{s}" for s in sub.states)
    devs = tuple(f"dev_{w}" for w in sub.internal_inputs)
    xh = tuple(hat(s) for s in sub.states)
    wh = tuple(hat(w) for w in sub.internal_inputs)
    space = errs + devs + xh + wh
    noise = tuple(v for v in sub.process_noise + sub.measurement_noise)
    ext = space + noise + tuple(sub.internal_inputs)
    V = {v: Polynomial.variable(v, ext) for v in ext}
    state_of = {s: V[hat(s)] + V[f"err_{s}"] for s in sub.states}
    true_next, est_next, _ = closed_loop_successors(sub, est, ctrl, ext, state_of)
    to_dev = [V[v] if v not in sub.internal_inputs else V[hat(v)] + V[f"dev_{v}"] for v in ext]
    err_next = [(a - b).compose(to_dev) for a, b in zip(true_next, est_next)]
    sub_basis = monomials_up_to(n, degree)
    basis = np.zeros((sub_basis.shape[0], len(space)), dtype=np.int64)
    basis[:, :n] = sub_basis
    e = [Polynomial.variable(v, space) for v in errs]
    boxes = [Box(errs, -epsilon * np.ones(n), epsilon * np.ones(n))]
    if p:
        boxes.append(Box(devs, deviation.lower, deviation.upper))
    boxes.append(Box(xh, sub.state_set.lower, sub.state_set.upper))
    if p:
        boxes.append(Box(wh, sub.internal_input_set.lower, sub.internal_input_set.upper))
    domain = Box.product(space, boxes)
    event = "the estimation error |x - xh|_inf reaches epsilon within T"
    best = None
    for mu in decays:
        trial = SOSProgram(space)
        trial_phi = trial.new_polynomial("phi", basis)
        trial_c = trial.new_scalar("c", nonnegative=True)
        mapping = [err_next[k] if k < n else Polynomial.variable(name, ext) for k, name in enumerate(space)]
        trial_expected = expect_over_noise(trial_phi.compose(mapping).embed(ext[: len(space) + len(noise)]),
                                           sub).embed(space)
        trial.add_sos(trial_phi - sum((v * v for v in e), Polynomial.zero(space)) ** (degree // 2), "lower")
        trial.add_nonnegative_on(mu * trial_phi + trial_c - trial_expected, domain, "decrease")
        trial_start = trial.new_scalar("phi0", nonnegative=True)
        start_box = Box(errs, initial_errors.lower - 1e-9 * (initial_errors.upper <= initial_errors.lower),
                        initial_errors.upper)  # a point widened to a thin box keeps the rescaling defined
        trial.add_nonnegative_on(trial_start - trial_phi, start_box, "initial")
        trial.minimize(trial_start + horizon * trial_c)
        check = verify_certificate(solve_program(trial, solver=solver), rng=rng)
        if not check.verified:
            continue
        d = check.decisions
        c_val = float(trial_c.with_decisions(d).constant_term())
        phi0 = float(trial_start.with_decisions(d).constant_term())
        bounds = [c_martingale(phi0, epsilon**degree, c_val, horizon, event)]
        if mu < 1:
            for p1 in (0.1, 0.3, 0.5, 0.7, 0.9):
                f = max_form(mu, 0.0, c_val, p1, 1e6)
                bounds.append(theorem_3_6(phi0, epsilon**degree, f.decay, f.offset, horizon, event))
        theta = min(bounds, key=lambda b: b.value)
        if best is None or theta.value < best[0].value:
            best = (theta, mu, c_val, phi0)
    if best is None:
        return SPSFResult(CertificateStatus.UNVERIFIED, "no decay on the grid gave a validated certificate", epsilon)
    theta, mu, c_val, phi0 = best
    return SPSFResult(CertificateStatus.VERIFIED, f"validated SOS certificate (degree {degree})", epsilon, None, 1.0, mu, 0.0,
                      c_val, None, theta, initial_value=phi0)
