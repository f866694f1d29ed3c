"""Controller synthesis (SPEC 6.2): a quadratic barrier and an affine feedback, jointly, by LMIs.

The subsystem is linearised at an equilibrium ``(xh*, u*)`` (exact for linear models):
``x+ = A x + B u + A_w w + G s1 + c``, ``y2 = C x + H s2``, with the Luenberger gain ``K``.
In estimate/error coordinates ``z = (xh - xh*, e)``, ``e = x - xh``, and with the feedback
``u = u* + F (xh - xh*) + F_w wh`` the closed loop is

.. math::  z^+ = M z + N \\omega + S \\xi,\\qquad
           M = \\begin{bmatrix} A + BF & KC \\\\ 0 & A - KC \\end{bmatrix},\\quad
           N = \\begin{bmatrix} 0 & A_w + B F_w \\\\ A_w & -A_w \\end{bmatrix}

(``omega = (w, wh)``, ``S xi`` the noise: ``K H s2`` and ``G s1 - K H s2``); the error dynamics do
not depend on ``u``.  With ``B = z^T P z``, ``Q = P^{-1} = diag(Q1, Q2)`` and ``Y = F Q1``:

==============  ===========================================================================
condition       LMI (every row is one PSD block of the SDP; Schur complements)
==============  ===========================================================================
decrease        ``[[kappa Q, 0, (MQ)^T], [0, rho/(2p) I, N^T], [MQ, N, Q]] >= 0``
noise           ``[[Z, S^T], [S, Q]] >= 0`` and ``psi >= tr Z``  (so ``psi >= tr(P S S^T)``)
initial set     ``[[gamma, z_v^T], [z_v, Q]] >= 0`` for every initial vertex ``z_v`` (see ``initial_error``)
unsafe piece    ``a~^T Q a~ <= (b - a^T xh*)^2`` for the chosen face ``a^T x <= b`` of the piece
exits (strict)  the same for every face of ``X``, for ``x`` and for ``xh``
inputs          ``[[((1 - eta) b_k)^2, Y_k], [Y_k^T, Q1]] >= 0`` and ``sum_j |F_w,kj| max|W_j| <= eta b_k``
useful          ``gamma + T (psi + rho max|omega|^2/(2p)) <= 1``
==============  ===========================================================================

so ``E[B(z+)] <= kappa B + rho |omega|^2/(2p) + psi``, ``B <= gamma`` on the initial set, the
sublevel set ``{B <= 1}`` lies in the safe half-spaces (and in ``X``), and ``u`` stays in ``U`` on
it.  Each LMI is posed as an SOS constraint ``v^T M v`` in auxiliary variables ``v``, so the
solution passes the same independent validation as every certificate.  The LMI barrier is a
design device: the guarantee of the synthesized controller comes from re-certifying the
polynomial closed loop with :func:`netbarrier.certificates.barrier.synthesize_local_barrier`.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace

import numpy as np

from ..enums import CertificateStatus, DomainMode
from ..errors import ModelError
from ..options import CertificationOptions
from ..math import Polynomial
from ..math.parametric import ParametricPolynomial
from ..sos import SOSProgram, solve_program
from ..models.systems import Controller, Estimator, Subsystem, hat, jacobian, make_controller
from ..validate.verify import CertificateStatus, VerificationSettings, verify_certificate

MAX_HALF_SPACE_COMBINATIONS = 16
# an LMI solution is a design, re-certified afterwards: the exact (rational) fallback is not worth its time
FLOAT_ONLY = VerificationSettings(exact=False)


def design_kappa_grid(options: CertificationOptions) -> tuple[float, ...]:
    """The κ̃ values the LMI design tries: the ``options.kappa`` grid, or ``options.synthesis_kappa``
    when ``kappa`` is one value (one SDP each; the best verified one is kept)."""
    return options.kappa if isinstance(options.kappa, tuple) else options.synthesis_kappa


@dataclass(frozen=True, eq=False)
class SynthesisResult:
    """An LMI synthesis.  ``controller`` and the numbers exist only when ``status`` is verified.

    Attributes
    ----------
    status : CertificateStatus
        The validator's verdict on the best solution (or infeasible, ...).
    reason : str
        One line on why.
    controller : Controller or None
        The affine feedback ``u = u* + F (xh - xh*) + F_w wh`` (verified results).
    gain, feedforward : ndarray or None
        ``F`` and ``F_w``.
    equilibrium, equilibrium_input : ndarray or None
        The design point ``xh*`` and ``u*``.
    barrier_matrix : ndarray or None
        ``P`` of the barrier ``B = z^T P z`` over ``z = (xh - xh*, e)``.
    decay : float or None
        κ̃ of the best solution.
    initial_level : float or None
        γ.
    offset : float or None
        ψ̃.
    gain_sum : float or None
        ρ̃.
    half_spaces : tuple
        The separating face ``(a, b)`` chosen per unsafe piece.
    attempts : list of dict
        Every ``(kappa~, faces)`` combination tried, with its status.
    """

    status: CertificateStatus
    reason: str
    controller: Controller | None = None
    gain: np.ndarray | None = None            # F
    feedforward: np.ndarray | None = None     # F_w
    equilibrium: np.ndarray | None = None     # xh*
    equilibrium_input: np.ndarray | None = None  # u*
    barrier_matrix: np.ndarray | None = None  # P over z = (xh - xh*, e)
    decay: float | None = None
    initial_level: float | None = None
    offset: float | None = None
    gain_sum: float | None = None
    half_spaces: tuple = ()
    attempts: list = field(default_factory=list)

    @property
    def verified(self) -> bool:
        """Whether the best solution was validated (``controller`` and the numbers exist)."""
        return self.status is CertificateStatus.VERIFIED

    def to_dict(self) -> dict:
        """JSON-ready dictionary: status, reason, the attempts and, if verified, ``F``, ``F_w``, the equilibrium, ``P``, κ̃, γ, ψ̃, ρ̃ and the half-spaces."""
        out = {"status": self.status.value, "reason": self.reason, "attempts": self.attempts}
        if self.verified:
            out.update(F=self.gain.tolist(), F_w=self.feedforward.tolist(), equilibrium=self.equilibrium.tolist(),
                       equilibrium_input=self.equilibrium_input.tolist(), P=self.barrier_matrix.tolist(),
                       kappa=self.decay, gamma=self.initial_level, psi=self.offset, rho=self.gain_sum,
                       half_spaces=[list(h) for h in self.half_spaces],
                       law=[str(p) for p in self.controller.law])
        return out


# ------------------------------------------------------------------ the linear model
def linear_model(sub: Subsystem, est: Estimator, equilibrium=None):
    """``(A, B, A_w, G, C, H, K, c, xh*, u*)`` of the subsystem ``sub`` at its design point.

    ``est`` must be a Luenberger estimator (its gain is ``K``) and both noises zero-mean
    Gaussian; ``equilibrium`` is the state ``xh*`` to linearise near (default: the centre of
    ``X_a``), moved to a fixed point of the dynamics by Gauss-Newton.
    """
    if est.gain is None:
        raise ModelError("controller synthesis needs a Luenberger estimator (a gain K)")
    for label, model in (("process", sub.process_noise_model), ("measurement", sub.measurement_noise_model)):
        if not hasattr(model, "covariance"):
            raise ModelError(f"controller synthesis needs Gaussian {label} noise, got {type(model).__name__}")
        if np.any(np.asarray(model.mean) != 0):
            raise ModelError(f"controller synthesis needs zero-mean {label} noise (a mean is a constant drift)")
    n, m = sub.n_states, len(sub.inputs)
    center = sub.initial_set.center if equilibrium is None else np.asarray(equilibrium, dtype=float)
    if center.shape != (n,):
        raise ModelError(f"the equilibrium needs {n} values (one per state), got {center.size}")

    def jac(point):
        full = np.zeros(len(sub.space))
        full[:n], full[n:n + m] = point[:n], point[n:]
        return (jacobian(sub.dynamics, sub.states, full), jacobian(sub.dynamics, sub.inputs, full), full)

    point = np.concatenate([center, np.zeros(m)])
    for _ in range(20):  # Gauss-Newton on f(x, u) = x, least-norm step towards the centre
        A, B, full = jac(point)
        residual = np.array([f.evaluate(full) for f in sub.dynamics]) - point[:n]
        J = np.hstack([A - np.eye(n), B])
        pull = np.concatenate([point[:n] - center, np.zeros(m)]) if equilibrium is None else np.zeros(n + m)
        if equilibrium is not None:
            J = np.hstack([np.zeros((n, n)), B])
        step = -np.linalg.lstsq(J, residual, rcond=None)[0]
        null = np.eye(n + m) - np.linalg.pinv(J) @ J
        point = point + step - null @ pull
        if np.abs(residual).max() < 1e-13:
            break
    A, B, full = jac(point)
    if np.abs(np.array([f.evaluate(full) for f in sub.dynamics]) - point[:n]).max() > 1e-9:
        raise ModelError("no input holds the linearised subsystem at rest near the requested design point")
    A_w = jacobian(sub.dynamics, sub.internal_inputs, full) if sub.internal_inputs else np.zeros((n, 0))
    G = jacobian(sub.dynamics, sub.process_noise, full) if sub.process_noise else np.zeros((n, 0))
    C = jacobian(sub.measurement, sub.states, full)
    H = jacobian(sub.measurement, sub.measurement_noise, full) if sub.measurement_noise else np.zeros((len(C), 0))
    return A, B, A_w, G, C, H, np.asarray(est.gain, float), point[:n], point[n:]


# ------------------------------------------------------------------ LMIs as SOS constraints
class _LMIs:
    """Scalar decisions, matrices of them, and ``M >= 0`` posed as ``v^T M v`` SOS."""

    def __init__(self, size: int):
        self.v = tuple(f"v{k}" for k in range(size))
        self.prog = SOSProgram(self.v)
        self.zero = ParametricPolynomial.from_polynomial(Polynomial.zero(self.v))

    def scalar(self, name, nonnegative=False):
        return self.prog.new_scalar(name, nonnegative=nonnegative)

    def symmetric(self, name, n):
        out = np.empty((n, n), dtype=object)
        for i in range(n):
            for j in range(i, n):
                out[i, j] = out[j, i] = self.scalar(f"{name}[{i},{j}]")
        return out

    def matrix(self, name, rows, cols):
        out = np.empty((rows, cols), dtype=object)
        for i, j in itertools.product(range(rows), range(cols)):
            out[i, j] = self.scalar(f"{name}[{i},{j}]")
        return out

    def psd(self, blocks, name):
        matrix = np.block([[np.asarray(b, dtype=object) for b in row] for row in blocks])
        size = matrix.shape[0]
        var = [Polynomial.variable(v, self.v) for v in self.v[:size]]
        terms = []
        for i in range(size):
            for j in range(i, size):
                entry = matrix[i, j]
                if isinstance(entry, (int, float, np.floating)) and entry == 0:
                    continue
                terms.append((entry if i == j else 2 * entry) * (var[i] * var[j]))
        self.prog.add_sos(ParametricPolynomial.sum([self.zero + t for t in terms]), name)


def _objects(a) -> np.ndarray:
    return np.asarray(a, dtype=float).astype(object)


def _quadratic(a, Q):
    """``a^T Q a`` for numeric ``a`` and a decision matrix ``Q``."""
    a = np.asarray(a, float)
    return sum((a[i] * a[j] * Q[i, j] for i, j in itertools.product(range(len(a)), repeat=2) if a[i] * a[j]),
               start=0.0)


def _faces(box_lower, box_upper, inside):
    """Faces ``a^T x <= b`` that put the box piece on their far side and ``inside`` strictly on the near one.

    The piece has ``lower_j <= x_j <= upper_j``; ``x_j <= lower_j`` and ``x_j >= upper_j`` separate it.
    """
    out = []
    for j in range(len(box_lower)):
        e = np.zeros(len(box_lower))
        e[j] = 1.0
        if inside[j] < box_lower[j]:
            out.append((tuple(e), float(box_lower[j])))
        if inside[j] > box_upper[j]:
            out.append((tuple(-e), float(-box_upper[j])))
    return out


def _noise_factor(cov: np.ndarray) -> np.ndarray:
    """``L`` with ``L L^T = cov`` (a symmetric square root, so a singular covariance is fine)."""
    values, vectors = np.linalg.eigh(np.asarray(cov, float))
    return vectors * np.sqrt(np.maximum(values, 0.0))


def _state_faces(box, inside):
    out = []
    for j in range(len(box.lower)):
        e = np.zeros(len(box.lower))
        e[j] = 1.0
        out += [(tuple(e), float(box.upper[j])), (tuple(-e), float(-box.lower[j]))]
    return [(a, b) for a, b in out if np.dot(a, inside) < b]


def _program(model, sub, opts, decay, half_spaces):
    A, B, A_w, G, C, H, K, xs, us = model
    n, m, p = A.shape[0], B.shape[1], A_w.shape[1]
    S1 = G @ _noise_factor(sub.process_noise_model.covariance) if G.shape[1] else np.zeros((n, 0))
    S2 = K @ H @ _noise_factor(sub.measurement_noise_model.covariance) if H.shape[1] else np.zeros((n, 0))
    S = np.vstack([np.hstack([np.zeros((n, S1.shape[1])), S2]), np.hstack([S1, -S2])])  # z-noise: S xi
    r = S.shape[1]
    lmi = _LMIs(max(4 * n + 2 * p, r + 2 * n, 1 + 2 * n, 1 + n))
    Q1, Q2 = lmi.symmetric("Q1", n), lmi.symmetric("Q2", n)
    Y = lmi.matrix("Y", m, n)
    Fw = lmi.matrix("F_w", m, p) if opts.synthesis_feedforward and p else np.full((m, p), 0.0, dtype=object)
    gamma, psi, rho = lmi.scalar("gamma", True), lmi.scalar("psi", True), lmi.scalar("rho", True)
    Z = lmi.symmetric("Z", r) if r else None
    zeros = lambda a, b: np.full((a, b), 0.0, dtype=object)  # noqa: E731
    Q = np.block([[Q1, zeros(n, n)], [zeros(n, n), Q2]])
    MQ = np.block([[_objects(A) @ Q1 + _objects(B) @ Y, _objects(K @ C) @ Q2],
                   [zeros(n, n), _objects(A - K @ C) @ Q2]])
    Nw = np.block([[zeros(n, p), _objects(A_w) + _objects(B) @ Fw], [_objects(A_w), _objects(-A_w)]])
    eye_rho = np.full((2 * p, 2 * p), 0.0, dtype=object)
    for k in range(2 * p):
        eye_rho[k, k] = rho * (1.0 / (2 * p))
    if p:
        lmi.psd([[decay * Q, zeros(2 * n, 2 * p), MQ.T], [zeros(2 * p, 2 * n), eye_rho, Nw.T], [MQ, Nw, Q]],
                "decrease")
    else:
        lmi.psd([[decay * Q, MQ.T], [MQ, Q]], "decrease")
    if r:
        lmi.psd([[Z, _objects(S.T)], [_objects(S), Q]], "noise")
        lmi.prog.add_inequality(psi - sum((Z[k, k] for k in range(r)), start=0.0), "psi>=trZ")
    Xa = sub.initial_set
    corners = Xa.corners()
    pairs = itertools.product(corners, corners) if opts.synthesis_initial_error == "box" else ((c, c) for c in corners)
    for k, (xh0, x0) in enumerate(pairs):
        zv = np.concatenate([xh0 - xs, x0 - xh0])
        lmi.psd([[np.array([[gamma]], dtype=object), _objects(zv)[None, :]], [_objects(zv)[:, None], Q]],
                f"initial[{k}]")
    both = np.hstack([np.eye(n), np.eye(n)])  # x - xh* = (xh - xh*) + e
    for k, (a, b) in enumerate(half_spaces):
        lmi.prog.add_inequality((b - np.dot(a, xs)) ** 2 - _quadratic(both.T @ np.asarray(a), Q), f"unsafe[{k}]")
    if opts.domain == DomainMode.STRICT:
        for k, (a, b) in enumerate(_state_faces(sub.state_set, xs)):
            margin = (b - np.dot(a, xs)) ** 2
            lmi.prog.add_inequality(margin - _quadratic(both.T @ np.asarray(a), Q), f"exit.x[{k}]")
            lmi.prog.add_inequality(margin - _quadratic(a, Q1), f"exit.xh[{k}]")
    U = sub.input_set
    W = sub.internal_input_set
    wmax = np.maximum(np.abs(W.lower), np.abs(W.upper)) if p else np.zeros(0)
    for k in range(m):
        room = min(U.upper[k] - us[k], us[k] - U.lower[k])
        if room <= 0:
            raise ModelError(f"the equilibrium input {us[k]:.6g} is not inside U: no input margin is left")
        lmi.psd([[np.array([[((1 - opts.synthesis_input_share) * room) ** 2]], dtype=object), Y[k][None, :]],
                 [Y[k][:, None], Q1]], f"input[{k}]")
        if opts.synthesis_feedforward and p:
            bounds = [lmi.scalar(f"|F_w[{k},{j}]|", True) for j in range(p)]
            for j in range(p):
                lmi.prog.add_inequality(bounds[j] - Fw[k, j], f"|F_w[{k},{j}]|+")
                lmi.prog.add_inequality(bounds[j] + Fw[k, j], f"|F_w[{k},{j}]|-")
            lmi.prog.add_inequality(opts.synthesis_input_share * room - sum((bounds[j] * wmax[j] for j in range(p)), start=0.0),
                                    f"feedforward[{k}]")
    energy = float(np.sum(wmax ** 2) * 2 / (2 * p)) if p else 0.0  # max |(w, wh)|^2 / (2p)
    objective = gamma + opts.horizon * (psi + energy * rho)
    lmi.prog.add_inequality(1.0 - objective, "useful")
    lmi.prog.minimize(objective)
    return lmi, dict(Q1=Q1, Q2=Q2, Y=Y, Fw=Fw, gamma=gamma, psi=psi, rho=rho, objective=objective)


def _value(result, entry) -> float:
    return float(entry) if isinstance(entry, (int, float)) else result.value(entry)


def synthesize_controller(subsystem: Subsystem, estimator: Estimator, options: CertificationOptions | None = None,
                          name: str = "synthesized", rng=0) -> SynthesisResult:
    """Joint quadratic barrier and affine feedback by LMIs (see module doc).

    Every combination of one separating face per unsafe piece (at most
    ``MAX_HALF_SPACE_COMBINATIONS``) and every ``kappa~`` is one SDP; the verified solution with
    the smallest ``gamma + T psi_eff`` is returned.  ``infeasible`` means no quadratic barrier with
    an affine feedback gives a useful bound (``gamma + T psi_eff < 1``) for this specification.

    Parameters
    ----------
    subsystem, estimator : Subsystem, Estimator
        The subsystem (linearised at its design point) and its Luenberger estimator.
    options : CertificationOptions, optional
        The κ̃ grid (:func:`design_kappa_grid`), horizon, domain mode, solver and the ``synthesis_*``
        settings (default ``CertificationOptions()``).
    name : str, optional
        The name of the designed controller (default ``"synthesized"``).
    rng : int or Generator, optional
        Seed of the validator (default 0).
    """
    opts = options or CertificationOptions()
    model = linear_model(subsystem, estimator, opts.synthesis_equilibrium)
    xs, us = model[7], model[8]
    pieces = [_faces(b.lower, b.upper, xs) for b in subsystem.unsafe_set.boxes]
    if any(not faces for faces in pieces):
        return SynthesisResult(CertificateStatus.INFEASIBLE, "the design point lies in an unsafe piece's slab: "
                               "no face of that piece separates it")
    combos = list(itertools.islice(itertools.product(*pieces), MAX_HALF_SPACE_COMBINATIONS))
    attempts, best = [], None
    for decay in design_kappa_grid(opts):
        for faces in combos:
            lmi, d = _program(model, subsystem, opts, float(decay), faces)
            result = solve_program(lmi.prog, solver=opts.solver, margin_first=1e-7)
            check = verify_certificate(result, rng=rng, settings=FLOAT_ONLY)
            row = {"kappa": float(decay), "half_spaces": [list(f) for f in faces], "status": check.status.value}
            if check.verified:
                row["objective"] = result.value(d["objective"])
            attempts.append(row)
            if check.verified and (best is None or row["objective"] < best[0]["objective"]):
                best = (row, result, d, faces)
    if best is None:
        statuses = {a["status"] for a in attempts}
        status = CertificateStatus.INFEASIBLE if statuses == {CertificateStatus.INFEASIBLE} else (
            CertificateStatus.UNVERIFIED if CertificateStatus.UNVERIFIED in statuses else CertificateStatus.SOLVER_FAILURE)
        return SynthesisResult(status, f"no LMI solution verified ({', '.join(sorted(statuses))} over "
                               f"{len(attempts)} SDPs)", attempts=attempts)
    row, result, d, faces = best
    val = np.vectorize(lambda e: _value(result, e), otypes=[float])
    Q1, Q2, Y, Fw = val(d["Q1"]), val(d["Q2"]), val(d["Y"]), val(d["Fw"]).reshape(len(us), -1)
    F = np.linalg.solve(Q1.T, Y.T).T
    P = np.linalg.inv(np.block([[Q1, np.zeros_like(Q1)], [np.zeros_like(Q2), Q2]]))
    constant = [us[k] - np.dot(F[k], xs) for k in range(len(us))]  # u = u* + F (xh - xh*) + F_w wh
    controller = affine_controller(subsystem, estimator, np.column_stack([F, Fw, constant]), name)
    return SynthesisResult(CertificateStatus.VERIFIED, "LMIs verified", controller, F, Fw, xs, us, P, row["kappa"],
                           result.value(d["gamma"]), result.value(d["psi"]), result.value(d["rho"]),
                           tuple(faces), attempts)


def design_controller(subsystem: Subsystem, estimator: Estimator, options: CertificationOptions | None = None,
                      name: str = "synthesized") -> list[tuple[str, SynthesisResult]]:
    """:func:`synthesize_controller` in ``options.domain``, then, if that fails, in "assumed" mode.

    An assumed-mode design is only a design: the certificates are still computed in the caller's
    mode.  Returns every ``(domain, result)`` tried; the last one is the design to use (when verified).
    ``subsystem``, ``estimator``, ``options`` and ``name`` are :func:`synthesize_controller`'s.
    """
    opts = options or CertificationOptions()
    attempts = []
    for mode in dict.fromkeys((opts.domain, DomainMode.ASSUMED)):
        attempts.append((mode, synthesize_controller(subsystem, estimator, replace(opts, domain=mode), name)))
        if attempts[-1][1].verified:
            break
    return attempts


def affine_controller(sub: Subsystem, est: Estimator, coefficients, name: str = "synthesized") -> Controller:
    """``u_k = sum_j c_kj xh_j + sum_j c_k,n+j wh_j + c_k,last`` over the estimator space.

    ``coefficients`` has one row per input (a single row may be given flat), ordered like
    the estimates ``xh``, then ``wh``, then the constant.  The law is a
    :class:`~netbarrier.models.systems.Controller` called ``name`` over the estimator ``est``'s space of
    subsystem ``sub``.
    """
    rows = np.atleast_2d(np.asarray(coefficients, dtype=float))
    names = [hat(s) for s in sub.states] + [hat(w) for w in sub.internal_inputs]
    if rows.shape != (len(sub.inputs), len(names) + 1):
        raise ModelError(f"an affine law of this subsystem has {len(sub.inputs)} row(s) of {len(names) + 1} "
                         f"coefficients ({', '.join(names)}, 1), got shape {rows.shape}")
    law = []
    for row in rows:
        poly = Polynomial.constant(float(row[-1]), est.space)
        for value, v in zip(row[:-1], names):
            poly = poly + float(value) * Polynomial.variable(v, est.space)
        law.append(poly)
    return make_controller(sub, est, tuple(law), name)
