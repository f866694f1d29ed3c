"""Helper of tests/test_jobs_robustness.py (not a test module): a local solve whose worker dies.

It is importable by the spawn workers of the process pool (pytest puts ``tests/`` on
``sys.path``, and spawned children inherit the parent's ``sys.path``), so a test can
monkeypatch ``netbarrier.orchestration.jobs.solve_local_problem`` with :func:`crashing_solve`.
"""

import os

from netbarrier.orchestration.jobs import solve_local_problem as real_solve

CRASHING_INSTANCE = "car2"


def crashing_solve(problem):
    """Kill the worker process (no exception, no cleanup) for the problem of ``CRASHING_INSTANCE``."""
    if CRASHING_INSTANCE in problem.instances:
        os._exit(17)
    return real_solve(problem)
