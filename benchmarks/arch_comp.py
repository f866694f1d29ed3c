"""The ARCH-COMP stochastic models this project covers (``examples/arch_comp/``; issue 30 item 4).  Not a test.

Each model runs as ``netbarrier run MODEL --out DIR --quiet --no-cache`` in a fresh interpreter (so its peak memory
is its own), and gives one row: the kind used, the certified bound on the failure event (or the status),
the wall time, the peak resident memory, the grid's cells and entries, the Monte Carlo frequency of the
same event from the witness's worst initial pair (its statistical lower bound beside it) and from
random starts in ``I0``, and ``bound_over_witness`` (the bound over the witness frequency: how far the
bracket is open).  The published ARCH-COMP numbers are for the original (synthesis, every initial
state, sometimes infinite horizons) and are not comparable; each file's header lists its deviations.

Usage: ``python benchmarks/arch_comp.py [--only NAME]``; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODELS = sorted((ROOT / "examples" / "arch_comp").glob("*.toml"))

_CHILD = """
import json, resource, sys
from netbarrier.interfaces.cli import main
rc = main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet", "--no-cache"])
print(json.dumps({"rc": rc, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def row(path: Path) -> dict:
    """Run one model and read its row off ``summary.json``."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-c", _CHILD, str(path), out], capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        child = json.loads(done.stdout.strip().splitlines()[-1]) if done.stdout.strip() else {"rc": done.returncode}
        summary_path = Path(out) / "summary.json"
        if not summary_path.exists():
            return {"model": path.stem, "rc": child["rc"], "seconds": seconds, "error": done.stderr.strip()[-300:]}
        summary = json.loads(summary_path.read_text())
    sound = summary["guarantees"][0]
    local = summary["subsystems"][0]
    witness = sound.get("witness") or {}
    event = sound["event_id"]
    mc = summary["monte_carlo"][sound["approach"]]["events"][event]
    bound = sound["failure_probability_upper_bound"]
    return {"model": path.stem, "rc": child["rc"], "event": event, "status": sound["status"], "kind": local["kind"],
            "bound": bound, "seconds": seconds, "peak_rss_mb": child.get("peak_rss_mb"),
            "reason": local["reason"], "witness_frequency": witness.get("frequency"),
            "witness_lower_bound": witness.get("lower_bound"), "random_start_frequency": mc["frequency"],
            "bound_over_witness": (bound / witness["frequency"]) if bound and witness.get("frequency") else None}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="run the model whose file name contains this")
    args = parser.parse_args()
    rows = []
    for path in MODELS:
        if args.only and args.only not in path.stem:
            continue
        r = row(path)
        rows.append(r)
        print(f"{r['model']}: {r.get('status')} {r.get('kind')} bound {r.get('bound')} in {r['seconds']:.1f} s, "
              f"peak {r.get('peak_rss_mb') or 0:.0f} MB; witness {r.get('witness_frequency')}", flush=True)
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
