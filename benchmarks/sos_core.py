"""Core SOS benchmark (issue: core).  Not a test.

(a) random SOS problems ``max gamma s.t. m(x)^T Q m(x) - gamma`` SOS for
    (n, 2d) in {(2,4), (4,4), (6,4), (8,4), (4,6), (6,6)};
(b) the ACC augmented-system barrier program of SPEC section 8 (``acc_sos.py``).

Each case runs through netbarrier (one SDP, Clarabel; ``interior=False`` so the
work matches the peer's single solve) and through the ``sumofsquares`` package
(sympy + picos).  picos cannot call Clarabel, so the peer uses CVXOPT (the only
SDP solver picos finds here).  SDPA and SCS solve times on the same conic
problem are printed beside Clarabel's.  A peer that fails on a case (raises, dies, returns no
objective) is a row with ``peer_status`` "failed" and its reason, not the end of the run.
Last line: one JSON object.

Usage: ``python benchmarks/sos_core.py [--smallest] [--no-peer]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

CASES = [(2, 4), (4, 4), (6, 4), (8, 4), (4, 6), (6, 6)]
TARGET_CASES = {(6, 4), (8, 4), (6, 6)}


def random_gram(n, d, seed):
    from netbarrier.math import monomials_up_to

    rng = np.random.default_rng(seed)
    basis = monomials_up_to(n, d)
    g = rng.normal(size=(basis.shape[0], basis.shape[0]))
    return basis, g @ g.T / basis.shape[0] + 0.1 * np.eye(basis.shape[0])


def netbarrier_random(n, d, seed):
    from netbarrier.sos import SOSProgram, solve_program
    from netbarrier.sos.result import gram_to_polynomial

    start = time.perf_counter()
    names = tuple(f"x{i}" for i in range(n))
    basis, q = random_gram(n, d, seed)
    p = gram_to_polynomial(q, basis, names)
    prog = SOSProgram(names)
    gamma = prog.new_scalar("gamma")
    prog.add_sos(p - gamma, "random")
    prog.maximize(gamma)
    result = solve_program(prog, interior=False, build_started=start)
    return result.build_time, result.solve_time, result.value(gamma), result


def peer_random(n, d, seed):
    import sympy as sym
    from SumOfSquares import SOSProblem

    start = time.perf_counter()
    basis, q = random_gram(n, d, seed)
    xs = sym.symbols(f"x0:{n}")
    mono = [sym.Mul(*[x**int(e) for x, e in zip(xs, row)]) for row in basis]
    p = sym.expand(sum(q[i, j] * mono[i] * mono[j] for i in range(len(mono)) for j in range(len(mono))))
    prob = SOSProblem()
    gamma = sym.Symbol("gamma")
    prob.add_sos_constraint(p - gamma, list(xs), sparse=True)
    prob.set_objective("max", prob.sym_to_var(gamma))
    return timed_peer_solve(prob, start)


def timed_peer_solve(prob, start):
    build = time.perf_counter() - start
    t = time.perf_counter()
    prob.solve(solver="cvxopt")
    solve = time.perf_counter() - t
    return build, solve, float(prob.value)


def _peer_worker(queue, name, args):
    try:
        if name == "acc":
            import acc_sos

            start = time.perf_counter()
            queue.put(timed_peer_solve(acc_sos.build_peer(), start))
        else:
            queue.put(peer_random(*args))
    except Exception as exc:  # noqa: BLE001 - the failure is reported in the row (as text: it may not pickle)
        queue.put({"error": f"{type(exc).__name__}: {exc}"})


def run_peer(name, args, timeout):
    """Run a peer case in a child process: ``{"status": "solved", "build_s", "solve_s", "objective"}``,
    ``{"status": "timeout"}`` past ``timeout`` seconds, or ``{"status": "failed", "reason"}`` when the
    peer raised, died or returned no objective (a row with its status, never the end of the benchmark)."""
    import multiprocessing as mp
    import queue as queues

    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_peer_worker, args=(queue, name, args))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        proc.join()
        return {"status": "timeout"}
    try:
        out = queue.get(timeout=10)
    except queues.Empty:
        return {"status": "failed", "reason": f"the peer process exited with code {proc.exitcode} and no answer"}
    return peer_outcome(out)


def peer_outcome(out) -> dict:
    """The outcome of one peer solve from what its worker sent: ``{"error": text}``, an exception or
    ``(build, solve, objective)``."""
    if isinstance(out, dict) and "error" in out:
        return {"status": "failed", "reason": str(out["error"])[:300]}
    if isinstance(out, BaseException):
        return {"status": "failed", "reason": f"{type(out).__name__}: {out}"[:300]}
    build, solve, objective = out
    if objective is None or not np.isfinite(objective):
        return {"status": "failed", "reason": f"the peer returned no finite objective ({objective!r})"}
    return {"status": "solved", "build_s": build, "solve_s": solve, "objective": objective}


def apply_peer(row, outcome, timeout):
    """Record a :func:`run_peer` outcome in ``row``: ``peer_status`` always, the times and objective when
    solved, ``peer_timeout_s`` on a timeout, ``peer_reason`` on a failure."""
    row.update(peer_status=outcome["status"], peer_total_s=None, peer_build_s=None, peer_objective=None,
               peer_timeout_s=None, peer_reason=outcome.get("reason"))
    if outcome["status"] == "timeout":
        row["peer_timeout_s"] = timeout
    elif outcome["status"] == "solved":
        row.update(peer_total_s=outcome["build_s"] + outcome["solve_s"], peer_build_s=outcome["build_s"],
                   peer_objective=outcome["objective"])


def acc_speedup(rows):
    """``(peer seconds / netbarrier seconds on the ACC case, whether it is a lower bound)``; None when the
    peer was not run or failed there (no ratio can be stated)."""
    acc = [r for r in rows if r["name"].startswith("acc")]
    if not acc or acc[0].get("peer_status") not in ("solved", "timeout"):
        return None, False
    ours = acc[0]["build_s"] + acc[0]["solve_s"]
    if ours <= 0:
        return None, False
    timed_out = acc[0]["peer_status"] == "timeout"
    peer = acc[0]["peer_timeout_s"] if timed_out else acc[0]["peer_total_s"]
    return peer / ours, timed_out  # a lower bound when the peer timed out


def other_backends(result):
    """Solve the same conic problem with SCS and SDPA; (name -> (status, seconds))."""
    from netbarrier.solvers import SolverSettings, get_backend

    out = {}
    for name in ("scs", "sdpa"):
        try:
            backend = get_backend(name)
        except Exception as exc:  # noqa: BLE001 - reported, not hidden
            out[name] = {"status": f"unavailable: {exc}", "solve_s": None}
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = backend.solve(result.compiled.problem, SolverSettings())
        out[name] = {"status": sol.status.value, "solve_s": round(sol.solve_time, 4),
                     "objective": None if sol.x is None else result.compiled.objective(sol.x)}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--smallest", action="store_true", help="only the (2,4) case and no ACC")
    parser.add_argument("--no-peer", action="store_true", help="skip the sumofsquares peer")
    parser.add_argument("--cases", default=None, help="comma-separated n:2d list (default: all six)")
    parser.add_argument("--no-acc", action="store_true", help="skip the ACC case")
    parser.add_argument("--peer-timeout", type=float, default=600.0,
                        help="seconds before a peer case is stopped and reported as a lower bound (default 600)")
    args = parser.parse_args()
    netbarrier_random(2, 1, seed=0)  # warm-up: the first solve of a process pays for loading BLAS
    cases = CASES[:1] if args.smallest else CASES
    if args.cases is not None:
        cases = [tuple(int(v) for v in item.split(":")) for item in args.cases.split(",") if item]
    rows = []
    for n, two_d in cases:
        build, solve, obj, result = netbarrier_random(n, two_d // 2, seed=n * 100 + two_d)
        row = {"name": f"random_n{n}_2d{two_d}", "build_s": build, "solve_s": solve, "objective": obj}
        if not args.no_peer:
            apply_peer(row, run_peer("random", (n, two_d // 2, n * 100 + two_d), args.peer_timeout), args.peer_timeout)
        row["backends"] = other_backends(result)
        row["target"] = (n, two_d) in TARGET_CASES
        rows.append(row)
        print_row(row)
    if not (args.smallest or args.no_acc):
        import acc_sos

        result, gamma, psi = acc_sos.timed_netbarrier(interior=False)
        row = {"name": "acc_approach_A_degree4", "build_s": result.build_time, "solve_s": result.solve_time,
               "objective": result.objective, "target": True}
        if not args.no_peer:
            apply_peer(row, run_peer("acc", (), args.peer_timeout), args.peer_timeout)
        row["backends"] = other_backends(result)
        rows.append(row)
        print_row(row)
    speedup, lower_bound = acc_speedup(rows)
    ratios = [r["build_s"] / r["solve_s"] for r in rows if r["target"] and r["solve_s"] > 0]
    summary = {"cases": [{k: r.get(k) for k in ("name", "build_s", "solve_s", "objective", "peer_status",
                                                 "peer_total_s", "peer_timeout_s", "peer_objective", "peer_reason",
                                                 "backends")} for r in rows],
               "acc_speedup_vs_peer": speedup, "acc_speedup_is_lower_bound": lower_bound,
               "max_build_over_solve": max(ratios, default=None),
               "peer_solver": None if args.no_peer else "cvxopt (picos offers no Clarabel interface)"}
    print(json.dumps(summary))


def row_line(row) -> str:
    """One printed line of a row: netbarrier's times and objective, the peer's (solved, timed out or
    failed, with its reason) and the other backends'."""
    total = row["build_s"] + row["solve_s"]
    line = (f"{row['name']:<26} build {row['build_s']:8.4f}s  solve {row['solve_s']:8.4f}s  total {total:8.4f}s  "
            f"obj {row['objective']:.8g}")
    status = row.get("peer_status")
    if status == "timeout":
        ratio = f" (ratio > {row['peer_timeout_s'] / total:.0f}x)" if total > 0 else ""
        line += f" | peer did not finish in {row['peer_timeout_s']:.0f}s{ratio}"
    elif status == "failed":
        line += f" | peer failed: {row['peer_reason']}"
    elif status == "solved":
        rel = abs(row["objective"] - row["peer_objective"]) / max(1e-12, abs(row["peer_objective"]))
        ratio = f" ratio {row['peer_total_s'] / total:6.1f}x" if total > 0 else ""
        line += f" | peer total {row['peer_total_s']:8.3f}s obj {row['peer_objective']:.8g} rel.diff {rel:.1e}{ratio}"
    line += "".join(f" | {k} {v['status']} {v['solve_s']}s" for k, v in row.get("backends", {}).items())
    return line


def print_row(row):
    """Print :func:`row_line` of ``row``."""
    print(row_line(row), flush=True)


if __name__ == "__main__":
    main()
