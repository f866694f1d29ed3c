"""Estimator design (SPEC 1, 6.4): a Luenberger gain chosen for the tube, its error dynamics certified stable.

The model's Luenberger estimator (eq. 2.4, :func:`netbarrier.models.systems.luenberger`) is
``xh+ = f(xh, u, wh, 0) + K (y2 - h2(xh, 0))``.  For affine dynamics ``f = A x + B u + A_w w + G s1 + c``
and measurements ``h2 = C x + H s2 + d`` the estimation error ``e = x - xh`` obeys

.. math::  e^+ = (A - K C)\\, e + A_w (w - \\hat w) + G s_1 - K H s_2,

so the gain acts on the error through ``M = A - K C`` only (and on the estimate through ``K C e``).

==================  =========================================================================
step                what it does
==================  =========================================================================
candidates          the steady-state (predictor) Kalman gain ``K = A P C^T (C P C^T + R)^-1``,
                    ``P`` the stabilising solution of the dual Riccati equation
                    ``P = A P A^T + Q - A P C^T (C P C^T + R)^-1 C P A^T`` (scipy,
                    ``solve_discrete_are(A^T, C^T, Q, R)``), with ``R = H Sigma_2 H^T`` and the
                    process covariance ``G Sigma_1 G^T`` scaled by each of :data:`OBSERVER_WEIGHTS`
                    (a larger weight trusts the measurement more: a faster observer, which the
                    tube prefers when the initial error box ``E0`` dominates the noise)
certificate         :func:`certify_error_contraction`: a rational ``P`` and a rational ``t < 1`` with
                    ``P > 0`` and ``t^2 P - M^T P M > 0`` checked in exact arithmetic
                    (``fractions.Fraction``, :func:`~netbarrier.validate.exact.is_positive_definite`,
                    every float datum read as the rational it is); then ``|M e|_P < t |e|_P`` for
                    every ``e != 0`` and the spectral radius of ``M`` is below ``t``
==================  =========================================================================

A gain whose certificate fails is rejected with a reason (a result, not an exception); numpy's
eigenvalues are shown for information and never accepted as the certificate.  The tube
certificate of the closed loop does not rely on this contraction (it bounds the whole horizon
directly); the contraction is the estimator's own design guarantee, re-checked whenever a
designed gain is read back.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from ..enums import BoundSide
from ..errors import ModelError
from ..math.rounding import format_bound
from ..validate.exact import exact, is_positive_definite

__all__ = ["ErrorContraction", "OBSERVER_WEIGHTS", "error_matrix", "certify_error_contraction",
           "observer_contraction", "kalman_observer_gain", "observer_candidates"]

# the process-covariance weights of the Kalman candidates (relative to the model's noise)
OBSERVER_WEIGHTS = (0.1, 1.0, 10.0, 100.0)
# where between the spectral radius r and 1 the certificate's contraction t is tried: t = r + f (1 - r)
_CONTRACTION_STEPS = (0.02, 0.2, 0.6)


@dataclass(frozen=True, eq=False)
class ErrorContraction:
    """The exact certificate (or its refusal) that the estimation error ``e+ = M e`` contracts.

    Attributes
    ----------
    verified : bool
        Whether ``P > 0`` and ``t^2 P - M^T P M > 0`` held in exact rational arithmetic with ``t < 1``.
    reason : str
        One line: what was certified, or why the gain is rejected.
    factor : float or None
        ``t``, the certified contraction in the ``P``-norm (``|e+|_P < t |e|_P`` without noise; the
        spectral radius of ``M`` is below it): a short decimal (4 significant digits, more near 1), the float nearest to the
        rational that was checked; verified only.
    spectral_radius : float or None
        numpy's estimate of the spectral radius of ``M`` (information only, never the certificate).
    lyapunov : tuple or None
        The rational ``P`` (rows of ``Fraction``), verified only.
    """

    verified: bool
    reason: str
    factor: float | None = None
    spectral_radius: float | None = None
    lyapunov: tuple | None = None

    def to_dict(self) -> dict:
        """JSON-ready: verified, reason, the certified factor, the numerical spectral radius and ``P`` (floats)."""
        return {"verified": self.verified, "reason": self.reason, "factor": self.factor,
                "spectral_radius": self.spectral_radius,
                "lyapunov": None if self.lyapunov is None else [[float(v) for v in row] for row in self.lyapunov]}


def _affine_coefficients(polys, names) -> list[list[Fraction]]:
    """The exact coefficient of each variable of ``names`` in each of the affine ``polys``."""
    rows = []
    for p in polys:
        if p.degree > 1:
            raise ModelError("the error dynamics are not linear (a dynamics or measurement polynomial has degree > 1)")
        terms = p.terms()
        rows.append([exact(terms.get(tuple(int(v == n) for v in p.variables), 0.0)) for n in names])
    return rows


def error_matrix(sub, gain) -> list[list[Fraction]]:
    """``M = A - K C`` of the Luenberger estimator of ``sub`` with the gain ``gain`` (states x measurements),
    exactly: ``A`` and ``C`` the coefficients of the states in the affine dynamics and measurements, every
    float read as the rational it is.  Raises ModelError for a subsystem that is not affine or a gain of
    the wrong shape."""
    K = np.atleast_2d(np.asarray(gain, dtype=float))
    n, q = sub.n_states, len(sub.measurement)
    if K.shape != (n, q):
        raise ModelError(f"the estimator gain must be {n}x{q} (states x measurements), got "
                         f"{K.shape[0]}x{K.shape[1]}")
    if not np.all(np.isfinite(K)):
        raise ModelError("the estimator gain has a non-finite entry")
    A = _affine_coefficients(sub.dynamics, sub.states)
    C = _affine_coefficients(sub.measurement, sub.states)
    Kq = [[exact(v) for v in row] for row in K]
    return [[A[i][j] - sum((Kq[i][k] * C[k][j] for k in range(q)), Fraction(0)) for j in range(n)]
            for i in range(n)]


def _congruence(M, P) -> list[list[Fraction]]:
    """``M^T P M`` exactly."""
    n = len(M)
    PM = [[sum((P[i][k] * M[k][j] for k in range(n)), Fraction(0)) for j in range(n)] for i in range(n)]
    return [[sum((M[k][i] * PM[k][j] for k in range(n)), Fraction(0)) for j in range(n)] for i in range(n)]


def _rational_lyapunov(Mf: np.ndarray, t: float):
    """A symmetric rational ``P`` with ``(M/t)^T P (M/t) - P = -I`` numerically, or None."""
    from scipy.linalg import solve_discrete_lyapunov

    try:
        P = solve_discrete_lyapunov((Mf / t).T, np.eye(len(Mf)))
    except (ValueError, np.linalg.LinAlgError):
        return None
    P = (P + P.T) / 2
    if not np.all(np.isfinite(P)):
        return None
    n = len(P)
    return [[exact(P[min(i, j), max(i, j)]) for j in range(n)] for i in range(n)]


def _decimal_below_one(value: float) -> str | None:
    """The shortest decimal of at least 4 significant digits that is ``>= value`` and ``< 1`` (None if none)."""
    for digits in range(4, 18):
        text = format_bound(value, BoundSide.UPPER, digits)
        if Fraction(text) < 1:
            return text
    return None


def certify_error_contraction(matrix) -> ErrorContraction:
    """The exact certificate that ``e+ = M e`` contracts, for the square ``matrix`` ``M`` (rationals, or
    floats read exactly): a rational ``P`` from the discrete Lyapunov equation of ``M / t`` (scipy), then
    ``t < 1``, ``P > 0`` and ``t^2 P - M^T P M > 0`` checked in ``Fraction`` arithmetic, for a few ``t``
    between the numerical spectral radius and 1.  A matrix whose certificate fails gives an unverified
    result with the reason."""
    M = [[v if isinstance(v, Fraction) else exact(v) for v in row] for row in matrix]
    n = len(M)
    if n == 0:
        return ErrorContraction(True, "no error states: nothing to contract", 0.0, 0.0, ())
    Mf = np.array([[float(v) for v in row] for row in M])
    if not np.all(np.isfinite(Mf)):
        return ErrorContraction(False, "the error matrix A - K C has a non-finite entry")
    radius = float(np.max(np.abs(np.linalg.eigvals(Mf))))
    if radius >= 1:
        return ErrorContraction(False, f"the error dynamics A - K C are not stable (spectral radius about "
                                       f"{radius:.6g} >= 1)", None, radius)
    for step in _CONTRACTION_STEPS:
        text = _decimal_below_one(radius + step * (1 - radius))
        if text is None:
            continue
        tq = Fraction(text)  # the decimal exactly
        P = _rational_lyapunov(Mf, float(tq))
        if P is None or not is_positive_definite(P):
            continue
        MPM = _congruence(M, P)
        if is_positive_definite([[tq * tq * P[i][j] - MPM[i][j] for j in range(n)] for i in range(n)]):
            return ErrorContraction(True, f"exact Lyapunov certificate: norm_P((A - K C) e) < {text} norm_P(e) "
                                          f"(spectral radius < {text} < 1)", float(tq), radius, tuple(map(tuple, P)))
    return ErrorContraction(False, f"no exact Lyapunov certificate found for A - K C (spectral radius about "
                                   f"{radius:.6g}, too close to 1 or the matrix too ill-conditioned)", None, radius)


def observer_contraction(sub, gain) -> ErrorContraction:
    """The exact contraction certificate of the error dynamics ``A - K C`` of ``sub`` with the estimator
    gain ``gain`` (:func:`error_matrix`, :func:`certify_error_contraction`); a subsystem or gain the
    certificate does not apply to gives an unverified result with the reason."""
    try:
        M = error_matrix(sub, gain)
    except ModelError as exc:
        return ErrorContraction(False, str(exc))
    return certify_error_contraction(M)


def kalman_observer_gain(A, C, Q, R) -> np.ndarray:
    """The steady-state predictor Kalman gain ``K = A P C^T (C P C^T + R)^-1`` of ``x+ = A x + v``,
    ``y = C x + m`` with ``Cov v = Q`` and ``Cov m = R``; ``P`` is the stabilising solution of the dual
    Riccati equation (scipy's ``solve_discrete_are(A^T, C^T, Q, R)``), the steady-state error covariance
    of the estimator ``xh+ = A xh + K (y - C xh)``.  Raises ModelError when it does not exist (``(A, C)``
    not detectable, or ``R`` singular)."""
    from scipy.linalg import solve_discrete_are

    A, C, Q, R = (np.atleast_2d(np.asarray(a, float)) for a in (A, C, Q, R))
    try:
        P = solve_discrete_are(A.T, C.T, Q, R)
        K = A @ P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ModelError(f"no steady-state Kalman gain: {exc}") from None
    if not np.all(np.isfinite(K)):
        raise ModelError("no steady-state Kalman gain: the Riccati solution is not finite")
    return K


def observer_candidates(sub, weights=OBSERVER_WEIGHTS) -> list[np.ndarray]:
    """The convex stage's estimator gains of the affine-Gaussian ``sub``: one steady-state Kalman gain
    (:func:`kalman_observer_gain`) per entry of ``weights``, the process covariance ``G Sigma_1 G^T``
    multiplied by it and the measurement covariance ``H Sigma_2 H^T`` kept; a weight for which no gain
    exists is skipped (the list may be empty).  Each gain is still to be certified
    (:func:`observer_contraction`)."""
    A = np.array([[float(v) for v in row] for row in _affine_coefficients(sub.dynamics, sub.states)])
    C = np.array([[float(v) for v in row] for row in _affine_coefficients(sub.measurement, sub.states)])
    G = np.array([[float(v) for v in row] for row in _affine_coefficients(sub.dynamics, sub.process_noise)])
    H = np.array([[float(v) for v in row] for row in _affine_coefficients(sub.measurement, sub.measurement_noise)])
    G, H = G.reshape(sub.n_states, len(sub.process_noise)), H.reshape(len(sub.measurement), -1)
    Q = G @ np.atleast_2d(sub.process_noise_model.covariance) @ G.T if G.size else np.zeros((sub.n_states,) * 2)
    R = H @ np.atleast_2d(sub.measurement_noise_model.covariance) @ H.T if H.size else \
        np.zeros((len(sub.measurement),) * 2)
    out = []
    for w in weights:
        try:
            out.append(kalman_observer_gain(A, C, w * Q, R))
        except ModelError:
            continue
    return out
