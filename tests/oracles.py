"""Exact reference values for tests and benchmarks (no netbarrier code).

``first_passage_1d``: for ``x+ = a x + sigma n`` with ``n ~ N(0, 1)`` and the safe interval
``(-c, c)``, the probability that some ``x_k``, ``k = 1..T``, leaves it, from ``x_0``.  The
sub-probability density of the surviving paths obeys

.. math::  q_{k+1}(y) = \\int_{-c}^{c} q_k(x) \\frac{1}{\\sigma} \\varphi\\Big(\\frac{y - a x}{\\sigma}\\Big) dx,
           \\qquad P(\\text{exit by } T) = 1 - \\int_{-c}^{c} q_T

evaluated by Gauss-Legendre quadrature on ``(-c, c)`` (``nodes`` points; the integrand is
smooth, so a few hundred nodes give about 12 digits for sigma / c >= 0.02).
"""

import numpy as np
from scipy.stats import norm


def first_passage_1d(a: float, sigma: float, c: float, horizon: int, x0: float, nodes: int = 600) -> float:
    y, w = np.polynomial.legendre.leggauss(nodes)
    y, w = c * y, c * w
    q = norm.pdf((y - a * x0) / sigma) / sigma  # density of x_1 on (-c, c)
    kernel = norm.pdf((y[:, None] - a * y[None, :]) / sigma) / sigma * w[None, :]
    for _ in range(horizon - 1):
        q = kernel @ q
    return float(1.0 - np.dot(w, q))


# A fully observed scalar cell x+ = a x + sigma n on X = [-c, c], X_b the band of width ``band``
# inside the boundary: netbarrier's form of the case first_passage_1d computes exactly.
SCALAR_EXACT = """
[model]
name = "scalar"
horizon = {T}
[types.cell]
states = ["x"]
inputs = []
process_noise = ["n"]
dynamics = ["{a}*x + {sigma}*n"]
internal_output = ["x"]
[types.cell.sets]
state = {{ lower = [{lo}], upper = [{hi}] }}
input = {{ lower = [], upper = [] }}
initial = {{ lower = [-{x0}], upper = [{x0}] }}
unsafe = [{{ lower = [{lo}], upper = [{blo}] }}, {{ lower = [{bhi}], upper = [{hi}] }}]
[types.cell.noise]
process = {{ kind = "gaussian", std = [1.0] }}
[types.cell.estimator]
kind = "exact"
[network]
type = "cell"
count = 1
topology = "none"
[certificate]
kinds = {kinds}
"""


def scalar_exact_text(a, sigma, c, horizon, x0, band=1e-3, kinds='["barrier"]') -> str:
    """The TOML of the fully observed scalar cell (see :data:`SCALAR_EXACT`)."""
    return SCALAR_EXACT.format(a=a, sigma=sigma, T=horizon, lo=-c, hi=c, x0=x0, blo=-c + band, bhi=c - band,
                               kinds=kinds)
