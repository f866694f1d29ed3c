"""netbarrier: compositional safety controllers with formal probability guarantees
for networks of partially-observed stochastic control systems.

The library API (imported lazily, so ``import netbarrier`` stays cheap)::

    import netbarrier as nb
    model = nb.load_model("examples/acc_platoon.toml")
    result = nb.run(model, nb.RunOptions(runs=200))
    result.summary["guarantees"]          # every bound, its theorem and its event

=====================================  ===============================================
name                                   what it is
=====================================  ===============================================
``load_model``, ``loads_model``        a model file (TOML) to a :class:`Model`
``run``, ``RunOptions``, ``RunResult``  the whole job: certificates, compositions, Monte Carlo
``certify_approach``                   local certificates of one approach and both compositions
``synthesize_local_barrier``           one local barrier search (SPEC 2), validated
``CertificationOptions``                 the one options type, validated once
``simulate``                           the closed-loop Monte Carlo (SPEC 7)
``find_witness``                       the lower side of the bracket (SPEC 7.1)
``Event``, ``certified_event``         the one event table
``verify_certificate``                 the independent validator of an SOS result (SPEC 5)
=====================================  ===============================================
"""

__version__ = "0.1.0"

from .errors import (  # noqa: E402
    EnvironmentFailure,
    ModelError,
    NetbarrierError,
    PolynomialError,
    SOSProgramError,
    SolverUnavailableError,
    VariableMismatchError,
)
from .math import ParametricPolynomial, Polynomial, expectation, gaussian_moments, variables  # noqa: E402

_LAZY = {
    "load_model": "interfaces.model_file", "loads_model": "interfaces.model_file", "Model": "models.model",
    "run": "orchestration.runner", "RunOptions": "orchestration.runner", "RunResult": "orchestration.runner",
    "certify_approach": "orchestration.pipeline", "synthesize_local_barrier": "certificates.barrier",
    "CertificationOptions": "options", "simulate": "analysis.simulate", "find_witness": "analysis.witness",
    "Event": "theory.events", "certified_event": "theory.events", "verify_certificate": "validate.verify",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'netbarrier' has no attribute {name!r}")


__all__ = [
    "__version__",
    "NetbarrierError",
    "PolynomialError",
    "VariableMismatchError",
    "SOSProgramError",
    "SolverUnavailableError",
    "ModelError",
    "EnvironmentFailure",
    "Polynomial",
    "ParametricPolynomial",
    "variables",
    "expectation",
    "gaussian_moments",
    *_LAZY,
]
