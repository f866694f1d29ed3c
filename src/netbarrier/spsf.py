"""Stochastic pseudo-simulation functions for the estimation error (SPEC 2.1, Thm 3.6).

For a linear subsystem with a Luenberger estimator the error ``e = x - xh`` obeys

.. math::  e^+ = (A - KC) e + A_w (w - \\hat w) + G s_1 - K H s_2

and ``phi(e) = e^T M e`` satisfies, by Young's inequality with ``pi > 0``,

.. math::  E[\\phi^+] \\le (1+\\pi) \\phi((A-KC)e) + (1 + 1/\\pi) \\phi(A_w \\delta) + \\mathrm{tr}(M \\Sigma_e)
           \\le \\mu \\phi(e) + \\varrho \\|\\delta\\|_2^2 + c

when ``mu M - (1+pi)(A-KC)^T M (A-KC) >= 0`` (an SOS condition on a quadratic form).
With ``phi >= eps_phi |e|^2`` and the neighbours' errors in their ``epsilon``-box
(``|delta|_2^2 <= p epsilon^2``), the probability that ``|e|_inf`` reaches
``epsilon`` within ``T`` is at most the c-martingale bound
``(phi0 + T (c + rho p eps^2)) / (eps_phi eps^2)``, or Theorem 3.6 after the sum-to-max
conversion; the smaller is reported.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .bounds import Bound, c_martingale, theorem_3_6
from .convert import max_form
from .errors import ModelError
from .poly import Polynomial
from .sos import SOSProgram, solve_program
from .systems import Estimator, Subsystem, linearize
from .verify import verify_certificate


@dataclass(frozen=True)
class SPSFResult:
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

    def to_dict(self) -> dict:
        return {"status": self.status, "reason": self.reason, "epsilon": self.epsilon,
                "M": None if self.matrix is None else self.matrix.tolist(), "eps_phi": self.eps_phi, "mu": self.mu,
                "varrho": self.varrho, "c": self.c, "pi": self.young,
                "theta": None if self.theta is None else self.theta.to_dict()}


def error_dynamics(sub: Subsystem, est: Estimator):
    """``(A - KC, A_w, G, K H)`` of a linear subsystem with a Luenberger estimator."""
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


def quadratic_spsf(sub: Subsystem, est: Estimator, epsilon: float, horizon: int, initial_error: float = 0.0,
                   decays=(0.2, 0.4, 0.6, 0.8, 0.9), youngs=(0.25, 1.0, 4.0), solver: str = "clarabel",
                   rng=0) -> SPSFResult:
    """Search ``M`` for each ``(mu, pi)`` on the grid and keep the smallest validated ``theta``.

    ``initial_error`` bounds ``|x(0) - xh(0)|_inf`` (default 0: the estimator starts at the state).
    """
    if epsilon <= 0:
        raise ModelError(f"epsilon must be > 0, got {epsilon}")
    closed, Aw, G, KH = error_dynamics(sub, est)
    n = closed.shape[0]
    names = tuple(f"e{k}" for k in range(n))
    e = [Polynomial.variable(v, names) for v in names]
    cov = _noise_covariance(sub, G, KH)
    if np.any(np.asarray(getattr(sub.process_noise_model, "mean", 0.0)) != 0) or \
            np.any(np.asarray(getattr(sub.measurement_noise_model, "mean", 0.0)) != 0):
        raise ModelError("the quadratic SPSF assumes zero-mean noise")
    p = max(1, len(sub.internal_inputs))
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
        from .sos.conic import svec_indices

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
        M = result.gram(gram_block)
        eps_phi = float(result.value(t))
        c = float(np.sum(M * cov))
        varrho = (1 + 1 / young) * float(np.linalg.eigvalsh(Aw.T @ M @ Aw)[-1]) * (1 + 1e-9) if Aw.size else 0.0
        offset = c + varrho * p * epsilon**2
        level = eps_phi * epsilon**2
        corners = np.array(list(itertools.product(*[[-initial_error, initial_error]] * n)))
        phi0 = float(np.max(np.einsum("ki,ij,kj->k", corners, M, corners)))
        event = "the estimation error |x - xh|_inf reaches epsilon within T"
        bounds = [c_martingale(phi0, level, offset, horizon, event)]
        if 0 < mu < 1:  # sum form -> max form (SPEC 2.3); with no gain term p2 only scales psi-bar
            for p1 in (0.1, 0.3, 0.5, 0.7, 0.9):
                f = max_form(mu, 0.0, offset, p1, 1e6)
                if f.decay < 1:
                    bounds.append(theorem_3_6(phi0, level, f.decay, f.offset, horizon, event))
        theta = min(bounds, key=lambda b: b.value)
        candidates.append({"mu": mu, "pi": young, "status": "verified", "theta": theta.value})
        if best is None or theta.value < best.theta.value:
            best = SPSFResult("verified", "validated SOS certificate", epsilon, M, eps_phi, mu, varrho, c, young, theta)
    if best is None:
        return SPSFResult("unverified", "no (mu, pi) on the grid gave a validated certificate", epsilon,
                          candidates=tuple(candidates))
    return SPSFResult(best.status, best.reason, epsilon, best.matrix, best.eps_phi, best.mu, best.varrho, best.c,
                      best.young, best.theta, tuple(candidates))


def _linear_scalar(prog: SOSProgram, coefficients: np.ndarray):
    """The scalar ``coefficients @ d`` as a constant parametric polynomial of ``prog``."""
    import scipy.sparse as sp

    from .poly import ParametricPolynomial

    return ParametricPolynomial(prog.variables, np.zeros((1, len(prog.variables)), dtype=np.int64), [0.0],
                                sp.csr_matrix(coefficients.reshape(1, -1)))



def polynomial_spsf(sub: Subsystem, est: Estimator, ctrl, epsilon: float, horizon: int, degree: int = 4,
                    decays=(1.0, 0.5, 0.2), solver: str = "clarabel", rng=0) -> SPSFResult:
    """An SPSF ``phi(e)`` of even degree ``2k`` in the error ``e = x - xh``, for any polynomial subsystem.

    In error coordinates (``x = xh + e``, ``w = wh + d`` with the neighbours' error ``d``):

    .. math::  \\phi(e) - |e|_2^{2k}\\ \\text{SOS}, \\qquad
               \\phi(e) + c - E[\\phi(e^+)] \\ge 0 \\ \\text{on}\\ |e|_\\infty, |d|_\\infty \\le \\epsilon,\\
               xh \\in X,\\ wh \\in W

    minimising ``phi(0) + T c``.  Stopping the error process when it leaves the
    ``epsilon``-box, ``P(|e|_inf reaches epsilon within T) <= (phi(0) + T c) / epsilon^{2k}``
    (c-martingale; ``phi >= |e|_2^{2k} >= epsilon^{2k}`` outside the box), for an estimator
    started at the state and neighbours whose errors stay in their boxes.
    """
    from .certificates import _closed_loop, _expect
    from .poly import monomials_up_to
    from .sets import Box
    from .systems import hat

    if degree < 2 or degree % 2:
        raise ModelError(f"SPSF degree must be an even integer >= 2, got {degree}")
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
    true_next, est_next, _ = _closed_loop(sub, est, ctrl, space, ext, state_of)
    to_dev = [V[v] if v not in sub.internal_inputs else V[hat(v)] + V[f"dev_{v}"] for v in ext]
    err_next = [(a - b).compose(to_dev) for a, b in zip(true_next, est_next)]
    sub_basis = monomials_up_to(n, degree)
    basis = np.zeros((sub_basis.shape[0], len(space)), dtype=np.int64)
    basis[:, :n] = sub_basis
    e = [Polynomial.variable(v, space) for v in errs]
    boxes = [Box(errs, -epsilon * np.ones(n), epsilon * np.ones(n))]
    if p:
        boxes.append(Box(devs, -epsilon * np.ones(p), epsilon * np.ones(p)))
    boxes.append(Box(xh, sub.state_set.lower, sub.state_set.upper))
    if p:
        boxes.append(Box(wh, sub.internal_input_set.lower, sub.internal_input_set.upper))
    domain = Box(space, np.concatenate([b.lower for b in boxes]), np.concatenate([b.upper for b in boxes]))
    event = "the estimation error |x - xh|_inf reaches epsilon within T"
    best = None
    for mu in decays:
        trial = SOSProgram(space)
        trial_phi = trial.new_polynomial("phi", basis)
        trial_c = trial.new_scalar("c", nonnegative=True)
        mapping = [err_next[k] if k < n else Polynomial.variable(name, ext) for k, name in enumerate(space)]
        trial_expected = _expect(trial_phi.compose(mapping).embed(ext[: len(space) + len(noise)]), sub).embed(space)
        trial.add_sos(trial_phi - sum((v * v for v in e), Polynomial.zero(space)) ** (degree // 2), "lower")
        trial.add_nonnegative_on(mu * trial_phi + trial_c - trial_expected, domain, "decrease")
        trial_zero = trial_phi.compose([Polynomial.zero(space)] * len(space))
        trial.minimize(trial_zero + horizon * trial_c)
        check = verify_certificate(solve_program(trial, solver=solver), rng=rng)
        if not check.verified:
            continue
        d = check.decisions
        c_val = float(trial_c.with_decisions(d).constant_term())
        phi0 = float(trial_zero.with_decisions(d).constant_term())
        bounds = [c_martingale(phi0, epsilon**degree, c_val, horizon, event)]
        if mu < 1:
            for p1 in (0.1, 0.3, 0.5, 0.7, 0.9):
                f = max_form(mu, 0.0, c_val, p1, 1e6)
                bounds.append(theorem_3_6(phi0, epsilon**degree, f.decay, f.offset, horizon, event))
        theta = min(bounds, key=lambda b: b.value)
        if best is None or theta.value < best[0].value:
            best = (theta, mu, c_val)
    if best is None:
        return SPSFResult("unverified", "no decay on the grid gave a validated certificate", epsilon)
    theta, mu, c_val = best
    return SPSFResult("verified", f"validated SOS certificate (degree {degree})", epsilon, None, 1.0, mu, 0.0,
                      c_val, None, theta)
