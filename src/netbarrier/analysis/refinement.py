"""Refinement of a controller (SPEC 6.3): the certified bound as the objective of a local search.

Starting from a controller (an LMI design, :mod:`netbarrier.analysis.synthesis`), every evaluation fixes
the affine law ``u = sum_j a_j xh_j + sum_j c_j wh_j + e`` and runs one certified local barrier
search (:func:`netbarrier.certificates.barrier.synthesize_local_barrier`, any degree) with the input
conditions on (``B >= lambda`` wherever ``u`` leaves ``U``), so ``u`` is certified to stay in ``U``
until the bounded event.  The objective is the sound local bound ``delta_i`` (approach B:
``delta_i + theta_i``); a candidate whose certificate does not verify scores 1 (no guarantee).  Nelder-Mead (SciPy)
explores the coefficients within ``budget`` evaluations, and the best evaluated candidate is
returned, the start included, so refinement never returns a worse bound than its start.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..enums import CertificateStatus
from ..options import CertificationOptions
from ..certificates.barrier import LocalBarrierResult, synthesize_local_barrier
from ..errors import ModelError
from .synthesis import affine_controller
from ..models.systems import Controller, Estimator, Subsystem, hat


def affine_coefficients(sub: Subsystem, est: Estimator, ctrl: Controller) -> tuple[list[str], np.ndarray]:
    """Names and values of an affine law's coefficients (one input): ``xh...``, ``wh...``, ``1``.

    The law is ``ctrl``'s for subsystem ``sub`` (one input, degree <= 1) over the estimator
    ``est``'s variables; anything else is a ModelError.
    """
    if len(sub.inputs) != 1:
        raise ModelError("refinement searches one input's affine law; this subsystem has "
                         f"{len(sub.inputs)} inputs")
    names = [hat(s) for s in sub.states] + [hat(w) for w in sub.internal_inputs]
    law = ctrl.law[0]
    if law.degree > 1:
        raise ModelError(f"refinement needs an affine law, got degree {law.degree}: {law}")
    terms = law.terms()
    values = []
    for name in names:
        row = tuple(1 if v == name else 0 for v in law.variables)
        values.append(terms.get(row, 0.0))
    values.append(terms.get((0,) * len(law.variables), 0.0))
    return names + ["1"], np.array(values, dtype=float)


@dataclass(frozen=True, eq=False)
class Evaluation:
    """One certified evaluation of an affine law during the refinement.

    Attributes
    ----------
    coefficients : ndarray
        The law's coefficients, in the order of :func:`affine_coefficients`' names.
    status : str
        The local certificate's status (``"verified"``, ...).
    bound : float
        The objective: ``min(1, delta_i + theta)`` if verified, else 1.
    result : LocalBarrierResult or None
        The certificate search behind it.
    """

    coefficients: np.ndarray
    status: str
    bound: float
    result: LocalBarrierResult | None = None

    def to_dict(self) -> dict:
        """JSON-ready ``{coefficients, status, bound}`` (the certificate is left out)."""
        return {"coefficients": self.coefficients.tolist(), "status": self.status, "bound": self.bound}


@dataclass(frozen=True, eq=False)
class RefinementResult:
    """The best evaluated controller, its certificate and the history (in evaluation order).

    ``names`` are the coefficient names (``xh...``, ``wh...``, ``1``), ``start`` the evaluation of
    the initial (LMI) law, ``best`` the lowest certified bound and ``controller`` its law."""

    names: list
    start: Evaluation
    best: Evaluation
    controller: Controller
    history: list = field(default_factory=list)

    @property
    def verified(self) -> bool:
        """Whether the best law's certificate was verified."""
        return self.best.status == CertificateStatus.VERIFIED

    def paper_form(self) -> str:
        """``u = a d_hat + b v_hat + c w_hat + e`` (the coefficient names of this subsystem)."""
        parts = [f"{c:+.6g}*{n}" for n, c in zip(self.names[:-1], self.best.coefficients[:-1])]
        return "u = " + " ".join(parts) + f" {self.best.coefficients[-1]:+.6g}"

    def to_dict(self) -> dict:
        """JSON-ready dictionary: the coefficient names, the start and best evaluations, the law in paper form and the history."""
        return {"names": self.names, "start": self.start.to_dict(), "best": self.best.to_dict(),
                "law": self.paper_form(), "history": [e.to_dict() for e in self.history]}


def evaluate_controller(sub: Subsystem, est: Estimator, coefficients, approach: str, options: CertificationOptions,
                        theta: float = 0.0, rng=0) -> Evaluation:
    """One certified evaluation of an affine law (the input conditions are always on).

    Parameters
    ----------
    sub, est : Subsystem, Estimator
        The subsystem and its estimator.
    coefficients : array_like of float
        The affine law's coefficients (:func:`affine_coefficients` order).
    approach : {"A", "B"}
        The approach of the certificate.
    options : CertificationOptions
        The search options (``input_bounds`` is forced on).
    theta : float, optional
        Added to ``delta_i`` (approach B's estimation-error bound; default 0).
    rng : int or Generator, optional
        Seed of the validator (default 0).
    """
    ctrl = affine_controller(sub, est, coefficients, "refined")
    result = synthesize_local_barrier(sub, est, ctrl, approach, replace(options, input_bounds=True), rng=rng,
                                      diagnose=False)
    bound = min(1.0, result.delta().value + theta) if result.verified else 1.0
    return Evaluation(np.array(coefficients, float), result.status.value, bound, result)


def refine_controller(sub: Subsystem, est: Estimator, controller: Controller, approach: str,
                      options: CertificationOptions, budget: int = 20, theta: float = 0.0, step: float = 0.1,
                      rng=0) -> RefinementResult:
    """Nelder-Mead over the affine law's coefficients with the certified bound as objective.

    Parameters
    ----------
    sub, est : Subsystem, Estimator
        The subsystem and its estimator.
    controller : Controller
        The starting affine law (one input), typically the LMI design.
    approach : {"A", "B"}
        The approach of the certificates.
    options : CertificationOptions
        The search options of every evaluation (the input conditions are on).
    budget : int
        Certified evaluations in total, the start included (default 20).
    theta : float
        Added to ``delta_i`` (approach B's estimation-error bound; default 0).
    step : float
        Relative size of the initial simplex (default 0.1; 0.01 absolute for zero coefficients).
    rng : int or Generator, optional
        Seed of the validator (default 0).
    """
    from scipy.optimize import minimize

    if int(budget) != budget or budget < 1:
        raise ModelError(f"the refinement budget must be a positive integer, got {budget!r}")
    names, start = affine_coefficients(sub, est, controller)
    history: list[Evaluation] = []

    def objective(c):
        if len(history) >= budget:
            return 2.0  # over budget: never chosen
        history.append(evaluate_controller(sub, est, c, approach, options, theta, rng))
        return history[-1].bound

    objective(start)
    if budget > 1 and history[0].status == CertificateStatus.VERIFIED:
        simplex = [start] + [start + np.eye(len(start))[k] * (step * abs(start[k]) if start[k] else 0.01)
                             for k in range(len(start))]
        minimize(objective, start, method="Nelder-Mead",
                 options={"maxfev": int(budget) - 1, "initial_simplex": np.array(simplex), "xatol": 1e-6,
                          "fatol": 1e-9})
    best = min(history, key=lambda e: (e.bound, len(history)))
    first_best = next(e for e in history if e.bound == best.bound)
    return RefinementResult(names, history[0], first_best, affine_controller(sub, est, first_best.coefficients,
                                                                            "synthesized"), history)
