"""Tightness of the verified bounds on cases with a known truth (issues 13 and 20).  Not a test.

1. Fully observed 1-D cells ``x+ = f(x) + s`` on ``X = [-1, 1]`` with the unsafe bands
   ``[-1, -0.9]`` and ``[0.9, 1]`` and ``I0 = [-0.3, 0.3]``: affine and cubic ``f``, Gaussian and
   uniform noise (with an offset), strict and assumed modes, an open-loop-unstable plant under a
   feedback law, T = 10 and 100.  The truth is the exact first-passage probability, maximised
   over 25 starting points of ``I0`` (``tests/oracles.py``: Nyström quadrature with the exact
   one-step probabilities).  For each kind (static barrier, time-varying barrier, tube, grid) and
   for the automatic choice (SPEC 2.6): the verified bound, the truth, their ratio (a ratio
   below 1 would be a soundness bug) and the time.
2. The peers' benchmarks (``examples/peers``): the automatic choice's verified bound, the
   Monte Carlo frequency of the event at the witness's point (Clopper-Pearson interval) and the time.

Last line: one JSON object with ``rows``, ``per_kind`` (worst and median ratio, cases without a
bound), ``automatic`` (the same for the automatic choice), ``peers`` and ``soundness_violations``.

Usage: ``python benchmarks/tightness.py [--quick] [--no-peers]``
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

from oracles import first_passage_general, scalar_case_text  # noqa: E402

from netbarrier.certificates.barrier import synthesize_local_barrier  # noqa: E402
from netbarrier.certificates.grid import certify_grid  # noqa: E402
from netbarrier.interfaces.model_file import load_model, loads_model  # noqa: E402
from netbarrier.orchestration.pipeline import certify_approach, network_tube  # noqa: E402

BANDS = [(-1.0, -0.9), (0.9, 1.0)]
GAUSS = ("gaussian", 0.1)
# name: (dynamics over x, u and a unit noise n, the noise for the oracle, T, strict, law, oracle mean)
CASES = {
    "affine T10": ("0.9*x + 0.1*n", GAUSS, 10, True, None, lambda x: 0.9 * x),
    "affine T100": ("0.9*x + 0.1*n", GAUSS, 100, True, None, lambda x: 0.9 * x),
    "affine assumed T10": ("0.9*x + 0.1*n", GAUSS, 10, False, None, lambda x: 0.9 * x),
    "cubic T10": ("x - 0.5*x^3 + 0.1*n", GAUSS, 10, True, None, lambda x: x - 0.5 * x**3),
    "cubic T100": ("x - 0.5*x^3 + 0.1*n", GAUSS, 100, True, None, lambda x: x - 0.5 * x**3),
    "uniform offset T10": ("0.8*x + 0.05 + n", ("uniform", -0.3, 0.3), 10, True, None, lambda x: 0.8 * x + 0.05),
    "uniform assumed T100": ("0.8*x + 0.05 + n", ("uniform", -0.3, 0.3), 100, False, None,
                             lambda x: 0.8 * x + 0.05),
    "unstable plant T10": ("1.2*x + u + 0.1*n", GAUSS, 10, True, "-0.5*x_hat", lambda x: 0.7 * x),
    "unstable plant T100": ("1.2*x + u + 0.1*n", GAUSS, 100, True, "-0.5*x_hat", lambda x: 0.7 * x),
    "slow mode T100": ("0.98*x + 0.05*n", ("gaussian", 0.05), 100, True, None, lambda x: 0.98 * x),
    "large noise T10": ("0.5*x + 0.25*n", ("gaussian", 0.25), 10, True, None, lambda x: 0.5 * x),
}
KINDS = ("barrier", "time-varying", "tube", "grid", "automatic")


def case_model(name: str, kinds: str | None):
    dynamics, noise, T, strict, law, _ = CASES[name]
    model_noise = ("gaussian", 1.0) if noise[0] == "gaussian" else noise
    return loads_model(scalar_case_text(dynamics, model_noise, (-1.0, 1.0), BANDS, (-0.3, 0.3), T, strict, law,
                                        kinds), "case.toml")


def truth(name: str) -> float:
    _, noise, T, strict, _, mean = CASES[name]
    nodes = 2000 if noise[0] == "uniform" else 800
    return float(first_passage_general(mean, noise, (-1.0, 1.0), BANDS, T, np.linspace(-0.3, 0.3, 25), strict,
                                       nodes=nodes).max())


def bound_of(name: str, kind: str):
    """``(status, bound)`` of ``kind`` on the case ``name``."""
    model = case_model(name, None if kind == "automatic" else f'["{kind}"]')
    opts = model.certificate
    sub, est = model.subsystem("cell")
    ctrl = model.controller_of("cell", (), "A")
    if kind in ("barrier", "time-varying"):
        r = synthesize_local_barrier(sub, est, ctrl, "A", opts.for_search(kind=kind))
        return r.status.value, (r.delta().value if r.verified else None)
    if kind == "tube":
        t = network_tube(model.network("A"), model.horizon, opts)
        return t.status.value, (t.delta if t.verified else None)
    if kind == "grid":
        r = certify_grid(sub, est, ctrl, opts, opts.grid_max_cells, opts.grid_time_budget_s)
        return r.status.value, (r.bound if r.verified else None)
    g = certify_approach(model, "A").guarantees[0]
    return g.status.value, (g.failure_bound if g.status == "verified" else None)


def summarise(rows, kind):
    ratios = [r["ratio"] for r in rows if r["kind"] == kind and r["ratio"] is not None]
    missing = [r["case"] for r in rows if r["kind"] == kind and r["ratio"] is None and r["truth"] < 0.5]
    return {"worst_ratio": max(ratios) if ratios else None, "median_ratio": float(np.median(ratios)) if ratios
            else None, "cases_without_bound": missing}


def peer_rows():
    from scipy.stats import beta

    from netbarrier.orchestration.runner import RunOptions, run

    out = []
    for file, domain in (("van_der_pol.toml", None), ("integrator_chain.toml", None),
                         ("building_automation.toml", "assumed"), ("building_automation.toml", "strict")):
        model = load_model(ROOT / "examples" / "peers" / file)
        start = time.perf_counter()
        result = run(model, RunOptions(domain=domain, runs=model.simulation.runs, seed=1))
        seconds = time.perf_counter() - start
        g = next(g for g in result.guarantees if g.semantics == "sound-union")
        w = g.witness
        upper = None if w is None else (1.0 if w.count == w.runs else float(beta.ppf(0.999, w.count + 1,
                                                                                     w.runs - w.count)))
        verified = g.status == "verified"
        out.append({"model": file, "domain": domain or model.certificate.domain.value, "status": g.status.value,
                    "bound": g.guarantee.failure_bound if verified else None, "theorem": g.guarantee.theorem,
                    "witness_lower_bound": None if w is None else w.lower_bound,
                    "witness_frequency": None if w is None else w.frequency, "witness_upper_bound": upper,
                    "bound_over_upper_confidence": (g.guarantee.failure_bound / upper if verified and upper
                                                    else None), "seconds": seconds})
        row = out[-1]
        print(f"{file} ({row['domain']}): {row['status']} bound {row['bound']}  witness {row['witness_lower_bound']}"
              f" .. {upper} (99.9 % Clopper-Pearson)  {seconds:.1f} s", flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="three cases, the grid and the automatic choice only")
    parser.add_argument("--no-peers", action="store_true", help="skip the peers' benchmarks")
    args = parser.parse_args()
    names = list(CASES)[:3] if args.quick else list(CASES)
    kinds = ("grid", "automatic") if args.quick else KINDS
    rows = []
    for name in names:
        exact = truth(name)
        for kind in kinds:
            start = time.perf_counter()
            status, bound = bound_of(name, kind)
            seconds = time.perf_counter() - start
            ratio = None if bound is None else bound / exact
            rows.append({"case": name, "kind": kind, "status": status, "bound": bound, "truth": exact,
                         "ratio": ratio, "seconds": seconds})
            shown = "-" if bound is None else f"{bound:.4g}"
            print(f"{name:<22} {kind:<13} {status:<16} bound {shown:<11} truth {exact:.4g}  ratio "
                  f"{'-' if ratio is None else f'{ratio:.3f}'}  {seconds:.1f} s", flush=True)
            if ratio is not None and ratio < 1 - 1e-3:
                print("  SOUNDNESS BUG: the verified bound is below the exact probability", flush=True)
    violations = [r for r in rows if r["ratio"] is not None and r["ratio"] < 1 - 1e-3]
    peers = [] if args.no_peers or args.quick else peer_rows()
    print(json.dumps({"rows": rows, "per_kind": {k: summarise(rows, k) for k in kinds if k != "automatic"},
                      "automatic": summarise(rows, "automatic"), "peers": peers,
                      "soundness_violations": len(violations)}))


if __name__ == "__main__":
    main()
