"""netbarrier: compositional safety controllers with formal probability guarantees
for networks of partially-observed stochastic control systems."""

__version__ = "0.1.0"

from .errors import (  # noqa: E402
    ModelError,
    NetbarrierError,
    PolynomialError,
    SOSProgramError,
    SolverUnavailableError,
    VariableMismatchError,
)
from .poly import ParametricPolynomial, Polynomial, expectation, gaussian_moments, variables  # noqa: E402

__all__ = [
    "__version__",
    "NetbarrierError",
    "PolynomialError",
    "VariableMismatchError",
    "SOSProgramError",
    "SolverUnavailableError",
    "ModelError",
    "Polynomial",
    "ParametricPolynomial",
    "variables",
    "expectation",
    "gaussian_moments",
]
