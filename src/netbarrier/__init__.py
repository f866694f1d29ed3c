"""netbarrier: compositional safety controllers with formal probability guarantees
for networks of partially-observed stochastic control systems.

The library API (imported lazily, so ``import netbarrier`` stays cheap)::

    import netbarrier as nb
    model = nb.load_model("examples/acc_platoon.toml")
    result = nb.run(model, nb.RunOptions(runs=200))
    result.guarantees                     # every bound (RunGuarantee), its theorem and its event
    result.to_json()                      # summary.json; nb.RunResult.from_json reads it back

    from netbarrier.interfaces.outputs import write_outputs
    write_outputs(result, "out")          # figures, report.md, report.html, summary.json

=====================================  ===============================================
name                                   what it is
=====================================  ===============================================
``load_model``, ``loads_model``        a model file (TOML) to a :class:`Model`
``run``, ``RunOptions``                the whole job: certificates, compositions, Monte Carlo
``RunResult``                          what a run found (typed records; ``to_json``/``from_json``)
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
    "run": "orchestration.runner", "RunOptions": "orchestration.runner", "RunResult": "orchestration.result",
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
