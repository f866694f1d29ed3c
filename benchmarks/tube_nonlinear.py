"""The nonlinear tube's rows of ``benchmarks/tube.py`` (issue 21 item 6): a scalar cubic against the Nystrom
truth (``tests/oracles.py``) and a 2-D polynomial loop against Monte Carlo (seeded)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from oracles import first_passage_general  # noqa: E402

from netbarrier.certificates import tube  # noqa: E402
from netbarrier.math import variables  # noqa: E402
from netbarrier.math.sets import Box, BoxUnion  # noqa: E402
from netbarrier.models.noise import GaussianNoise  # noqa: E402
from netbarrier.models.systems import Subsystem, exact_estimator, make_controller  # noqa: E402


def _closed(sub):
    est = exact_estimator(sub)
    return sub, est, make_controller(sub, est, (0.0 * variables(est.space)[0],))


def cubic(a=0.9, b=0.5, std=0.04, L=0.3, x0=0.1):
    """``x+ = a x - b x^3 + s``, unsafe ``|x| >= L`` in ``X = [-1, 1]``, ``I0 = [-x0, x0]``."""
    x, u, s, m = variables(("x", "u", "s", "m"))
    return _closed(Subsystem("cubic", ("x",), ("u",), (), ("s",), ("m",), (a * x - b * x ** 3 + u + s,), (x,),
                             (x + m,), Box(("x",), [-1.0], [1.0]), Box(("u",), [-1.0], [1.0]), None,
                             Box(("x",), [-x0], [x0]), BoxUnion((Box(("x",), [-1.0], [-L]), Box(("x",), [L], [1.0]))),
                             GaussianNoise.from_std([std]), GaussianNoise.from_std([0.0])))


def poly2(std=0.07):
    """``x1+ = 0.8 x1 + 0.2 x2 - 0.3 x1^3 + s1``, ``x2+ = -0.1 x1 + 0.7 x2 + 0.2 x1 x2 + s2``, safe ``|x_i| < 0.4``."""
    x1, x2, u, s1, s2, m = variables(("x1", "x2", "u", "s1", "s2", "m"))
    st = ("x1", "x2")
    f = (0.8 * x1 + 0.2 * x2 - 0.3 * x1 ** 3 + u + s1, -0.1 * x1 + 0.7 * x2 + 0.2 * x1 * x2 + s2)
    unsafe = BoxUnion((Box(st, [0.4, -1], [1, 1]), Box(st, [-1, -1], [-0.4, 1]), Box(st, [-1, 0.4], [1, 1]),
                       Box(st, [-1, -1], [1, -0.4])))
    return _closed(Subsystem("poly2", st, ("u",), (), ("s1", "s2"), ("m",), f, (x1,), (x1 + m,),
                             Box(st, [-1, -1], [1, 1]), Box(("u",), [-1.0], [1.0]), None,
                             Box(st, [-0.1, -0.1], [0.1, 0.1]), unsafe, GaussianNoise.from_std([std, std]),
                             GaussianNoise.from_std([0.0])))


def _mc_poly2(std, T, runs=200_000, seed=7):
    rng = np.random.default_rng(seed)
    worst = 0.0
    for start in ((0.1, 0.1), (0.1, -0.1), (-0.1, 0.1), (-0.1, -0.1)):
        x1, x2 = np.full(runs, start[0]), np.full(runs, start[1])
        failed = np.zeros(runs, bool)
        for _ in range(T):
            s1, s2 = rng.standard_normal((2, runs)) * std
            x1, x2 = 0.8 * x1 + 0.2 * x2 - 0.3 * x1 ** 3 + s1, -0.1 * x1 + 0.7 * x2 + 0.2 * x1 * x2 + s2
            failed |= (np.abs(x1) >= 0.4) | (np.abs(x2) >= 0.4)
        worst = max(worst, float(failed.mean()))
    return worst


def nonlinear_rows() -> list:
    """The rows (case, method, status, bound, seconds, truth, ratio) of the two nonlinear cases."""
    rows = []
    for label, build, T, truth in (
            ("scalar cubic 0.9x-0.5x^3, s 0.04, |x|<0.3, T 20", cubic, 20,
             lambda: float(np.max(first_passage_general(lambda x: 0.9 * x - 0.5 * x ** 3, ("gaussian", 0.04),
                                                        (-1.0, 1.0), [(-1.0, -0.3), (0.3, 1.0)], 20,
                                                        np.linspace(-0.1, 0.1, 21), True)))),
            ("2-D polynomial loop, s 0.07, |x_i|<0.4, T 10", poly2, 10, lambda: _mc_poly2(0.07, 10))):
        sub, est, ctrl = build()
        exact = truth()
        for method, truncation in (("nonlinear tube", "nonlinear"), ("box tube (SPEC 2.4)", "box")):
            start = time.perf_counter()
            res = tube.certify_tube(sub, est, ctrl, T, truncation=truncation, samples=100)
            secs = time.perf_counter() - start
            bound = res.delta if res.verified else None
            rows.append({"case": label, "method": method, "status": res.status.value, "bound": bound,
                         "seconds": secs, "truth": exact, "ratio": None if bound is None else bound / exact})
            print(f"{label:48s} {method:22s} {res.status.value:10s} bound {bound!s:24.24s} truth {exact:.4g} "
                  f"ratio {rows[-1]['ratio']!s:8.6s} {secs:7.2f}s", flush=True)
    return rows
