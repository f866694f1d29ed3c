"""Monte Carlo throughput benchmark (issue: models).  Not a test.

ACC platoon from ``examples/acc_platoon.toml`` (approach-A controller): N = 1000,
M = 10 000 runs, T = 10.  Prints vehicle-steps per second and the peak memory
of the simulation (tracemalloc), the same for a straightforward per-vehicle
Python loop on a reduced size, and the scaling at fixed N*M for
N = 100, 1000, 10 000.  Last line: one JSON object.

Usage: ``python benchmarks/simulate.py [--runs M] [--budget MB]``
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc
from pathlib import Path

import numpy as np

from netbarrier.interfaces.model_file import load_model
from netbarrier.models.network import Network, chain_edges
from netbarrier.analysis.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def platoon(model, n):
    base = model.network("A").instances[0]
    names = [f"car{k}" for k in range(1, n + 1)]
    from netbarrier.models.network import Instance

    return Network(tuple(Instance(nm, base.subsystem, base.estimator, base.controller) for nm in names),
                   tuple(chain_edges(names)))


def measure(network, runs, horizon, budget):
    """Throughput of an untraced run; peak memory of a traced run of a few chunks (same chunk size)."""
    start = time.perf_counter()
    result = simulate(network, runs, horizon, rng=1, memory_budget_mb=budget)
    elapsed = time.perf_counter() - start
    chunk_runs = -(-runs // result.chunks)
    tracemalloc.start()
    simulate(network, min(runs, 3 * chunk_runs), horizon, rng=2, memory_budget_mb=budget)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return len(network) * runs * horizon / elapsed, peak / 2**20, elapsed, result


def python_loop(n, runs, horizon, rng):
    """A per-vehicle, per-step Python loop of the same closed loop (the naive implementation)."""
    count = 0
    start = time.perf_counter()
    for _ in range(runs):
        x = [[rng.uniform(1.0, 1.5), rng.uniform(-0.4, 0.4)] for _ in range(n)]
        xh = [[rng.uniform(1.0, 1.5), rng.uniform(-0.4, 0.4)] for _ in range(n)]
        for _ in range(horizon):
            new_x, new_xh = [], []
            for i in range(n):
                w = x[i - 1][1] if i else 0.0
                wh = xh[i - 1][1] if i else 0.0
                u = 0.06 * xh[i][0] - 0.7 * xh[i][1] + 0.02 * wh - 0.07
                y = x[i][0] + 0.01 * rng.standard_normal()
                new_x.append([x[i][0] - x[i][1] + 0.01 * w + 0.01 * rng.standard_normal(),
                              x[i][1] + u + 0.01 * rng.standard_normal()])
                innov = y - xh[i][0]
                new_xh.append([xh[i][0] - xh[i][1] + 0.01 * wh + 1.7 * innov, xh[i][1] + u - 0.72 * innov])
                count += 1
            x, xh = new_x, new_xh
    return count / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--budget", type=float, default=512.0, help="memory budget in MB (default 512)")
    args = parser.parse_args()
    model = load_model(ROOT / "examples" / "acc_platoon.toml")
    rate, peak, elapsed, result = measure(model.network("A"), args.runs, model.horizon, args.budget)
    print(f"N=1000 M={args.runs} T={model.horizon}: {rate:.3g} vehicle-steps/s, {elapsed:.2f} s, "
          f"peak {peak:.1f} MB (budget {args.budget:g} MB), {result.chunks} chunks")
    loop_rate = python_loop(10, 20, model.horizon, np.random.default_rng(0))
    print(f"per-vehicle Python loop (N=10, M=20): {loop_rate:.3g} vehicle-steps/s (ratio {rate / loop_rate:.0f}x)")
    scaling = {}
    total = 1000 * 1000
    for n in (100, 1000, 10_000):
        r, p, e, _ = measure(platoon(model, n), total // n, model.horizon, args.budget)
        scaling[str(n)] = {"vehicle_steps_per_s": r, "seconds": e, "peak_mem_mb": p}
        print(f"  N={n:>6} M={total // n:>6}: {r:.3g} vehicle-steps/s, {e:.2f} s, peak {p:.1f} MB")
    print(json.dumps({"vehicle_steps_per_s": rate, "peak_mem_mb": peak, "loop_vehicle_steps_per_s": loop_rate,
                      "budget_mb": args.budget, "scaling_fixed_NM": scaling,
                      "some_unsafe_frequency": result.events["some_unsafe"].frequency}))


if __name__ == "__main__":
    main()
