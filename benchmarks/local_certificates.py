"""Local certificates of the ACC vehicle (issue 14).  Not a test.

One row per (approach, kind, degree 4/6/8, mode): variables, the largest Gram block solved (with
its full order when the search solved on a face of the PSD cone), solves, build / solve /
validation / exact-re-check seconds, status and delta_i.  Rows beyond ``--max-degree`` (default 6;
``--tv-max-degree``, default 4, for the time-varying kind, whose program is ``T + 1`` barriers) are
not solved: they report the memory estimate of the solve (``netbarrier.conic.memory``) and say so,
as do rows whose estimate exceeds the budget.  Timings depend on the machine's load; the
reference machine has 2 shared cores.

Last line: one JSON object with ``rows``, ``a6_assumed_status``, ``a6_assumed_total_s`` (target
<= 60 s), ``a4_strict_total_s`` (<= 2 s) and ``b4_assumed_total_s`` (<= 1 s).

A row whose program cannot be built or solved is a row with status ``error`` and the reason.

Usage: ``python benchmarks/local_certificates.py [--max-degree 6] [--tv-max-degree 4] [--only A6]``
(``--max-degree 4`` skips the degree-6 solves: about 4 minutes on the reference machine)
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

from netbarrier.certificates.barrier import barrier_program, synthesize_local_barrier
from netbarrier.errors import NetbarrierError, ProblemTooLarge
from netbarrier.interfaces.model_file import load_model
from netbarrier.orchestration.pipeline import barrier_options
from netbarrier.sos import compile_program
from netbarrier.conic.memory import estimate_solver_memory, memory_budget

ROOT = Path(__file__).resolve().parents[1]
ORDER = [("A", "barrier", 4, "assumed"), ("A", "barrier", 4, "strict"), ("B", "barrier", 4, "assumed"),
         ("B", "barrier", 4, "strict"), ("A", "barrier", 6, "assumed"), ("B", "barrier", 6, "assumed"),
         ("B", "barrier", 6, "strict"), ("A", "barrier", 6, "strict"), ("A", "time-varying", 4, "assumed"),
         ("A", "time-varying", 4, "strict"), ("B", "time-varying", 4, "assumed"), ("B", "time-varying", 4, "strict")]
ORDER += [(a, k, d, m) for d in (6, 8) for k in ("barrier", "time-varying") for a in ("A", "B")
          for m in ("assumed", "strict") if (a, k, d, m) not in ORDER]


def _estimate(sub, est, ctrl, approach, opts) -> tuple[dict, float]:
    """The program's size and the memory estimate of its solve (bytes), without solving."""
    prog = barrier_program(sub, est, ctrl, approach, opts).program
    problem = compile_program(prog).problem
    return problem.describe(), estimate_solver_memory(problem)


def _row(model, approach, kind, degree, mode, solve: bool) -> dict:
    sub, est = model.subsystem("vehicle")
    ctrl = model.controller_of("vehicle", (), approach)
    opts = barrier_options(model, mode, degree=degree, kind=kind)
    row = {"approach": approach, "kind": kind, "degree": degree, "mode": mode, "variables": None,
           "largest_block": None, "full_block": None, "solves": 0, "build_s": None, "solve_s": None,
           "verify_s": None, "exact_s": None, "total_s": None, "status": None, "delta_i": None, "reason": "",
           "memory_estimate_gb": None}
    budget, source = memory_budget()
    if not solve:
        described, need = _estimate(sub, est, ctrl, approach, opts)
        fits = budget is None or need <= budget
        row.update(variables=described["variables"], largest_block=described["largest_psd_order"],
                   full_block=described["largest_psd_order"], memory_estimate_gb=need / 2**30,
                   status="not-run" if fits else "too-large",
                   reason=(f"not solved (raise --max-degree / --tv-max-degree); estimated {need / 2**30:.3g} GB" if fits
                           else f"estimated {need / 2**30:.3g} GB, more than the budget of {budget / 2**30:.3g} GB "
                                f"({source})"))
        return row
    start = time.perf_counter()
    try:
        r = synthesize_local_barrier(sub, est, ctrl, approach, opts, diagnose=False)
    except ProblemTooLarge as exc:
        described, need = _estimate(sub, est, ctrl, approach, opts)
        row.update(variables=described["variables"], largest_block=described["largest_psd_order"],
                   full_block=described["largest_psd_order"], memory_estimate_gb=need / 2**30, status="too-large",
                   reason=str(exc), total_s=time.perf_counter() - start)
        return row
    except NetbarrierError as exc:  # a row that cannot be built is a row with its reason, not the end of the table
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}", total_s=time.perf_counter() - start)
        return row
    total = time.perf_counter() - start
    info = r.solver
    strategy = info.get("strategy", {})
    face = strategy.get("face") or {}
    problem = info.get("problem", {})
    full_block = problem.get("largest_psd_order")
    solved_block = full_block
    if face and full_block is not None:
        reduced = {name: kept for name, (kept, order) in face.items() if order == full_block}
        if reduced:
            solved_block = max(reduced.values())
    exact = r.verification.exact_seconds() if r.verification is not None else 0.0
    row.update(variables=problem.get("variables"), largest_block=solved_block, full_block=full_block,
               solves=info.get("solves", 1), build_s=r.build_s, solve_s=r.solve_s, verify_s=r.verify_s,
               exact_s=exact, total_s=total, status=r.status.value, reason=r.reason,
               memory_estimate_gb=(problem.get("memory_estimate_bytes") or 0) / 2**30 or None,
               delta_i=r.delta().value if r.verified else None)
    if r.verified and r.constants.initial_level >= r.constants.unsafe_level:
        row["status"] = "verified (gamma >= lambda)"
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-degree", type=int, default=6, help="largest degree solved (barrier kind)")
    parser.add_argument("--tv-max-degree", type=int, default=4, help="largest degree solved (time-varying kind)")
    parser.add_argument("--only", nargs="*", default=None,
                        help="rows to run, e.g. A4 A4s B4 A6 (approach, degree, 's' for strict, 't' time-varying)")
    args = parser.parse_args()
    model = load_model(ROOT / "examples" / "acc_platoon.toml")
    rows = []
    for approach, kind, degree, mode in ORDER:
        tag = f"{approach}{degree}{'s' if mode == 'strict' else ''}{'t' if kind == 'time-varying' else ''}"
        if args.only is not None and tag not in args.only:
            continue
        limit = args.max_degree if kind == "barrier" else args.tv_max_degree
        row = _row(model, approach, kind, degree, mode, solve=degree <= limit)
        rows.append(row)
        fmt = lambda v, p=3: "-" if v is None else f"{v:.{p}f}"  # noqa: E731
        block = "-" if row["largest_block"] is None else (
            f"{row['largest_block']}" + (f"/{row['full_block']}" if row["full_block"] != row["largest_block"] else ""))
        print(f"{approach} {kind:12s} deg {degree} {mode:8s} vars {row['variables'] or '-':>6} block {block:>7} "
              f"solves {row['solves']:>2} build {fmt(row['build_s'])} solve {fmt(row['solve_s'])} "
              f"validate {fmt(row['verify_s'])} exact {fmt(row['exact_s'])} total {fmt(row['total_s'])} "
              f"{row['status']:26s} delta_i {fmt(row['delta_i'], 6)}  {row['reason'][:160]}", flush=True)

    def pick(approach, degree, mode, key):
        for r in rows:
            if (r["approach"], r["kind"], r["degree"], r["mode"]) == (approach, "barrier", degree, mode):
                return r[key]
        return None

    print(json.dumps({"rows": rows, "a6_assumed_status": pick("A", 6, "assumed", "status"),
                      "a6_assumed_total_s": pick("A", 6, "assumed", "total_s"),
                      "a4_strict_total_s": pick("A", 4, "strict", "total_s"),
                      "b4_assumed_total_s": pick("B", 4, "assumed", "total_s")}))


if __name__ == "__main__":
    main()
