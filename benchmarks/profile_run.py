"""Where the time of one ``netbarrier run`` goes (issue 23 item 6), as a table and a JSON last line.

    python benchmarks/profile_run.py [MODEL] [--runs M] [--jobs N] [--witness-seconds S]

Phases, in the order a run takes them: ``load`` (read and build the model), ``synthesis``,
``build`` / ``solve`` / ``validate`` (the local SOS searches of the certificates the run kept,
summed over the distinct subsystems; with ``--jobs 1`` they add up to wall time), ``other
certificates`` (the rest of the certificate phase: the kinds that lost, the SPSFs, the tube, the
compositions, the cache), ``simulate`` (the Monte Carlo), ``witness`` and ``report`` (figures,
``report.md``, ``report.html``, ``summary.json``).  Empty cache; the default model is the main
job, ``examples/acc_platoon_estimated.toml``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def profile(model_path: Path, runs: int | None, jobs: int, witness_seconds: float) -> dict:
    """Seconds per phase of one run of ``model_path`` (see module doc), and the run's verdict."""
    from netbarrier.interfaces.model_file import load_model
    from netbarrier.interfaces.outputs import write_outputs
    from netbarrier.orchestration.runner import RunOptions, run

    start = time.perf_counter()
    model = load_model(model_path)
    load_s = time.perf_counter() - start
    result = run(model, RunOptions(runs=runs, jobs=jobs, witness_seconds=witness_seconds))
    t = result.timings
    counts = {}
    for _, type_name, params in model.instances:
        counts[(type_name, params)] = counts.get((type_name, params), 0) + 1
    local = {"build": 0.0, "solve": 0.0, "validate": 0.0}
    for cert in (c for c in result.subsystems if hasattr(c, "build_s")):  # SPSF rows carry no timings
        local["build"] += cert.build_s
        local["solve"] += cert.solve_s
        local["validate"] += cert.verify_s
    with tempfile.TemporaryDirectory() as out:
        begin = time.perf_counter()
        write_outputs(result, out)
        report_s = time.perf_counter() - begin
    phases = {"load": load_s, "synthesis": t.synthesis_s, **local,
              "other certificates": max(0.0, t.certificates_s - sum(local.values())),
              "simulate": t.monte_carlo_s, "witness": t.witness_s or 0.0, "report": report_s}
    return {"model": str(model_path), "phases_s": phases, "total_s": load_s + t.total_s + report_s,
            "exit_status": result.exit_status, "distinct_subsystems": len(counts),
            "local_searches": sum(hasattr(c, "build_s") for c in result.subsystems)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default=str(ROOT / "examples" / "acc_platoon_estimated.toml"))
    parser.add_argument("--runs", type=int, default=None, help="Monte Carlo runs (default: the model's)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--witness-seconds", type=float, default=30.0, help="witness search cap (default 30)")
    args = parser.parse_args(argv)
    figures = profile(Path(args.model), args.runs, args.jobs, args.witness_seconds)
    total = figures["total_s"]
    print(f"{'phase':<20} {'seconds':>9} {'share':>7}", file=sys.stderr)
    for phase, seconds in figures["phases_s"].items():
        print(f"{phase:<20} {seconds:>9.2f} {seconds / total:>7.1%}", file=sys.stderr)
    print(f"{'total':<20} {total:>9.2f}   (exit status {figures['exit_status']})", file=sys.stderr)
    print(json.dumps({**figures, "phases_s": {k: round(v, 3) for k, v in figures["phases_s"].items()},
                      "total_s": round(total, 3)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
