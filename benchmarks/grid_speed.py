"""Speed of the grid kind (issue 20 targets: a 2-D subsystem with 10^4 cells <= 10 s; a 4-D one with
10^6 cells <= 5 min within the memory budget).  Not a test.

Fully observed linear cells ``x+ = 0.9 x + sigma n`` per coordinate (a rotation couples the first two)
on ``[-1, 1]^d``, unsafe where ``x_0 >= 0.9``, ``I0 = [-0.3, 0.3]^d``, T = 10, strict mode.  Two rows
per dimension: one even partition of the target size (then the value iteration and the independent
check), and the grid kind itself (``certify_grid``, refining up to that many cells).  Each row: cells,
stored entries (and their bytes), seconds, the bound, peak resident memory, and the per-entry costs
``ns_per_entry_step`` (value iteration: seconds / (stored entries x T)) and ``build_ns_per_entry``
(abstraction: seconds / stored entries); a ``certify_grid`` row sums them over its partitions.  An
even-partition row also gives the joint and the factored value iterations alone (SPEC 2.5.1):
``bound_joint``, ``bound_factored`` (``bound`` is their per-step minimum, what the kind certifies),
their seconds, ``marginal_entries`` and ``marginals_mb`` (what the factored transitions store) and
``factored_ns_per_value_step`` (seconds / (window-product values read x T)).

With ``--storm`` (stormpy installed), each even-partition row also gives Storm's time and value on the
same chain: the chain written as a DRN interval DTMC in floats (``Interval``, not the tests' exact
rationals: a timing peer), parsed (``storm_parse_s``, not compared), then ``P=? [F<=T "unsafe"]`` with
the uncertainty maximised (``storm_check_s``), its largest value over the initial cells
(``storm_bound``), and ``iterate_over_storm`` = our value iteration's seconds over Storm's check.

Usage: ``python benchmarks/grid_speed.py [--skip-4d] [--storm]``; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import resource
import time

from netbarrier.certificates.grid import abstraction, grid_model, uniform_partition, validate_grid
from netbarrier.certificates.grid.certify import grid_bound
from netbarrier.interfaces.model_file import loads_model

TEMPLATE = """
[model]
name = "grid_speed"
horizon = 10
[types.cell]
states = [{states}]
inputs = []
process_noise = [{noises}]
dynamics = [{dynamics}]
internal_output = ["x0"]
[types.cell.sets]
state = {{ lower = [{lo}], upper = [{hi}] }}
input = {{ lower = [], upper = [] }}
initial = {{ lower = [{ilo}], upper = [{ihi}] }}
unsafe = [{{ lower = [{ulo}], upper = [{hi}] }}]
[types.cell.noise]
process = {{ kind = "gaussian", std = [{stds}] }}
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
kinds = ["grid"]
"""


def model_text(d: int, sigma: float) -> str:
    xs = [f"x{k}" for k in range(d)]
    dynamics = ["0.85*x0 - 0.2*x1 + n0", "0.2*x0 + 0.85*x1 + n1"][:d] + [f"0.9*x{k} + n{k}" for k in range(2, d)]
    return TEMPLATE.format(states=", ".join(f'"{x}"' for x in xs), noises=", ".join(f'"n{k}"' for k in range(d)),
                           dynamics=", ".join(f'"{f}"' for f in dynamics), lo=", ".join(["-1.0"] * d),
                           hi=", ".join(["1.0"] * d), ilo=", ".join(["-0.3"] * d), ihi=", ".join(["0.3"] * d),
                           ulo=", ".join(["0.9"] + ["-1.0"] * (d - 1)), stds=", ".join([str(sigma)] * d))


def _drn_floats(chain, path: str):
    """The chain as a DRN interval DTMC with float bounds (``repr`` digits), written fast (numpy text)."""
    import numpy as np

    rows, cells = chain.rows, chain.partition.cells
    states = cells + 2
    row_of = np.full(states, -1, np.int64)
    row_of[chain.row_states] = np.arange(chain.row_states.size)
    unsafe = np.zeros(states, bool)
    unsafe[:cells] = chain.unsafe
    unsafe[chain.fail] = True
    initial = np.zeros(states, bool)
    initial[:cells] = chain.initial
    upper = rows.lower + rows.width
    with open(path, "w") as f:
        f.write("@type: DTMC\n@parameters\n\n@reward_models\n\n@nr_states\n%d\n@nr_choices\n%d\n@model\n" % (states, states))
        for s in range(states):
            f.write(f"state {s}{' init' if initial[s] else ''}{' unsafe' if unsafe[s] else ''}\n\taction 0\n")
            r = row_of[s]
            if r < 0:
                f.write(f"\t\t{s} : [1, 1]\n")
                continue
            a, b = rows.indptr[r], rows.indptr[r + 1]
            f.write("".join(f"\t\t{j} : [{lo!r}, {hi!r}]\n" for j, lo, hi in
                            zip(rows.indices[a:b].tolist(), rows.lower[a:b].tolist(), upper[a:b].tolist())))


def storm_row(chain, horizon: int) -> dict:
    """Storm's parse and check times and its bound on ``chain`` (see the module docstring)."""
    import os
    import tempfile

    import numpy as np
    import stormpy

    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "chain.drn")
        _drn_floats(chain, path)
        t0 = time.perf_counter()
        model = stormpy.build_model_from_drn[stormpy.Interval](path)
        t1 = time.perf_counter()
    prop = stormpy.parse_properties(f'P=? [F<={horizon} "unsafe"]')[0]
    t2 = time.perf_counter()
    result = stormpy.model_checking(model, prop, uncertainty_resolution_mode=stormpy.UncertaintyResolutionMode.MAXIMIZE)
    t3 = time.perf_counter()
    starts = np.flatnonzero(chain.initial)
    return {"storm_parse_s": t1 - t0, "storm_check_s": t3 - t2,
            "storm_bound": max(result.get_value(int(s)) for s in starts) if starts.size else 1.0}


def _split_bounds(chain, horizon: int) -> dict:
    """The joint and the factored value iterations alone (``grid_bound`` takes their minimum per step): their
    bounds, seconds, and costs per stored entry (joint) or per window-product value read (factored)."""
    from netbarrier.certificates.grid.value import robust_value_iteration

    cells, fixed = chain.partition.cells, chain.terminal_values()
    out = {}
    t0 = t1 = time.perf_counter()
    if chain.rows is not None:
        joint = robust_value_iteration(chain.rows, chain.row_states, fixed, horizon)
        t1 = time.perf_counter()
        out = {"bound_joint": float(joint[:cells][chain.initial].max()), "iterate_joint_s": t1 - t0,
               "ns_per_entry_step": (t1 - t0) / (chain.rows.entries * horizon) * 1e9}
    m = chain.marginals
    if m is not None:
        factored = robust_value_iteration(None, chain.row_states, fixed, horizon, marginals=m)
        t2 = time.perf_counter()
        out.update(bound_factored=float(factored[:cells][chain.initial].max()), iterate_factored_s=t2 - t1,
                   marginal_entries=m.entries, marginals_mb=m.nbytes / 2**20,
                   factored_ns_per_value_step=(t2 - t1) / (m.product_entries * horizon) * 1e9)
    return out


def row(d: int, slabs: int, sigma: float, window: float = 8.5, storm: bool = False, joint: bool | None = None) -> dict:
    model = loads_model(model_text(d, sigma), "grid_speed.toml")
    sub, est = model.subsystem("cell")
    gm = grid_model(sub, est, model.controller_of("cell", (), "A"))
    partition = uniform_partition(gm, [slabs] * d)
    t0 = time.perf_counter()
    chain = abstraction(gm, partition, True, window_sigmas=window, joint=joint)
    t1 = time.perf_counter()
    bound, v0, v1 = grid_bound(chain, model.horizon, False)
    t2 = time.perf_counter()
    report = validate_grid(gm, chain, bound, v0, v1, model.certificate.for_search(kind="grid"))
    t3 = time.perf_counter()
    entries = chain.entries
    out = {"dimension": d, "sigma": sigma, "window_sigmas": window, "transitions": "joint and factored" if
           chain.rows is not None and chain.marginals is not None else "joint" if chain.rows is not None else
           "factored", "cells": partition.cells, "entries": entries,
           "stored_entries": entries, "build_ns_per_entry": (t1 - t0) / entries * 1e9,
           "matrix_mb": (chain.rows.entries * 24 if chain.rows is not None else 0) / 2**20, "build_s": t1 - t0, "iterate_s": t2 - t1, "validate_s": t3 - t2,
           "total_s": t3 - t0, "bound": bound, "validated": report["passed"]}
    out.update(_split_bounds(chain, model.horizon))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    if storm:
        out.update(storm_row(chain, model.horizon))
        out["iterate_over_storm"] = out["iterate_s"] / out["storm_check_s"]
        print(f"  Storm: parse {out['storm_parse_s']:.1f} s, check {out['storm_check_s']:.2f} s, bound "
              f"{out['storm_bound']:.4g}; ours / Storm's check {out['iterate_over_storm']:.2f}", flush=True)
    print(f"d = {d}: {partition.cells} cells, {entries} entries ({out['matrix_mb']:.0f} MB), build {out['build_s']:.1f} s, "
          f"iterate {out['iterate_s']:.1f} s, validate {out['validate_s']:.1f} s, bound {bound:.4g} (joint "
          f"{out.get('bound_joint', float('nan')):.4g}, factored {out.get('bound_factored', float('nan')):.4g}, marginals "
          f"{out.get('marginals_mb', 0.0):.1f} MB), peak {out['peak_rss_mb']:.0f} MB, "
          f"{out.get('ns_per_entry_step', float('nan')):.1f} ns per entry and step", flush=True)
    return out


def kind_row(d: int, max_cells: int, sigma: float) -> dict:
    from netbarrier.certificates.grid import certify_grid

    model = loads_model(model_text(d, sigma), "grid_speed.toml")
    sub, est = model.subsystem("cell")
    t0 = time.perf_counter()
    r = certify_grid(sub, est, model.controller_of("cell", (), "A"), model.certificate, max_cells, 600.0)
    built = sum(h["entries"] for h in r.history)  # every partition's entries, each built and iterated once
    out = {"dimension": d, "sigma": sigma, "kind": "certify_grid", "max_cells": max_cells, "cells": r.cells,
           "entries": r.entries, "stored_entries": r.entries,
           "ns_per_entry_step": r.solve_s / (built * model.horizon) * 1e9 if built else None,
           "build_ns_per_entry": r.build_s / built * 1e9 if built else None, "total_s": time.perf_counter() - t0, "bound": r.bound, "status": r.status.value,
           "partitions": len(r.history),
           "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    print(f"d = {d} certify_grid (<= {max_cells} cells): {r.status.value} {r.bound} on {r.cells} cells, "
          f"{r.entries} entries, {out['total_s']:.1f} s, peak {out['peak_rss_mb']:.0f} MB", flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-4d", action="store_true")
    parser.add_argument("--storm", action="store_true", help="Storm's time and value on the even partitions' chains")
    args = parser.parse_args()
    rows = [row(2, 100, 0.05, storm=args.storm), kind_row(2, 10_000, 0.05)]
    if not args.skip_4d:
        rows += [row(4, 32, 0.001, window=5.0, storm=args.storm), row(4, 32, 0.001, window=5.0, joint=False),
                 kind_row(4, 1_000_000, 0.001)]
    print(json.dumps({"rows": rows, "target_2d_s": 10, "target_4d_s": 300}))


if __name__ == "__main__":
    main()
