"""Tube certificates of the ACC platoon (SPEC 2.4, issue 13 deliverable 3).  Not a test.

For ``examples/acc_platoon_estimated.toml`` with the published law A, strict mode, T = 10 and the
N = 1000 chain, it reports:

* the exact deterministic worst-case margins (radius 0) with ``W' = [-0.5, 0.5]`` and with ``W``,
  for the model's ``I0`` (``xh(0)`` also in ``X_a``) and for ``xh(0) = x(0) + e`` unclipped (the
  setting of the issue's 0.326 / 0.054);
* the paper's setting (``examples/acc_platoon.toml``): the tube fails, with the step, face and pair;
* SPEC 2.4's box truncation: the best common radius, and per-(process, measurement) and
  per-component radii, with ``delta_i``, ``N delta_i``, the ``W'`` fixed point, margins and times;
* the functional truncation (per-bound Gaussian tails, affine loops): the same figures.

The target (a moonshot): ``delta_i <= 1e-5``, i.e. ``N delta_i <= 0.01``.  Last line: one JSON object.

Usage: ``python benchmarks/tube.py [--quick]`` (``--quick`` skips the per-component search, ~40 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

from scipy.special import erfcinv

from netbarrier.certificates import tube
from netbarrier.interfaces.model_file import load_model
from netbarrier.math.sets import Box

ROOT = Path(__file__).resolve().parents[1]
N = 1000
T = 10
TARGET = 1e-5


def _row(label, res, elapsed):
    g = res.groups[0]
    row = {"label": label, "status": res.status.value, "seconds": elapsed, "truncation": res.truncation,
           "radius": res.radius, "delta_i": g.delta if res.verified else None,
           "n_delta_i": res.delta if res.verified else None, "events": g.events,
           "W_prime": [float(res.internal_boxes[0].lower[0]), float(res.internal_boxes[0].upper[0])],
           "margins": g.margins, "iterations": res.iterations, "evaluations": len(res.search)}
    radius = ", ".join(f"{k}={v:.4g}" for k, v in (res.radius or {}).items())
    print(f"{label:34s} {row['status']:10s} {elapsed:6.2f}s  radius {radius:32s} delta_i {row['delta_i']!s:24s} "
          f"N*delta_i {row['n_delta_i']!s:24s} W' {row['W_prime']} exit margin {g.margins['exit']:.4g}", flush=True)
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the per-component radius search")
    args = parser.parse_args()
    model = load_model(ROOT / "examples" / "acc_platoon_estimated.toml")
    net = model.network("A")
    inst = net.instances[1]
    sub, est, ctrl = inst.subsystem, inst.estimator, inst.controller

    print("deterministic worst-case margins (radius 0, law A, T = 10):")
    unclipped = dataclasses.replace(sub, initial_estimate_set=Box(sub.states, [0.95, -0.45], [1.55, 0.45]))
    margins = {}
    for label, s in (("model I0 (xh(0) in X_a)", sub), ("xh(0) = x(0) + e unclipped", unclipped)):
        for wl, W in (("W' = [-0.5, 0.5]", Box(("w",), [-0.5], [0.5])), ("W = [-2, 3]", None)):
            start = time.perf_counter()
            res = tube.compute_tube(s, est, ctrl, T, 0.0, W)
            margins[f"{label}, {wl}"] = res.margins["exit"]
            print(f"  {label:28s} {wl:18s} exit margin {res.margins['exit']:.6f}  ({time.perf_counter() - start:.3f}s)")

    paper = load_model(ROOT / "examples" / "acc_platoon.toml").network("A")
    p = paper.instances[1]
    fail = tube.compute_tube(p.subsystem, p.estimator, p.controller, T, 0.0, Box(("w",), [-0.5], [0.5]))
    print(f"paper setting (xh(0) anywhere in X_a): passes {fail.passed}; worst margin {fail.margin:.4f}; "
          f"{fail.failure}")

    rows = []
    needed_r = math.sqrt(2) * float(erfcinv(TARGET / (T * 3)))
    print(f"\nbox truncation (SPEC 2.4): delta_i = T * sum_j erfc(r_j/sqrt 2); the target needs r >= {needed_r:.3f} "
          f"in every one of the 3 components")
    for label, kw in (("box, common r", {}), ("box, r_process / r_measurement", {"radii": "split"}),
                      ("box, per-component r", {"radii": "components", "grid": 5})):
        if args.quick and kw.get("radii") == "components":
            continue
        start = time.perf_counter()
        res = tube.certify_network_tubes(net, T, **kw)
        rows.append(_row(label, res, time.perf_counter() - start))
    print("\nfunctional truncation (each bound's Gaussian noise part within c s; "
          "delta_i = #events * erfc(c/sqrt 2)/2):")
    for label, kw in (("functional", {"truncation": "functional"}),
                      ("functional + input bounds", {"truncation": "functional", "input_bounds": True})):
        start = time.perf_counter()
        res = tube.certify_network_tubes(net, T, **kw)
        rows.append(_row(label, res, time.perf_counter() - start))
    box = [r for r in rows if r["truncation"] == "box" and r["delta_i"] is not None]
    best_box = min(box, key=lambda r: r["delta_i"], default=None)
    fun = next(r for r in rows if r["label"] == "functional")
    achieved = max(v for v in (rows[0]["radius"] or {"": 0.0}).values())
    print(f"\nbest box delta_i {best_box['delta_i'] if best_box else None} ({best_box['label'] if best_box else '-'}); "
          f"target {TARGET}: common radius {achieved:.3f} of the {needed_r:.3f} needed")
    print(f"functional delta_i {fun['delta_i']}, N*delta_i {fun['n_delta_i']} (target met: "
          f"{fun['delta_i'] is not None and fun['delta_i'] <= TARGET})")
    print(json.dumps({
        "model": "examples/acc_platoon_estimated.toml", "law": "A", "domain": "strict", "horizon": T, "N": N,
        "deterministic_exit_margins": margins, "paper_setting_passes": fail.passed,
        "paper_setting_margin": fail.margin, "paper_setting_failure": fail.failure,
        "target_delta_i": TARGET, "box_radius_needed_for_target": needed_r, "box_common_radius": achieved,
        "best_box_delta_i": best_box["delta_i"] if best_box else None,
        "functional_delta_i": fun["delta_i"], "functional_n_delta_i": fun["n_delta_i"],
        "target_met_box": bool(best_box and best_box["delta_i"] <= TARGET),
        "target_met_functional": bool(fun["delta_i"] is not None and fun["delta_i"] <= TARGET),
        "rows": rows}, default=float))


if __name__ == "__main__":
    main()
