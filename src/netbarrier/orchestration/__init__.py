"""The run pipeline: distinct local problems, their cache and parallel execution, compositions,
and :func:`~netbarrier.orchestration.runner.run`, which returns one typed result.

May import every layer below; never :mod:`netbarrier.interfaces`.
"""
