"""Side by side: one call per approach, the first in this process and the others each in a spawned worker.

A run certifies, simulates and witnesses each approach independently of the others.  When the
local pool of distinct problems would idle (fewer distinct subsystems than ``--jobs``), the
approaches themselves are what runs in parallel: :class:`Lanes` keeps one spawned worker per extra
approach for the whole run (its imports are paid once), and each phase maps its per-approach call
over the lanes.  Results come back in the order of the calls; an exception raised in a worker is
raised here, as if the call had run in this process, and a call whose worker died (or could not
start) runs again here (the lanes then narrow to this process).
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Call", "Lanes"]


@dataclass(frozen=True)
class Call:
    """One call of a phase: ``function(*args, **kwargs)``, plus ``local`` keyword arguments given only when
    it runs in this process (a progress callback, which cannot travel to a worker)."""

    function: object
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    local: dict = field(default_factory=dict)


class Lanes:
    """``width`` lanes: this process and ``width - 1`` spawned workers (``width`` 1: everything here).

    Parameters
    ----------
    width : int
        How many calls of a phase run at once (at least 1).
    """

    def __init__(self, width: int):
        from .jobs import spawn_pool

        self.width = max(1, int(width))
        self.pool = spawn_pool(self.width - 1) if self.width > 1 else None

    def map(self, calls) -> list:
        """The value of every :class:`Call` of ``calls``, in order: each ``width``-th call (from the first)
        runs in this process with its ``local`` arguments, the others in the workers, side by side (this
        process runs its calls first, then collects the workers')."""
        calls = list(calls)
        futures = {}
        for k, c in enumerate(calls):
            if not self.is_local(k):
                try:
                    futures[k] = self.pool.submit(c.function, *c.args, **c.kwargs)
                except (OSError, RuntimeError):  # BrokenProcessPool included: the workers cannot start here
                    self.close()
                    futures.clear()
                    break
        out = [c.function(*c.args, **{**c.kwargs, **c.local}) if k not in futures else None
               for k, c in enumerate(calls)]
        for k, future in futures.items():
            out[k] = self._collect(future, calls[k])
        return out

    def _collect(self, future, call):
        """The worker's value; when the worker died (killed, out of memory), the call once more, here."""
        from concurrent.futures.process import BrokenProcessPool

        try:
            return future.result()
        except BrokenProcessPool:
            self.close()
            return call.function(*call.args, **{**call.kwargs, **call.local})

    def is_local(self, index: int) -> bool:
        """Whether the call at position ``index`` of a :meth:`map` runs in this process."""
        return self.pool is None or index % self.width == 0

    @property
    def side_by_side(self) -> bool:
        """Whether calls run in workers too (False once a worker died: everything runs here)."""
        return self.pool is not None

    def close(self):
        """Stop the workers (waiting for none: every phase has collected its results)."""
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)
            self.pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
