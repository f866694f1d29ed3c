"""The ACC augmented-system barrier program of SPEC section 8, written twice:
with netbarrier's polynomial API and with the `sumofsquares` package (sympy + picos).

Approach A, barrier degree 4, published approach-A controller substituted,
Gaussian noise (std 0.01 on every component), minimise gamma + 10 * psi with
kappa = 0.95, rho <= 4e-8, alpha(s) = 1e-5 s, lambda = 1.
"""

from __future__ import annotations

import time

import numpy as np

TAU, KAPPA, ALPHA, RHO_MAX, NOISE_STD, HORIZON = 0.01, 0.95, 1e-5, 4e-8, 0.01, 10
GAIN = (1.7, -0.72)
STATE = ((0.0, 3.5), (-2.0, 3.0))
INITIAL = ((1.0, 1.5), (-0.4, 0.4))
UNSAFE = (((0.0, 0.5), (-2.0, -1.5)), ((3.0, 3.5), (2.5, 3.0)))
NEIGHBOUR = (-2.0, 3.0)  # range of v over X
SPACE = ("d", "v", "dh", "vh", "w", "wh")
NOISE = ("n1", "n2", "n3")


def controller(dh, vh, wh):
    return 0.06 * dh - 0.7 * vh + 0.02 * wh - 0.07


def closed_loop(d, v, dh, vh, w, wh, n1, n2, n3):
    u = controller(dh, vh, wh)
    innovation = d + n3 - dh
    return (d - v + TAU * w + n1, v + u + n2,
            dh - vh + TAU * wh + GAIN[0] * innovation, vh + u + GAIN[1] * innovation)


def build_netbarrier():
    """Returns (program, gamma, psi) built with netbarrier."""
    from netbarrier import expectation, gaussian_moments, variables
    from netbarrier.math.sets import Box
    from netbarrier.sos import SOSProgram

    ext = SPACE + NOISE
    z = variables(ext)
    prog = SOSProgram(SPACE)
    d, v, dh, vh, w, wh = variables(SPACE)
    barrier = prog.new_polynomial("B", prog.monomials(SPACE[:4], 4))
    gamma = prog.new_scalar("gamma", nonnegative=True)
    psi = prog.new_scalar("psi", nonnegative=True)
    rho = prog.new_scalar("rho", nonnegative=True)
    prog.add_inequality(RHO_MAX - rho, "rho-bound")
    successor = list(closed_loop(*z)) + [z[4], z[5]]
    expected = expectation(barrier.compose(successor), NOISE, gaussian_moments([0.0] * 3, [NOISE_STD] * 3))
    lo = lambda box: [b[0] for b in box]  # noqa: E731
    hi = lambda box: [b[1] for b in box]  # noqa: E731
    prog.add_sos(barrier - ALPHA * (v**2 + vh**2), "A1")
    prog.add_nonnegative_on(gamma - barrier, Box(SPACE[:4], lo(INITIAL) * 2, hi(INITIAL) * 2), "A2")
    for k, piece in enumerate(UNSAFE):
        prog.add_nonnegative_on(barrier - 1.0, Box(SPACE[:4], lo(piece) + lo(STATE), hi(piece) + hi(STATE)), f"A3.{k}")
    domain = Box(SPACE, lo(STATE) * 2 + [NEIGHBOUR[0]] * 2, hi(STATE) * 2 + [NEIGHBOUR[1]] * 2)
    decrease = KAPPA * barrier + rho * ((w**2 + wh**2) * 0.5) + psi - expected
    prog.add_nonnegative_on(decrease, domain, "A4")
    prog.minimize(gamma + HORIZON * psi)
    return prog, gamma, psi


def build_peer():
    """The same program with SumOfSquares (sympy expansion, picos constraints)."""
    import sympy as sym
    from SumOfSquares import SOSProblem, poly_variable

    syms = sym.symbols(SPACE)
    noise = sym.symbols(NOISE)
    d, v, dh, vh, w, wh = syms
    prob = SOSProblem()
    barrier = poly_variable("b", list(syms[:4]), 4)
    gamma, psi, rho = sym.symbols("gamma psi rho")
    g_var, p_var, r_var = prob.sym_to_var(gamma), prob.sym_to_var(psi), prob.sym_to_var(rho)
    prob.add_constraint(g_var >= 0)
    prob.add_constraint(p_var >= 0)
    prob.add_constraint(r_var >= 0)
    prob.add_constraint(r_var <= RHO_MAX)
    succ = closed_loop(*syms, *noise)
    composed = sym.expand(barrier.subs(dict(zip(syms[:4], succ)), simultaneous=True))
    poly = sym.Poly(composed, *noise)
    moment = lambda k: 0.0 if k % 2 else NOISE_STD**k * float(np.prod(np.arange(k - 1, 0, -2)) if k else 1.0)  # noqa: E731
    expected = sum(c * moment(a) * moment(b) * moment(e) for (a, b, e), c in zip(poly.monoms(), poly.coeffs()))
    counter = [0]

    def putinar(expr, boxes, name):
        variables = sorted(set(expr.free_symbols) & set(syms), key=str)
        total = sym.expand(expr)
        for var, (low, high) in boxes:
            counter[0] += 1
            s = poly_variable(f"s{counter[0]}", variables, 2)
            prob.add_sos_constraint(s, variables)
            total -= s * (var - low) * (high - var)
        prob.add_sos_constraint(sym.expand(total), variables, name=name)

    prob.add_sos_constraint(sym.expand(barrier - ALPHA * (v**2 + vh**2)), list(syms[:4]))
    putinar(gamma - barrier, list(zip(syms[:4], INITIAL * 2)), "A2")
    for k, piece in enumerate(UNSAFE):
        putinar(barrier - 1, list(zip(syms[:4], piece + STATE)), f"A3{k}")
    decrease = KAPPA * barrier + rho * (w**2 + wh**2) / 2 + psi - expected
    putinar(decrease, list(zip(syms, STATE * 2 + (NEIGHBOUR,) * 2)), "A4")
    prob.set_objective("min", g_var + HORIZON * p_var)
    return prob


def timed_netbarrier(interior: bool = False):
    from netbarrier.sos import solve_program

    start = time.perf_counter()
    prog, gamma, psi = build_netbarrier()
    result = solve_program(prog, interior=interior, build_started=start)
    return result, gamma, psi
