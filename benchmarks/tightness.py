"""Tightness of the verified bounds on cases with a known truth (issue 13, deliverable 6).  Not a test.

1. 1-D linear Gaussian ``x+ = a x + sigma n``, fully observed (``estimator.kind = "exact"``),
   failure = ``|x| >= c`` within ``T`` from the worst ``x0`` in ``X_a = [-x0, x0]``: the exact
   first-passage probability comes from ``tests/oracles.py`` (Gauss-Legendre on the killed
   kernel).  For each kind and degree: the verified bound, the truth, their ratio (a ratio below
   1 would be a soundness bug) and the time.
2. The ACC vehicle (paper setting): the witness lower bound of the strict event at N = 1000.

Last line: one JSON object with ``rows``, ``worst_ratio_exact`` (over cases, of the best kind and
degree), ``acc_estimated_n1000_strict_safety`` (null when nothing verifies) and
``acc_paper_witness_lower_bound``.

Kinds: the static barrier (c-martingale), the time-varying barrier ``B_0..B_T`` and the tube
(SPEC 2.4, functional truncation).

Usage: ``python benchmarks/tightness.py [--degrees 2 4 6 8 10 12 16 20] [--quick]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from oracles import first_passage_1d, scalar_exact_text  # noqa: E402

from netbarrier.certificates.barrier import synthesize_local_barrier  # noqa: E402
from netbarrier.options import CertificationOptions
from netbarrier.interfaces.model_file import load_model  # noqa: E402
from netbarrier.interfaces.model_file import loads_model  # noqa: E402

# (a, sigma, c, T, x0): a moderate case, a slow mode, a rare event, a short horizon
CASES = [(0.9, 0.1, 1.0, 10, 0.5), (0.98, 0.05, 1.0, 20, 0.5), (0.5, 0.25, 1.0, 10, 0.3), (1.0, 0.2, 1.0, 5, 0.2)]
BAND = 1e-3  # X_b is the band of width BAND inside the boundary of X = [-c, c]


def scalar_model(a, sigma, c, T, x0):
    return loads_model(scalar_exact_text(a, sigma, c, T, x0, BAND), "scalar.toml")


def exact_worst(a, sigma, c, T, x0) -> float:
    """``max`` over ``x(0)`` in ``[-x0, x0]`` of the exact probability of reaching ``|x| >= c - BAND``."""
    return max(first_passage_1d(a, sigma, c - BAND, T, float(z)) for z in np.linspace(0.0, x0, 5))


def barrier_row(case, degree, kind="barrier"):
    a, sigma, c, T, x0 = case
    model = scalar_model(*case)
    sub, est = model.subsystem("cell")
    ctrl = model.controller_of("cell", (), "A")
    start = time.perf_counter()
    r = synthesize_local_barrier(sub, est, ctrl, "A", CertificationOptions(degree=degree, domain="strict", horizon=T,
                                                                      kappa=1.0, alpha=0.0, kind=kind))
    seconds = time.perf_counter() - start
    bound = r.delta().value if r.verified else None
    return _row(case, kind, degree, r.status.value, bound, seconds)


def tube_row(case):
    from netbarrier.certificates.tube import certify_network_tubes

    model = scalar_model(*case)
    start = time.perf_counter()
    tube = certify_network_tubes(model.network("A"), case[3], "strict", truncation="functional")
    bound = tube.delta if tube.verified else None
    return _row(case, "tube", None, tube.status.value, bound, time.perf_counter() - start)


def _row(case, kind, degree, status, bound, seconds):
    a, sigma, c, T, x0 = case
    truth = exact_worst(*case)
    return {"case": {"a": a, "sigma": sigma, "c": c, "T": T, "x0": x0}, "kind": kind, "degree": degree,
            "status": status, "bound": bound, "truth": truth,
            "ratio": None if bound is None else bound / truth, "seconds": seconds}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--degrees", type=int, nargs="+", default=[2, 4, 6, 8, 10, 12, 16, 20])
    parser.add_argument("--quick", action="store_true", help="the first case only, and no ACC witness")
    args = parser.parse_args()
    rows = []
    for case in CASES[:1] if args.quick else CASES:
        attempts = [(kind, d) for kind in ("barrier", "time-varying") for d in args.degrees] + [("tube", None)]
        for kind, degree in attempts:
            row = tube_row(case) if kind == "tube" else barrier_row(case, degree, kind)
            rows.append(row)
            ratio = "-" if row["ratio"] is None else f"{row['ratio']:.3g}"
            bound = "-" if row["bound"] is None else f"{row['bound']:.4g}"
            label = kind if degree is None else f"{kind} deg {degree}"
            print(f"a={case[0]} sigma={case[1]} c={case[2]} T={case[3]} x0={case[4]}  {label:<20}: "
                  f"{row['status']:<10} bound {bound}  truth {row['truth']:.4g}  ratio {ratio}  "
                  f"{row['seconds']:.1f} s", flush=True)
            if row["ratio"] is not None and row["ratio"] < 1:
                print("  SOUNDNESS BUG: the verified bound is below the exact probability", flush=True)
    best = {}
    for row in rows:
        key = json.dumps(row["case"], sort_keys=True)
        if row["ratio"] is not None:
            best[key] = min(best.get(key, np.inf), row["ratio"])
    witness = safety = None
    if not args.quick:
        from netbarrier.orchestration.pipeline import certify_approach

        estimated = load_model(ROOT / "examples" / "acc_platoon_estimated.toml")
        start = time.perf_counter()
        sound = certify_approach(estimated, "A", "strict").guarantees[0]
        safety = sound.safety_probability_lower_bound if sound.status == "verified" else None
        print(f"ACC estimated setting, law A, strict, N = 1000: {sound.status}, safety >= {safety} "
              f"({sound.theorem}; {time.perf_counter() - start:.1f} s)")
        from netbarrier.theory.events import Event
        from netbarrier.analysis.witness import find_witness

        model = load_model(ROOT / "examples" / "acc_platoon.toml")
        start = time.perf_counter()
        w = find_witness(model.network("A"), model.horizon, Event.UNSAFE_OR_EXIT, runs=1000, rng=2026)
        witness = w.lower_bound
        print(f"ACC paper setting, law A, N = 1000: {w.describe()} ({time.perf_counter() - start:.1f} s)")
    print(json.dumps({"rows": rows, "worst_ratio_exact": max(best.values()) if best else None,
                      "acc_estimated_n1000_strict_safety": safety, "acc_paper_witness_lower_bound": witness}))


if __name__ == "__main__":
    main()
