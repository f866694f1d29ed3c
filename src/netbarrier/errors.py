"""Exceptions raised by netbarrier.

Every exception the package raises on purpose derives from :class:`NetbarrierError`
and from the built-in it refines (``ValueError`` for bad input, ``TypeError`` for a
wrong kind of object, ``RuntimeError`` for an environment problem), so callers can
catch either.  A failed certificate search is *not* an exception: it is a result
whose status says so.

The command line maps them to exit codes: :class:`EnvironmentFailure` to 4 (the
machine, not the input), every other :class:`NetbarrierError` to 2 (bad input,
including :class:`ProblemTooLarge`).
"""

from __future__ import annotations


class NetbarrierError(Exception):
    """Base class of every exception raised deliberately by netbarrier."""


class PolynomialError(NetbarrierError, ValueError):
    """A polynomial was built or combined from invalid data."""


class VariableMismatchError(PolynomialError):
    """Two polynomials over different variable tuples were combined."""


class PolynomialTypeError(NetbarrierError, TypeError):
    """An operand is not something a polynomial can be combined with."""


class SOSProgramError(NetbarrierError, ValueError):
    """An SOS program was given an invalid constraint, basis, set or objective."""


class SolverUnavailableError(NetbarrierError, RuntimeError):
    """The requested solver backend is not installed or not licensed."""


class ModelError(NetbarrierError, ValueError):
    """A model (subsystem, network, model file) is invalid."""


class ProblemTooLarge(ModelError):
    """A local problem would need more memory than this machine's budget allows.

    An input/resource problem, not an internal error: the message names the size, the
    budget, and the model options that shrink the problem.
    """


class CannotSample(ModelError):
    """A noise model cannot be drawn from (a moment table without samples): the Monte Carlo and the
    witness search of that model are skipped with this reason; its certificates, which need only
    the moments, stand."""


class EnvironmentFailure(NetbarrierError, RuntimeError):
    """The environment failed, not the input: the cache directory is not writable, Dask is
    missing or its scheduler unreachable, worker processes cannot start."""
