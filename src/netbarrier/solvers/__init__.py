"""Solver backends, each in its own lazily imported adapter module.

=========  ==============================  =====================================
name       module                          availability
=========  ==============================  =====================================
clarabel   ``clarabel_backend``            always (runtime dependency)
scs        ``scs_backend``                 ``pip install netbarrier[scs]``
sdpa       ``sdpa_backend``                ``pip install netbarrier[sdpa]``
mosek      ``mosek_backend``               ``pip install netbarrier[mosek]`` and a licence
=========  ==============================  =====================================

Any object with a ``solve(problem, settings) -> SolverOutput`` method (such as
:class:`~netbarrier.solvers.fake.FakeSolver`) can be passed instead of a name.
"""

from __future__ import annotations

from importlib import import_module

from ..errors import SolverUnavailableError
from ..conic.contract import SolverOutput, SolverSettings, SolverStatus

BACKENDS = {
    "clarabel": "clarabel_backend",
    "scs": "scs_backend",
    "sdpa": "sdpa_backend",
    "mosek": "mosek_backend",
}
DEFAULT_SOLVER = "clarabel"


def get_backend(name: str):
    """The adapter module for ``name`` (raises SolverUnavailableError if missing)."""
    if name not in BACKENDS:
        raise SolverUnavailableError(f"unknown solver {name!r}; expected one of {sorted(BACKENDS)}")
    module = import_module(f"{__name__}.{BACKENDS[name]}")
    if not module.is_available():
        raise SolverUnavailableError(f"solver {name!r} is not available: {module.unavailable_reason()}")
    return module


def available_solvers() -> list[str]:
    """The names of the backends usable here, in :data:`BACKENDS` order (clarabel always)."""
    out = []
    for name in BACKENDS:
        try:
            get_backend(name)
        except SolverUnavailableError:
            continue
        out.append(name)
    return out


def resolve(solver):
    """A backend object from ``solver``: a name, a backend object (anything with ``solve``), or None (the default)."""
    if solver is None:
        solver = DEFAULT_SOLVER
    if isinstance(solver, str):
        return get_backend(solver)
    if not hasattr(solver, "solve"):
        raise SolverUnavailableError(f"a solver must be a name or have a solve() method, got {type(solver).__name__}")
    return solver


__all__ = ["SolverStatus", "SolverSettings", "SolverOutput", "available_solvers", "get_backend", "resolve",
           "DEFAULT_SOLVER", "BACKENDS"]
