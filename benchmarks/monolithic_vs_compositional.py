"""Monolithic vs compositional certification of the ACC platoon (issue: scale).  Not a test.

Monolithic: the interconnected platoon of N vehicles as one subsystem
(:func:`netbarrier.models.monolithic.merge_network`) and one approach-A barrier over all
``4N`` state and estimate variables, for N = 1, 2, 3 (``--max-monolithic 4`` tries 4).
Compositional: the local certificates (one distinct problem: the vehicles are identical)
plus the sound union composition, for N up to 10 000.  Both use degree 4, kappa 0.95 and
the ``assumed`` domain mode, and bound the same event (some vehicle unsafe within T).
Every case runs in a fresh process; peak memory is that process's peak resident set
(``ru_maxrss``), which includes the interpreter (``baseline_rss_mb``).  Last line: JSON.

Usage: ``python benchmarks/monolithic_vs_compositional.py [--max-monolithic 3] [--max-n 10000]``
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "examples" / "acc_platoon.toml").read_text().replace('domain = "strict"', 'domain = "assumed"')


def _model(n):
    from netbarrier.interfaces.model_file import loads_model

    return loads_model(TEXT.replace("count = 1000", f"count = {n}"), f"acc_platoon (N = {n})")


def _peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _monolithic(n, queue):
    from netbarrier.certificates.barrier import synthesize_local_barrier
    from netbarrier.models.monolithic import merge_network
    from netbarrier.orchestration.pipeline import barrier_options

    model = _model(n)
    start = time.perf_counter()
    sub, est, ctrl = merge_network(model.network("A"))
    r = synthesize_local_barrier(sub, est, ctrl, "A", barrier_options(model), diagnose=False)
    queue.put({"N": n, "method": "monolithic", "variables": 4 * n, "status": r.status.value,
               "delta": r.delta().value if r.verified else None, "time_s": time.perf_counter() - start,
               "solve_s": r.solve_s, "peak_rss_mb": _peak_mb()})


def _compositional(n, queue):
    from netbarrier.orchestration.pipeline import certify_approach

    model = _model(n)
    start = time.perf_counter()
    report = certify_approach(model, "A")
    sound = next(g for g in report.guarantees if g.semantics == "sound-union")
    queue.put({"N": n, "method": "compositional", "variables": 4, "status": sound.status,
               "delta": sound.delta, "time_s": time.perf_counter() - start, "peak_rss_mb": _peak_mb()})


def _baseline(queue):
    import netbarrier.orchestration.pipeline  # noqa: F401

    queue.put({"baseline_rss_mb": _peak_mb()})


def _in_fresh_process(target, *args, timeout=900):
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=args + (queue,))
    proc.start()
    proc.join(timeout)
    if proc.is_alive():
        proc.kill()
        return {"N": args[0] if args else None, "status": f"stopped after {timeout} s"}
    return queue.get() if not queue.empty() else {"N": args[0] if args else None,
                                                  "status": f"crashed (exit {proc.exitcode})"}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-monolithic", type=int, default=3)
    parser.add_argument("--max-n", type=int, default=10_000)
    parser.add_argument("--timeout", type=float, default=600.0, help="per monolithic case (s)")
    args = parser.parse_args()
    baseline = _in_fresh_process(_baseline)["baseline_rss_mb"]
    print(f"baseline (interpreter + netbarrier): {baseline:.0f} MB", flush=True)
    mono, comp = [], []
    for n in range(1, args.max_monolithic + 1):
        row = _in_fresh_process(_monolithic, n, timeout=args.timeout)
        mono.append(row)
        print(json.dumps(row), flush=True)
    for n in [k for k in (1, 2, 3, 10, 100, 1000, 10_000, 100_000) if k <= args.max_n]:
        row = _in_fresh_process(_compositional, n)
        comp.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"baseline_rss_mb": baseline, "monolithic": mono, "compositional": comp}))


if __name__ == "__main__":
    main()
