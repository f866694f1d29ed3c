"""Export the grid abstraction (SPEC 2.5) of every distinct subsystem for Storm: :func:`export_grids`.

Each distinct subsystem's grid certificate is computed (:func:`~netbarrier.certificates.grid.certify_grid`,
approach A, the model's options); the interval Markov chain of the partition it certifies is rebuilt from
the result's ``edges`` and ``sigmas`` (as :func:`~netbarrier.certificates.grid.certify.recheck_grid` does)
and written in Storm's explicit format (DRN) with interval probabilities ``[lo, hi]``, every bound the
stored float taken exactly (as a rational ``p/q``).  States: the cells ``0..M-1`` (C order of the
partition), ``FAIL`` (``M``) and ``STOP`` (``M + 1``); unsafe cells, ``FAIL`` and ``STOP`` are absorbing.
Labels: ``init`` (the cells that meet ``I0``), ``unsafe`` (the unsafe cells and ``FAIL``) and, when the
inputs are certified and some cell's input may leave ``U``, ``input_violation`` (a failure at every step
before T but not at T: ``P=? [F<=T "unsafe"]`` then ignores it, so Storm's value may be below the bound).
``grid_export.json`` records, per subsystem, the model, type, parameters, cells, entries, T, the file name
and netbarrier's validated bound: Storm's ``P=? [F<=T "unsafe"]`` with the uncertainty maximised, at most
over the ``init`` states, is that bound's unpadded value (the bound is that value plus its float padding).
With two grid coordinates or more the bound may come from the factored transitions (SPEC 2.5.1), which
the file does not hold: ``joint_bound`` is then the joint rows' own value, the one Storm's matches.
"""

from __future__ import annotations

import json
import re
from fractions import Fraction
from pathlib import Path

import numpy as np

__all__ = ["SIDECAR", "drn_text", "export_grids", "grid_export_obstacles"]

SIDECAR = "grid_export.json"
"""The name of the JSON sidecar written next to the DRN files."""


def _rational(value: float) -> str:
    a, b = float(value).as_integer_ratio()
    return str(a) if b == 1 else f"{a}/{b}"


def drn_text(chain, horizon: int, check_inputs: bool = False) -> str:
    """The DRN (Storm's explicit format, ``@type: DTMC`` with interval entries) of the grid abstraction
    ``chain`` (:class:`~netbarrier.certificates.grid.abstraction.Abstraction`); ``horizon`` goes in a comment,
    ``check_inputs`` adds the ``input_violation`` label."""
    cells = chain.partition.cells
    states = cells + 2
    rows = chain.rows
    row_of = np.full(states, -1, np.int64)
    row_of[np.asarray(chain.row_states, np.int64)] = np.arange(len(chain.row_states))
    initial = np.zeros(states, bool)
    initial[:cells] = chain.initial
    unsafe = np.zeros(states, bool)
    unsafe[:cells] = chain.unsafe
    unsafe[chain.fail] = True
    violation = np.zeros(states, bool)
    if check_inputs:
        violation[:cells] = chain.input_violation
    lines = [f"// netbarrier grid abstraction: {cells} cells, FAIL = {chain.fail}, STOP = {chain.stop}, T = {horizon}",
             "@type: DTMC", "@parameters", "", "@reward_models", "", "@nr_states", str(states),
             "@nr_choices", str(states), "@model"]
    for s in range(states):
        labels = (" init" if initial[s] else "") + (" unsafe" if unsafe[s] else "") + \
                 (" input_violation" if violation[s] else "")
        lines.append(f"state {s}{labels}")
        lines.append("\taction 0")
        r = row_of[s]
        if r < 0:
            lines.append(f"\t\t{s} : [1, 1]")
            continue
        for k in range(int(rows.indptr[r]), int(rows.indptr[r + 1])):
            lo, width = float(rows.lower[k]), float(rows.width[k])
            if width == 0.0:
                if lo > 0:
                    lines.append(f"\t\t{int(rows.indices[k])} : [{_rational(lo)}, {_rational(lo)}]")
                continue
            hi = Fraction(lo) + Fraction(width)  # exact: the chain's upper bound is lower + width
            hi_text = str(hi.numerator) if hi.denominator == 1 else f"{hi.numerator}/{hi.denominator}"
            lines.append(f"\t\t{int(rows.indices[k])} : [{_rational(lo)}, {hi_text}]")
    return "\n".join(lines) + "\n"


def _subsystems(model):
    """``(type, parameters, sub, est, ctrl)`` of every distinct subsystem of ``model``."""
    out = []
    for type_name, params, _ in model.distinct_subsystems():
        sub, est = model.subsystem(type_name, params)
        out.append((type_name, params, sub, est, model.controller_of(type_name, params, "A")))
    return out


def grid_export_obstacles(model) -> list[str]:
    """One line per distinct subsystem of ``model`` the grid does not apply to (what ``check`` says), naming
    its type; empty when every one can be exported."""
    from ..certificates.grid.certify import grid_obstacle

    out = []
    for type_name, params, sub, est, ctrl in _subsystems(model):
        why = grid_obstacle(sub, est, ctrl)
        tag = repr(type_name) + (f" {dict(params)}" if params else "")
        if why is not None:
            out.append(f"type {tag}: the grid does not apply ({why})")
        elif sub.target_set is not None:
            out.append(f"type {tag}: a reach-avoid target is not exported (the file holds the safety chain, labels "
                       f"init and unsafe; SPEC 2.7)")
    return out


def _file_name(type_name: str, index: int, count: int) -> str:
    safe = re.sub(r"[^A-Za-z0-9_.-]", "_", type_name) or "type"
    return f"{safe}.drn" if count == 1 else f"{safe}_{index}.drn"


def export_grids(model, out) -> dict:
    """Certify the grid of every distinct subsystem of ``model`` and write its abstraction (the partition the
    certificate chose) as DRN under the directory ``out``, with :data:`SIDECAR`; returns the sidecar's
    dictionary.  Raises :class:`~netbarrier.errors.ModelError` when the grid does not apply to some subsystem
    (nothing is written)."""
    from ..certificates.grid import Partition, abstraction, certify_grid, grid_model
    from dataclasses import replace

    from ..certificates.grid.certify import grid_bound
    from ..enums import CertificateKind, DomainMode
    from ..errors import ModelError

    obstacles = grid_export_obstacles(model)
    if obstacles:
        raise ModelError("; ".join(obstacles))
    options = model.certificate.for_search(kind=CertificateKind.GRID)
    strict = options.domain == DomainMode.STRICT
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    subsystems = _subsystems(model)
    counts: dict = {}
    for type_name, *_ in subsystems:
        counts[type_name] = counts.get(type_name, 0) + 1
    seen: dict = {}
    entries = []
    for type_name, params, sub, est, ctrl in subsystems:
        result = certify_grid(sub, est, ctrl, model.certificate, options.grid_max_cells, options.grid_time_budget_s)
        index = seen[type_name] = seen.get(type_name, -1) + 1
        record = {"type": type_name, "parameters": {k: v for k, v in params}, "status": result.status.value,
                  "reason": result.reason, "horizon": options.horizon, "domain": str(options.domain),
                  "bound": result.bound, "file": None, "cells": 0, "entries": 0}
        if result.edges:
            gm = grid_model(sub, est, ctrl)
            try:
                chain = abstraction(gm, Partition(tuple(np.asarray(e, float) for e in result.edges)), strict,
                                    options.input_bounds, float(result.sigmas), joint=True)  # DRN: the joint rows
            except MemoryError as exc:  # a factored-only certificate (SPEC 2.5.1) beyond the joint rows' limit
                record["reason"] = (f"{result.reason}; not written: the certificate's partition keeps only the "
                                    f"marginals, and its joint rows, which the file needs, are too many ({exc})")
                entries.append(record)
                continue
            rebuilt = grid_bound(chain, options.horizon, options.input_bounds)[0]
            # Storm sees the joint rows alone: its value is the joint iteration's (the bound may be the smaller
            # factored one, SPEC 2.5.1)
            joint_bound = rebuilt if chain.marginals is None else \
                grid_bound(replace(chain, marginals=None), options.horizon, options.input_bounds)[0]
            name = _file_name(type_name, index, counts[type_name])
            (out / name).write_text(drn_text(chain, options.horizon, options.input_bounds))
            record.update(file=name, cells=int(chain.partition.cells), entries=int(chain.rows.entries),
                          states=int(chain.partition.cells) + 2, fail_state=int(chain.fail),
                          stop_state=int(chain.stop), coordinates=list(gm.coordinates),
                          rebuilt_bound=rebuilt, joint_bound=joint_bound,
                          input_violation_label=bool(options.input_bounds and chain.input_violation.any()))
        entries.append(record)
    sidecar = {"model": model.name, "horizon": options.horizon,
               "property": f'Pmax=? [F<={options.horizon} "unsafe"] (maximise over the intervals; the bound is '
                           f'the largest value over the "init" states)',
               "format": "DRN (Storm explicit), interval transition probabilities [lo, hi] as exact rationals",
               "subsystems": entries}
    (out / SIDECAR).write_text(json.dumps(sidecar, indent=2) + "\n")
    return sidecar
