"""A peer's (PRoTECT's) discrete-time stochastic benchmarks in netbarrier (issue 13, deliverable 7).  Not a test.

Each model under ``examples/peers/`` is fully observed (``estimator.kind = "exact"``) and has no
control input (verification only).  For each: wall time, peak memory (the child process's
maximum resident set size), the verified bound with its status, and the Monte Carlo frequency
of the certified event.  Each run is one ``netbarrier run --json`` in a fresh process.

Last line: one JSON object with ``rows``.

Usage: ``python benchmarks/peers.py [extra netbarrier run flags, e.g. --solver-tolerance 1e-7]``
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = ("import resource, sys, json; from netbarrier.interfaces.cli import main; code = main(sys.argv[1:]); "
         "print(json.dumps({'maxrss_kb': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, 'code': code}))")


def run_one(path: Path, extra) -> dict:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, "run", str(path), "--json", "--quiet", "--no-cache", *extra],
                          capture_output=True, text=True, timeout=1800)
    seconds = time.perf_counter() - start
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if len(lines) < 2:
        return {"model": path.stem, "seconds": seconds, "error": (proc.stderr or proc.stdout).strip()[-300:]}
    summary, usage = json.loads(lines[-2]), json.loads(lines[-1])
    sound = next(g for g in summary["guarantees"] if g["semantics"] == "sound-union")
    event = summary["monte_carlo"]["A"]["events"][sound["event_id"]]
    local = summary["subsystems"][0]
    return {"model": path.stem, "exit": usage["code"], "seconds": seconds, "peak_mb": usage["maxrss_kb"] / 1024,
            "status": sound["status"], "bound": sound["failure_probability_upper_bound"], "event": sound["event_id"],
            "local_status": local["status"], "local_reason": local["reason"][:160],
            "mc_frequency": event["frequency"], "mc_runs": event["runs"],
            "witness_lower_bound": (sound.get("witness") or {}).get("lower_bound")}


def main():
    rows = []
    for path in sorted((ROOT / "examples" / "peers").glob("*.toml")):
        row = run_one(path, sys.argv[1:])
        rows.append(row)
        if "error" in row:
            print(f"{row['model']:<18} error after {row['seconds']:.1f} s: {row['error']}", flush=True)
            continue
        bound = "-" if row["bound"] is None else f"{row['bound']:.4g}"
        print(f"{row['model']:<18} {row['seconds']:6.1f} s  {row['peak_mb']:6.0f} MB  {row['status']:<16} "
              f"bound {bound:<10} Monte Carlo {row['mc_frequency']:.4g} ({row['mc_runs']} runs)  "
              f"local: {row['local_status']} ({row['local_reason']})", flush=True)
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
