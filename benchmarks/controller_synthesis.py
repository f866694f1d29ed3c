"""Published vs designed controllers (issues 22 and earlier).  Not a test.

Default (issue 22, SPEC 6.4): the estimated platoon (``examples/acc_platoon_estimated.toml``,
N = 1000, strict) with the process and measurement noise scaled x1, x2, x3, x5, a horizon
T = 30 row and an open-loop-unstable plant (``v+ = 1.1 v + u``); per row the published law's
validated tube bound (as ``run`` prints it) and Monte Carlo frequency, the designed law's bound
(inputs certified in U), Monte Carlo frequency and witness, and the design time.  The design is
``netbarrier.orchestration.design.design_controllers`` (LQR convex stage, Nelder-Mead local
stage scored by the validated network tube).  ``--barrier`` adds the older rows below (the LMI
design refined against the local barrier).  Last line: JSON with ``rows``.

``--estimator`` adds, per tube row, the design of the law and the estimator gain together
(``synthesize --estimator``: Kalman candidates, the gain's entries moved by the local stage, each gain's
error dynamics certified by an exact Lyapunov check) beside the controller-only design, e.g.
``--only "noise x5" --estimator`` for the estimated platoon at noise x5 (N = 1000, strict).

Usage: ``python benchmarks/controller_synthesis.py [--runs 2000] [--budget 80] [--barrier] [--estimator]``

The older rows (``--barrier``):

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


ESTIMATED = ROOT / "examples" / "acc_platoon_estimated.toml"
# (label, noise scale, horizon, replacements of the model text)
TUBE_ROWS = [("noise x1", 1, 10, ()), ("noise x2", 2, 10, ()), ("noise x3", 3, 10, ()), ("noise x5", 5, 10, ()),
             ("noise x8", 8, 10, ()),
             ("noise x1, T = 30", 1, 30, ()), ("noise x2, T = 30", 2, 30, ()),
             ("unstable plant v+ = 1.1 v + u, noise x1", 1, 10, (('"v + u + n2"', '"1.1*v + u + n2"'),)),
             ("unstable plant v+ = 1.1 v + u, noise x2", 2, 10, (('"v + u + n2"', '"1.1*v + u + n2"'),))]


def heterogeneous_model(count=1000, scale=2):
    """A 3-type platoon at noise x``scale``: ``car`` (the estimated platoon's vehicle), ``van`` (coupling
    tau = 0.02, noise x1.5 more) and ``truck`` (half the actuation, ``v+ = v + 0.5 u``), in the repeating
    order car, van, truck along one chain, each type with the published law A."""
    from netbarrier.interfaces.model_file import loads_model

    text = ESTIMATED.read_text()
    head, rest = text[:text.index("[types.vehicle]")], text[text.index("[types.vehicle]"):text.index("[network]")]
    tail = text[text.index("[certificate]"):]
    sigma = 0.01 * scale
    types = []
    for name, tau, std, actuation in (("car", 0.01, sigma, ""), ("van", 0.02, 1.5 * sigma, ""),
                                      ("truck", 0.01, sigma, "0.5*")):
        block = rest.replace("types.vehicle", f"types.{name}").replace("tau = 0.01", f"tau = {tau:g}") \
            .replace("std = [0.01, 0.01]", f"std = [{std:g}, {std:g}]").replace("std = [0.01]", f"std = [{std:g}]") \
            .replace('"v + u + n2"', f'"v + {actuation}u + n2"')
        types.append(block)
    kinds = ("car", "van", "truck")
    listed = ",\n  ".join(f'{{ name = "c{k}", type = "{kinds[(k - 1) % 3]}" }}' for k in range(1, count + 1))
    network = f"[network]\ninstances = [\n  {listed},\n]\ntopology = \"chain\"\nconnection = {{ output = 0, input = 0 }}\n\n"
    return loads_model(head + "".join(types) + network + tail, f"3-type platoon (noise x{scale:g})")


HETEROGENEOUS_SCALES = (1, 2)


def scaled_model(scale, horizon=10, replacements=()):
    """The estimated platoon with both noise std scaled by ``scale`` (and the horizon and text changed)."""
    from netbarrier.interfaces.model_file import loads_model

    text = ESTIMATED.read_text()
    text = text.replace("std = [0.01, 0.01]", f"std = [{0.01 * scale:g}, {0.01 * scale:g}]") \
        .replace("std = [0.01]", f"std = [{0.01 * scale:g}]").replace("horizon = 10 ", f"horizon = {horizon} ")
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    return loads_model(text, f"{ESTIMATED.name} (noise x{scale:g}, T = {horizon})")


def _law(law) -> dict:
    mc = law.monte_carlo.events[law.event] if law.monte_carlo is not None else None
    return {"bound": law.bound, "verified": law.verified, "radius": law.score.radius, "input_bounds": law.input_bounds,
            "event": law.event, "mc_count": None if mc is None else mc.count, "mc_runs": None if mc is None else mc.runs,
            "mc_frequency": None if mc is None else mc.frequency,
            "witness_lower": None if law.witness is None else law.witness.lower_bound, "gains": law.gains}


def tube_rows(runs, budget, seconds, only=None, estimator=False):
    """One row per entry of ``TUBE_ROWS`` and per 3-type platoon (those whose label contains ``only``, when
    given): published vs designed, judged by the validated tube; with ``estimator`` each row also designs
    the law and the estimator gain together (``synthesize --estimator``) and reports it beside the
    controller-only design."""
    from netbarrier.orchestration.design import design_controllers

    rows = []
    cases = [(label, scale, horizon, lambda s=scale, h=horizon, r=replacements: scaled_model(s, h, r))
             for label, scale, horizon, replacements in TUBE_ROWS]
    cases += [(f"3-type heterogeneous platoon, noise x{s}", s, 10, lambda s=s: heterogeneous_model(1000, s))
              for s in HETEROGENEOUS_SCALES]
    for label, scale, horizon, build in cases:
        if only is not None and not any(part in label for part in only.split(",")):
            continue
        model = build()
        start = time.perf_counter()
        report = design_controllers(model, runs=runs, budget=budget, seconds_per_type=seconds, witness_seconds=10)
        pub, des = report.published, report.designed
        row = {"row": label, "N": len(model.instances), "horizon": horizon, "noise_scale": scale, "domain": "strict",
               "published": _law(pub), "designed": _law(des),
               "stages": [c.to_dict() for t in report.design.designs for c in t.candidates],
               "design_s": report.seconds["design"], "total_s": time.perf_counter() - start,
               "designed_le_published": bool(des.verified and (not pub.verified or des.bound <= pub.bound))}
        if estimator:
            row["with_estimator"] = _with_estimator(model, runs, budget, seconds)
        rows.append(row)
        print(f"{label}: published {pub.bound} -> designed {des.bound} (MC {row['published']['mc_frequency']} -> "
              f"{row['designed']['mc_frequency']}), design {row['design_s']:.1f} s"
              + ("" if des.verified and des.bound < 1 else
                 f"; no useful bound for any law found ({des.score.reason}); witness of the best law: "
                 f"{des.witness.describe() if des.witness else 'none'}"), flush=True)
        if estimator:
            e = row["with_estimator"]
            print(f"{label}, --estimator: designed {e['designed']['bound']} (MC {e['designed']['mc_frequency']}), "
                  f"K = {e['gain']} ({e['contraction']}), design {e['design_s']:.1f} s", flush=True)
    return rows


def _with_estimator(model, runs, budget, seconds) -> dict:
    """The design of the law and the estimator gain together (``synthesize --estimator``) of ``model``."""
    from netbarrier.orchestration.design import design_controllers

    start = time.perf_counter()
    report = design_controllers(model, runs=runs, budget=budget, seconds_per_type=seconds, witness_seconds=10,
                                estimator=True)
    des = report.designed
    (gain, contraction), = list(des.estimators.values())[:1]
    return {"designed": _law(des), "gain": gain, "contraction": contraction.reason,
            "stages": [c.to_dict() for t in report.design.designs for c in t.candidates],
            "design_s": report.seconds["design"], "total_s": time.perf_counter() - start}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--budget", type=int, default=80, help="Nelder-Mead evaluations per type (tube rows)")
    parser.add_argument("--seconds", type=float, default=55.0, help="time cap of the design of each type")
    parser.add_argument("--runs", type=int, default=2000, help="Monte Carlo runs per law (tube rows)")
    parser.add_argument("--barrier", action="store_true", help="also the older barrier-refinement rows")
    parser.add_argument("--only", default=None, help="only the tube rows whose label contains one of these comma-separated texts")
    parser.add_argument("--estimator", action="store_true",
                        help="also design the estimator gain (synthesize --estimator) on each tube row, beside the "
                             "controller-only design")
    parser.add_argument("--refine-budget", type=int, default=20, help="refinement budget of the barrier rows")
    parser.add_argument("--degree", type=int, default=4)
    args = parser.parse_args()
    rows = tube_rows(args.runs, args.budget, args.seconds, args.only, args.estimator)
    by_label = {r["row"]: r["designed"]["bound"] for r in rows}
    targets = {"x3_designed_le_1e-6": by_label.get("noise x3"), "x5_designed_le_0.01": by_label.get("noise x5"),
               "designed_le_published_on_every_row": all(r["designed_le_published"] for r in rows),
               "designed_le_tenth_of_published_rows": sum(1 for r in rows if r["designed"]["verified"] and (
                   r["published"]["bound"] is None or r["designed"]["bound"] <= r["published"]["bound"] / 10))}
    if not args.barrier:
        print(json.dumps({"rows": rows, "targets": targets}))
        return
    barrier = barrier_rows(args)
    print(json.dumps({"rows": rows + barrier["rows"], "targets": targets, **{k: v for k, v in barrier.items()
                                                                              if k != "rows"}}))


def barrier_rows(args) -> dict:
    """The older rows: LMI design refined against the local barrier (acc_platoon.toml)."""
    args.budget = args.refine_budget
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

    return {"rows": rows, "published_best": best("published"), "synthesized_best": best("synthesized"),
            "N": N, "degree": args.degree, "paper_printed_safety": 0.8712,
            "paper_printed_rests_on": "the max composition (SPEC 4.1), not a sound bound"}


if __name__ == "__main__":
    main()
