"""What the paper's printed ACC constants imply (SPEC section 8).  Pure math.

=====================================  ===========================================
printed                                 checked here
=====================================  ===========================================
gamma 0.12, lambda 1, kappa 0.95,       Theorem 3.3 gives delta = 0.12876, i.e. the
psi 0.001, T 10                         printed 87.12 %
SSF eps(s) = 0.3 s^2, mu 0.4,           Theorem 3.6 gives theta = 0.9827, not the
c 1e-5, epsilon 0.01                    printed 3.61 %; 83.51 % = 1 - delta - 0.0361
M, pi~ = 1, K, A, C                     lambda_min(mu M - (1 + 2/pi~)(A-KC)^T M (A-KC))
                                        < 0; the smallest feasible mu; lambda_min(M)
=====================================  ===========================================

These numbers rest on the paper's ``paper-max`` composition, which is not sound
for noisy subsystems; they are reported as the paper's, never as guarantees.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eigh

from ..theory.bounds import theorem_3_3, theorem_3_6
from ..theory.composition import PAPER_MAX_WARNINGS

PUBLISHED = {
    "gamma": 0.12, "lambda": 1.0, "kappa": 0.95, "psi": 0.001, "alpha": 1e-5, "rho": 2e-8, "horizon": 10,
    "M": [[0.0257, 0.0259], [0.0259, 0.0262]], "pi": 1.0, "eps_coefficient": 0.3, "mu": 0.4, "c": 1e-5,
    "epsilon": 0.01, "K": [[1.7], [-0.72]], "A": [[1.0, -1.0], [0.0, 1.0]], "C": [[1.0, 0.0]],
    "printed_safety_A": 0.8712, "printed_theta": 0.0361, "printed_safety_B": 0.8351,
}


def check_published(constants: dict | None = None) -> dict:
    """Recompute the paper's numbers from its printed constants (see module doc)."""
    p = dict(PUBLISHED, **(constants or {}))
    delta = theorem_3_3(p["gamma"], p["lambda"], p["kappa"], p["psi"], p["horizon"],
                        "(paper-max) all vehicles unsafe at once within T")
    level = p["eps_coefficient"] * p["epsilon"] ** 2
    theta = theorem_3_6(0.0, level, p["mu"], p["c"], p["horizon"],
                        "estimation error reaches epsilon within T (with x(0) = xh(0))")
    M, A, K, C = (np.array(p[k], dtype=float) for k in ("M", "A", "K", "C"))
    closed = A - K @ C
    factor = 1.0 + 2.0 / p["pi"]
    lmi = p["mu"] * M - factor * closed.T @ M @ closed
    lmi_min = float(np.linalg.eigvalsh(lmi)[0])
    smallest_mu = float(eigh(factor * closed.T @ M @ closed, M, eigvals_only=True)[-1])
    m_min = float(np.linalg.eigvalsh(M)[0])
    return {
        "constants": {k: p[k] for k in ("gamma", "lambda", "kappa", "psi", "alpha", "rho", "horizon", "mu", "c",
                                        "epsilon", "eps_coefficient")},
        "delta": delta.to_dict(),
        "implied_safety_A": delta.safety,  # the paper's formula (paper-max), not a guarantee
        "printed_safety_A": p["printed_safety_A"],
        "theta": theta.to_dict(),
        "printed_theta": p["printed_theta"],
        "theta_discrepancy": theta.value - p["printed_theta"],
        "printed_safety_B": p["printed_safety_B"],
        "printed_safety_B_equals_1_minus_delta_minus_printed_theta": abs(
            1 - delta.value - p["printed_theta"] - p["printed_safety_B"]) < 5e-5,
        "implied_safety_B": max(0.0, 1 - delta.value - theta.value),
        "ssf_lmi_min_eigenvalue": lmi_min,
        "ssf_lmi_holds": lmi_min >= 0,
        "smallest_feasible_mu": smallest_mu,
        "M_min_eigenvalue": m_min,
        "supported_eps_coefficient": m_min,
        "warnings": list(PAPER_MAX_WARNINGS),
    }


def is_paper_case_study(network) -> bool:
    """Whether ``network`` is the paper's platoon: a chain (each instance fed by the one before)
    of the paper's ACC vehicle (SPEC 8: the matrices ``A``, ``B``, ``C``, the gain ``K`` and the
    sets ``X``, ``X_a``, ``U``), so that the paper's printed numbers belong in its report."""
    from ..models.systems import linearize

    names = [inst.name for inst in network.instances]
    if sorted((e.source, e.target) for e in network.edges) != sorted(zip(names[:-1], names[1:])):
        return False
    distinct = {}  # one check per distinct (subsystem, estimator): N = 10^6 copies are one linearisation
    for inst in network.instances:
        distinct.setdefault((id(inst.subsystem), id(inst.estimator)), inst)
    for inst in distinct.values():
        sub, est = inst.subsystem, inst.estimator
        if est.gain is None or sub.n_states != 2 or len(sub.inputs) != 1 or len(sub.measurement) != 1:
            return False
        try:
            A, B, _, C, _ = linearize(sub)
        except Exception:  # noqa: BLE001 - not linearisable: not the paper's model
            return False
        same = (np.allclose(A, PUBLISHED["A"]) and np.allclose(B, [[0.0], [1.0]]) and np.allclose(C, PUBLISHED["C"])
                and np.allclose(est.gain, PUBLISHED["K"])
                and np.allclose(sub.state_set.lower, [0, -2]) and np.allclose(sub.state_set.upper, [3.5, 3])
                and np.allclose(sub.initial_set.lower, [1, -0.4]) and np.allclose(sub.initial_set.upper, [1.5, 0.4])
                and np.allclose(sub.input_set.lower, [-1]) and np.allclose(sub.input_set.upper, [1]))
        if not same:
            return False
    return True
