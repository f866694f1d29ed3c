"""Grid strategies (SPEC 6.5, issue 31 item 7): synthesized, certified and simulated.  Not a test.

Rows (each: the written table's validated bound, the Monte Carlo frequency of the written table with its 95 %
Clopper-Pearson interval, whether the frequency lies below the bound, cells, |U_f|, seconds; beside it the
same subsystem with the input held at the centre of ``U`` (``strategy_inputs = 1``, the uncontrolled baseline)):

* ``building_automation_input``: the 4-D building automation dynamics of
  ``examples/peers/building_automation.toml`` with one heating input ``u in [17, 20]`` entering the zone
  temperatures (gains 0.13 and 0.16, so that ``U`` holds the zones' rest points near 20), the noise of
  ARCH-COMP's scale (std 0.05 on the zones, 0.1 on the radiators, not PRoTECT's 12.9), T = 6, strict mode,
  failure = a zone temperature leaving [19.5, 20.5] (or a radiator leaving [29, 36]).  Not the ARCH-COMP
  model itself (its matrices are not in the repository): the same structure and specification;
* ``van_der_pol_controlled``: the van der Pol oscillator of ``examples/peers/van_der_pol.toml`` with
  ``tau*u`` added to the velocity, ``u in [-2, 2]``, ``X = [-3, 3] x [-4, 4]``, ``X_a = [-1, 1]^2``, unsafe
  ``|x0| >= 2`` (the free limit cycle's amplitude is about 2), T = 20, strict mode.

* ``arch_comp_building_automation_4d``, ``arch_comp_integrator_chain_2d``: the ARCH-COMP models of
  ``examples/arch_comp/`` (the building automation matrices of ``cs1_bas``; IMPaCT's 2-D integrator chain),
  their deviations in the files' headers;
* ``pendulum``: ``examples/pendulum.toml`` (``sin`` in the dynamics; its saturated law's own grid bound is in
  the README).

Usage: ``python benchmarks/grid_strategies.py [--runs M] [--inputs N]``; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from netbarrier.analysis.simulate import clopper_pearson_interval
from netbarrier.interfaces.model_file import loads_model
from netbarrier.orchestration.strategies import judge_strategies, synthesize_strategies


BUILDING = """
[model]
name = "building_automation_input"
horizon = 6
[types.building]
states = ["x0", "x1", "x2", "x3"]
inputs = ["u"]
process_noise = ["s0", "s1", "s2", "s3"]
dynamics = [
  "0.6682*x0 + 0.02632*x2 + 3.4378 + 0.13*u + s0",
  "0.683*x1 + 0.02096*x3 + 2.9272 + 0.16*u + s1",
  "1.0005*x0 - 0.000499*x2 + 13.0207 + s2",
  "0.8004*x1 + 0.1996*x3 + 10.4166 + s3",
]
internal_output = ["x0"]
[types.building.sets]
state = { lower = [19.4, 19.4, 29.0, 29.0], upper = [20.6, 20.6, 36.0, 36.0] }
input = { lower = [17.0], upper = [20.0] }
initial = { lower = [19.9, 19.9, 32.5, 32.5], upper = [20.1, 20.1, 33.5, 33.5] }
unsafe = [
  { lower = [19.4, 19.4, 29.0, 29.0], upper = [19.5, 20.6, 36.0, 36.0] },
  { lower = [20.5, 19.4, 29.0, 29.0], upper = [20.6, 20.6, 36.0, 36.0] },
  { lower = [19.4, 19.4, 29.0, 29.0], upper = [20.6, 19.5, 36.0, 36.0] },
  { lower = [19.4, 20.5, 29.0, 29.0], upper = [20.6, 20.6, 36.0, 36.0] },
]
[types.building.noise]
process = { kind = "gaussian", std = [0.05, 0.05, 0.1, 0.1] }
[types.building.estimator]
kind = "exact"
[network]
type = "building"
count = 1
topology = "none"
[certificate]
domain = "strict"
[simulation]
seed = 1
"""

VAN_DER_POL = """
[model]
name = "van_der_pol_controlled"
horizon = 20
[types.oscillator]
states = ["x0", "x1"]
inputs = ["u"]
process_noise = ["n0", "n1"]
parameters = { tau = 0.1 }
dynamics = ["x0 + tau*x1 + n0", "x1 + (-x0 + (1 - x0^2)*x1)*tau + tau*u + n1"]
internal_output = ["x0"]
[types.oscillator.sets]
state = { lower = [-3.0, -4.0], upper = [3.0, 4.0] }
input = { lower = [-2.0], upper = [2.0] }
initial = { lower = [-1.0, -1.0], upper = [1.0, 1.0] }
unsafe = [{ lower = [-3.0, -4.0], upper = [-2.0, 4.0] }, { lower = [2.0, -4.0], upper = [3.0, 4.0] }]
[types.oscillator.noise]
process = { kind = "uniform", lower = [-0.02, -0.02], upper = [0.02, 0.02] }
[types.oscillator.estimator]
kind = "exact"
[network]
type = "oscillator"
count = 1
topology = "none"
[certificate]
domain = "strict"
[simulation]
seed = 1
"""


def row(name: str, text: str, inputs: int, runs: int) -> dict:
    model = loads_model(text, f"{name}.toml")
    out = {"name": name}
    for label, count in (("strategy", inputs), ("centre", 1)):
        t0 = time.perf_counter()
        results = synthesize_strategies(model, count)
        synth = time.perf_counter() - t0
        report = judge_strategies(model, results, runs)
        result = next(iter(results.values()))
        f = report.frequency
        lo, hi = clopper_pearson_interval(f.count, f.runs) if f is not None else (None, None)
        out[label] = {"status": result.status.value, "bound": report.bound, "reason": report.reason,
                      "cells": result.cells, "inputs": count ** len(model.subsystem(*model.distinct_keys()[0])[0].inputs),
                      "entries": result.entries, "seconds": synth, "build_s": result.build_s,
                      "solve_s": result.solve_s, "verify_s": result.verify_s, "event": report.event,
                      "mc_count": None if f is None else f.count, "mc_runs": runs, "mc_interval": [lo, hi],
                      "inside": None if f is None or report.bound is None else f.frequency <= report.bound}
        print(f"{name:28} {label:8} bound {report.bound!s:>24} MC {f.count}/{runs} [{lo:.3g}, {hi:.3g}] "
              f"cells {result.cells} inputs {out[label]['inputs']} {synth:.1f} s ({result.status.value})", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20000, help="Monte Carlo runs per row (default 20000)")
    parser.add_argument("--inputs", type=int, default=4, help="strategy_inputs per input coordinate (default 4)")
    args = parser.parse_args()
    examples = Path(__file__).resolve().parents[1] / "examples"
    rows = [row("building_automation_input", BUILDING, args.inputs, args.runs),
            row("van_der_pol_controlled", VAN_DER_POL, args.inputs, args.runs)]
    for name, path in (("arch_comp_building_automation_4d", "arch_comp/building_automation_4d_safety.toml"),
                       ("arch_comp_integrator_chain_2d", "arch_comp/integrator_chain_2d_safety.toml"),
                       ("pendulum", "pendulum.toml")):
        rows.append(row(name, (examples / path).read_text(), args.inputs, args.runs))
    print(json.dumps({"benchmark": "grid_strategies", "rows": rows}))


if __name__ == "__main__":
    main()
