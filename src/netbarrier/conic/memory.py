"""Memory of an interior-point solve, estimated before it starts (so a too-large model is refused, not OOM-killed).

Clarabel factors one sparse KKT system per iteration.  The scaling block of a PSD cone of
order ``n`` is *dense* in that system: ``d x d`` with ``d = n (n + 1) / 2`` (the cone's svec
dimension), so its memory grows like ``n^4``, and the LDL factor fills in at least as much
again.  The estimate is

.. math::  \\text{bytes} \\approx c_{psd} \\sum_{\\text{PSD cones}} d^2 + c_{nnz}\\, \\mathrm{nnz}(A)
           + c_{vec} (\\text{rows} + \\text{columns}) + \\text{base}

with constants measured on this project's programs (the ACC vehicle at degrees 4 and 6: see
``PSD_BYTES``); it is meant to be within a small factor, not exact.

The budget is ``NETBARRIER_MEMORY_BUDGET`` when set (bytes, or with a suffix ``K``, ``M``,
``G``, ``T``: ``"4G"``; ``"off"`` disables the check), else ``DEFAULT_FRACTION`` (one half)
of the memory available when the solve starts (``MemAvailable`` of ``/proc/meminfo``, or the
free physical pages elsewhere; no check when neither is known).  With ``--jobs N`` up to ``N``
solves run at once, each checked against what is available when it starts.
"""

from __future__ import annotations

import os
import re

from ..errors import ModelError, ProblemTooLarge
from .problem import ConeKind, ConicProblem

ENV_BUDGET = "NETBARRIER_MEMORY_BUDGET"
DEFAULT_FRACTION = 0.5
PSD_BYTES = 64.0      # per entry of each dense d x d PSD scaling block (KKT, its factor, workspace)
NNZ_BYTES = 200.0     # per nonzero of A (KKT entries, the factor's fill, the solver's copies)
VECTOR_BYTES = 400.0  # per row and column (iterates, residuals, directions, the interior re-solves)
BASE_BYTES = 32e6     # the solver's fixed overhead

_SUFFIX = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def psd_block_memory(orders) -> float:
    """Bytes of the dense scaling blocks of PSD cones of the given ``orders`` (``PSD_BYTES d^2`` each,
    ``d = n (n + 1) / 2``), plus the solver's fixed overhead: a lower bound of a solve's memory."""
    return PSD_BYTES * sum((float(n) * (n + 1) / 2) ** 2 for n in orders) + BASE_BYTES


def estimate_solver_memory(problem: ConicProblem) -> float:
    """Bytes an interior-point solve of ``problem`` needs, roughly (see module doc)."""
    orders = [c.order for c in problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
    rows, cols = problem.A.shape
    return psd_block_memory(orders) + NNZ_BYTES * problem.A.nnz + VECTOR_BYTES * (rows + cols)


def available_memory() -> float | None:
    """Bytes of memory available now (Linux ``MemAvailable``; else free physical pages), or None."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES")) * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_budget() -> tuple[float | None, str]:
    """``(bytes or None for no check, where the budget comes from)``."""
    text = os.environ.get(ENV_BUDGET, "").strip()
    if text:
        if text.lower() in ("off", "none", "unlimited"):
            return None, f"{ENV_BUDGET}={text}"
        match = re.fullmatch(r"([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([KMGT]?)(?:i?B)?", text, re.IGNORECASE)
        value = float(match.group(1)) * _SUFFIX[match.group(2).upper()] if match else -1.0
        if not 0 < value < float("inf"):
            raise ModelError(f"{ENV_BUDGET}={text!r}: expected a positive number of bytes, optionally with a suffix "
                             f"K, M, G or T (e.g. 4G), or 'off'")
        return value, f"{ENV_BUDGET}={text}"
    available = available_memory()
    if available is None:
        return None, "the available memory is unknown"
    return DEFAULT_FRACTION * available, (f"{DEFAULT_FRACTION:g} of the {format_bytes(available)} available; set "
                                          f"{ENV_BUDGET} to change it")


def check_memory(problem: ConicProblem) -> float:
    """Raise :class:`ProblemTooLarge` when the estimate for ``problem`` exceeds the budget; returns the estimate (bytes)."""
    need = estimate_solver_memory(problem)
    budget, source = memory_budget()
    if budget is not None and need > budget:
        orders = [c.order for c in problem.cones if c.kind is ConeKind.PSD_TRIANGLE]
        raise ProblemTooLarge(
            f"the SOS program would need about {format_bytes(need)} of memory to solve ({len(orders)} Gram blocks, the "
            f"largest of order {max(orders, default=0)}; {problem.A.nnz} constraint nonzeros), more than the budget "
            f"of {format_bytes(budget)} ({source})")
    return need


def format_bytes(value: float) -> str:
    """``value`` bytes in three significant digits of the largest unit that fits (``"36 GB"``)."""
    for unit, scale in (("TB", 2**40), ("GB", 2**30), ("MB", 2**20), ("KB", 2**10)):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value:.0f} B"
