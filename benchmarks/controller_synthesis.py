"""Published vs synthesized controllers for the ACC platoon (issue: controller synthesis).  Not a test.

N = 1000, T = 10, degree 4 (``--degree``).  For each controller, approach (A, B) and domain mode
(strict, assumed): the local certificate and the sound union bound for the whole platoon,
``1 - N (delta_i (+ theta_i))``, with its time.  The synthesized controller is the LMI design
(SPEC 6.2) refined by ``--budget`` certified evaluations (SPEC 6.3, approach A, the row's domain);
its certificates carry the input conditions (``u`` in ``U`` until the bounded event).  The
published controllers are certified both without the input conditions (as in the paper) and with
them (the same options as the synthesized ones).  Each row also gives ``largest_useful_n``, the
largest platoon for which ``N (delta_i + theta_i) < 1``.  Last line: JSON with ``rows``,
``published_best`` and ``synthesized_best`` (best sound platoon bound over verified rows).

Usage: ``python benchmarks/controller_synthesis.py [--budget 20] [--degree 4]``
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
N = 1000


def _row(controller, approach, domain, input_bounds, result, theta, coefficients, seconds):
    verified = result.verified
    delta = result.delta().value if verified else None
    bound = max(0.0, 1.0 - N * (delta + theta)) if verified else None
    per_vehicle = delta + theta if verified else None
    # the largest platoon whose sound union bound is still useful: N (delta_i + theta_i) < 1
    largest = (int(np.ceil(1.0 / per_vehicle)) - 1 if per_vehicle > 0 else None) if verified else 0
    return {"controller": controller, "approach": approach, "domain": domain, "input_bounds": input_bounds,
            "status": result.status.value, "delta_i": delta, "theta_i": theta if approach == "B" else None,
            "platoon_bound": bound, "largest_useful_n": largest, "coefficients": [float(c) for c in coefficients],
            "time_s": seconds}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=20)
    parser.add_argument("--degree", type=int, default=4)
    args = parser.parse_args()
    from netbarrier.certificates.barrier import synthesize_local_barrier
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.orchestration.pipeline import barrier_options
    from netbarrier.analysis.refinement import affine_coefficients, refine_controller
    from netbarrier.certificates.spsf import quadratic_spsf
    from netbarrier.analysis.synthesis import affine_controller, design_controller
    from netbarrier.options import CertificationOptions

    model = load_model(ROOT / "examples" / "acc_platoon.toml")
    inst = model.network("A").instances[0]
    sub, est = inst.subsystem, inst.estimator
    spsf = quadratic_spsf(sub, est, model.certificate.epsilon, model.horizon)
    theta = spsf.theta.value if spsf.status == "verified" else 1.0
    print(f"theta_i (quadratic SPSF, epsilon {model.certificate.epsilon}): {theta}", flush=True)
    rows, designs = [], {}
    for domain in ("strict", "assumed"):
        opts = replace(barrier_options(model, domain), degree=args.degree)
        start = time.perf_counter()
        mode, lmi = design_controller(sub, est, CertificationOptions(horizon=model.horizon, domain=domain))[-1]
        lmi_s = time.perf_counter() - start
        print(f"[{domain}] LMI design ({mode} mode): {lmi.status.value} in {lmi_s:.1f} s: "
              f"{lmi.to_dict().get('law')}", flush=True)
        if lmi.verified:
            refined = refine_controller(sub, est, lmi.controller, "A", opts, budget=args.budget)
            designs[domain] = (refined, time.perf_counter() - start)
            print(f"[{domain}] refined: {refined.paper_form()}, local bound {refined.start.bound:.5g} -> "
                  f"{refined.best.bound:.5g} in {designs[domain][1]:.1f} s ({len(refined.history)} evaluations)",
                  flush=True)
        for approach in ("A", "B"):
            ctrl = model.network(approach).instances[0].controller
            coefficients = affine_coefficients(sub, est, ctrl)[1]
            th = theta if approach == "B" else 0.0
            for input_bounds in (False, True):
                t = time.perf_counter()
                r = synthesize_local_barrier(sub, est, ctrl, approach, replace(opts, input_bounds=input_bounds))
                rows.append(_row("published", approach, domain, input_bounds, r, th, coefficients,
                                 time.perf_counter() - t))
                print(json.dumps(rows[-1]), flush=True)
            if domain in designs:
                refined, design_s = designs[domain]
                ctrl = affine_controller(sub, est, refined.best.coefficients, "synthesized")
                t = time.perf_counter()
                r = refined.best.result if approach == "A" else synthesize_local_barrier(
                    sub, est, ctrl, approach, replace(opts, input_bounds=True))
                rows.append(_row("synthesized", approach, domain, True, r, th, refined.best.coefficients,
                                 design_s + (time.perf_counter() - t)))
                rows[-1]["history"] = [e.bound for e in refined.history]
                print(json.dumps(rows[-1]), flush=True)

    def best(kind):
        verified = [r for r in rows if r["controller"] == kind and r["status"] == "verified"]
        return max(verified, key=lambda r: (r["platoon_bound"], -(r["delta_i"] + (r["theta_i"] or 0.0))),
                   default=None)

    print(json.dumps({"rows": rows, "published_best": best("published"), "synthesized_best": best("synthesized"),
                      "N": N, "degree": args.degree, "paper_printed_safety": 0.8712,
                      "paper_printed_rests_on": "the max composition (SPEC 4.1), not a sound bound"}))


if __name__ == "__main__":
    main()
