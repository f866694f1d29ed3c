"""Local certificates of the ACC vehicle (issue: certificates).  Not a test.

Approaches A and B, degrees 2, 4, 6 (8 with ``--max-degree 8``), both domain modes:
build, solve and validation times, status, gamma, psi, delta_i, theta_i (approach B,
quadratic SPSF at the model's epsilon) and the sound platoon bound
``1 - N (delta_i (+ theta_i))`` for N = 1000.  Last line: one JSON object.

Usage: ``python benchmarks/local_certificates.py [--max-degree 6] [--epsilon 0.01]``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from netbarrier.certificates import BarrierOptions, synthesize_local_barrier
from netbarrier.io import load_model
from netbarrier.spsf import quadratic_spsf

ROOT = Path(__file__).resolve().parents[1]
N = 1000


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-degree", type=int, default=6)
    parser.add_argument("--epsilon", type=float, default=None, help="approach B epsilon (default: the model's)")
    args = parser.parse_args()
    model = load_model(ROOT / "examples" / "acc_platoon.toml")
    eps = args.epsilon or model.certificate.epsilon
    thetas = {}
    rows = []
    for approach in ("A", "B"):
        inst = model.network(approach).instances[0]
        if approach == "B":
            start = time.perf_counter()
            spsf = quadratic_spsf(inst.subsystem, inst.estimator, eps, model.horizon)
            thetas["B"] = (spsf, time.perf_counter() - start)
            print(f"SPSF (quadratic, eps={eps}): {spsf.status}, eps_phi={spsf.eps_phi}, mu={spsf.mu}, "
                  f"c={spsf.c}, varrho={spsf.varrho}, theta_i={spsf.theta.value if spsf.theta else None}")
        for degree in range(2, args.max_degree + 1, 2):
            for domain in ("assumed", "strict"):
                opts = BarrierOptions(degree=degree, domain=domain, horizon=model.horizon, epsilon=eps,
                                      decay=model.certificate.kappa, rho_bound=model.certificate.rho_bound,
                                      alpha=model.certificate.alpha)
                start = time.perf_counter()
                r = synthesize_local_barrier(inst.subsystem, inst.estimator, inst.controller, approach, opts,
                                             diagnose=False)
                total = time.perf_counter() - start
                row = {"approach": approach, "degree": degree, "domain": domain, "status": r.status.value,
                       "build_s": r.build_s, "solve_s": r.solve_s, "verify_s": r.verify_s, "total_s": total,
                       "gamma": None, "psi": None, "delta_i": None, "theta_i": None, "platoon_bound": None}
                if r.verified:
                    delta = r.delta().value
                    theta = thetas["B"][0].theta.value if approach == "B" and thetas["B"][0].theta else (
                        1.0 if approach == "B" else 0.0)
                    row.update(gamma=r.constants.initial_level, psi=r.constants.effective_offset, delta_i=delta,
                               theta_i=theta if approach == "B" else None,
                               platoon_bound=max(0.0, 1.0 - N * (delta + theta)))
                rows.append(row)
                print(f"{approach} deg {degree} {domain:8s} {row['status']:11s} build {r.build_s:6.3f}s solve "
                      f"{r.solve_s:7.3f}s verify {r.verify_s:6.3f}s total {total:7.3f}s gamma {row['gamma']} "
                      f"psi {row['psi']} delta_i {row['delta_i']} theta_i {row['theta_i']} "
                      f"platoon {row['platoon_bound']}", flush=True)
    verified = [r for r in rows if r["status"] == "verified"]
    best = max(verified, key=lambda r: r["platoon_bound"], default=None)
    print(json.dumps({"rows": rows, "best": best, "N": N, "epsilon": eps,
                      "published_paper_max_safety": 0.8712}))


if __name__ == "__main__":
    main()
