"""Behaviour identity across a refactor: the bundled examples' ``summary.json``, printed verdict and
exit status, before and after.

    python benchmarks/identity_check.py --save DIR        # on the old code: write the snapshots
    python benchmarks/identity_check.py --compare DIR     # on the new code: run again, compare

Each example runs as ``python -m netbarrier run EXAMPLE --out DIR/NAME --no-cache --jobs N``
(``--python`` and ``--pythonpath`` choose the interpreter and the source tree, so the old code can
run from a copy).  The comparison ignores timings only: every key ending in ``_s``, every ``seconds`` and the
``timings`` table, at any depth of ``summary.json``, and the output directory in the printed lines.
The last line is JSON: ``{"identical": ..., "examples": {name: {"identical": ..., "differences": [...]}}}``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ("acc_platoon", "acc_platoon_estimated", "ring_road", "platoon_heterogeneous")


def run_example(name: str, out: Path, python: str, pythonpath: str | None, jobs: int) -> dict:
    """Run one example into ``out / name``; returns its exit status, stdout and wall time."""
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    start = time.perf_counter()
    proc = subprocess.run([python, "-m", "netbarrier", "run", f"examples/{name}.toml", "--out",
                           str(out / name), "--no-cache", "--jobs", str(jobs)], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    record = {"exit_status": proc.returncode, "stdout": proc.stdout.replace(str(out / name), "<out>"),
              "wall_s": time.perf_counter() - start}
    (out / f"{name}.run.json").write_text(json.dumps(record, indent=1))
    return record


def without_timings(value):
    """``value`` with every timing removed, at any depth: keys ending in ``_s``, ``seconds`` and ``timings``."""
    if isinstance(value, dict):
        return {k: without_timings(v) for k, v in value.items()
                if not k.endswith("_s") and k not in ("seconds", "timings")}
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def differences(old, new, path: str = "") -> list[str]:
    """Paths at which ``old`` and ``new`` differ (first 20)."""
    if isinstance(old, dict) and isinstance(new, dict):
        out = [f"{path}.{k}: only in {'old' if k in old else 'new'}" for k in sorted(set(old) ^ set(new))]
        for k in sorted(set(old) & set(new)):
            out += differences(old[k], new[k], f"{path}.{k}")
        return out[:20]
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [d for i, (a, b) in enumerate(zip(old, new)) for d in differences(a, b, f"{path}[{i}]")][:20]
    return [] if old == new else [f"{path}: {str(old)[:120]!r} -> {str(new)[:120]!r}"]


def compare(snapshot: Path, fresh: Path, name: str) -> list[str]:
    """What differs between the snapshot and the fresh run of ``name``, timings aside."""
    old_run, new_run = (json.loads((d / f"{name}.run.json").read_text()) for d in (snapshot, fresh))
    found = []
    if old_run["exit_status"] != new_run["exit_status"]:
        found.append(f"exit status {old_run['exit_status']} -> {new_run['exit_status']}")
    if old_run["stdout"] is not None and old_run["stdout"] != new_run["stdout"]:  # None: not recorded
        found.append("printed verdict differs:\n" + old_run["stdout"] + "\n---\n" + new_run["stdout"])
    old, new = (without_timings(json.loads((d / name / "summary.json").read_text())) for d in (snapshot, fresh))
    return found + differences(old, new)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--save", type=Path, help="write snapshots into this directory")
    mode.add_argument("--compare", type=Path, help="compare a fresh run with the snapshots in this directory")
    parser.add_argument("--examples", nargs="+", default=list(EXAMPLES), choices=EXAMPLES)
    parser.add_argument("--python", default=sys.executable, help="interpreter (default: this one)")
    parser.add_argument("--pythonpath", default=None, help="PYTHONPATH for the runs (e.g. an old tree's src)")
    parser.add_argument("--jobs", type=int, default=1)
    args = parser.parse_args(argv)
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
        for name in args.examples:
            record = run_example(name, args.save, args.python, args.pythonpath, args.jobs)
            print(f"{name}: exit {record['exit_status']}, {record['wall_s']:.0f} s", file=sys.stderr)
        print(json.dumps({"saved": str(args.save), "examples": args.examples}))
        return 0
    report = {}
    with tempfile.TemporaryDirectory() as tmp:
        fresh = Path(tmp)
        for name in args.examples:
            record = run_example(name, fresh, args.python, args.pythonpath, args.jobs)
            found = compare(args.compare, fresh, name)
            report[name] = {"identical": not found, "differences": found, "wall_s": round(record["wall_s"], 1)}
            print(f"{name}: {'identical' if not found else 'DIFFERS'} ({record['wall_s']:.0f} s)", file=sys.stderr)
            for line in found:
                print("   " + line, file=sys.stderr)
    identical = all(r["identical"] for r in report.values())
    print(json.dumps({"identical": identical, "examples": report}))
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
