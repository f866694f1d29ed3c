"""Input-bound check: does the controller respect ``U`` where it is used? (SPEC 2.2, correction 3)

For each input ``u_j = l_j(xh, wh)`` and each side of ``U = [lo, hi]`` the SOS program
certifies ``hi_j - l_j >= 0`` and ``l_j - lo_j >= 0`` on ``X x W`` (estimates).  When a side
cannot be certified, the worst point found by vertex enumeration, sampling and local
optimisation is reported with its value, so a violation is shown, never hidden.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..math import Polynomial
from ..math.expression import Expression
from ..math.sets import Box
from ..sos import SOSProgram, solve_program
from ..models.systems import Controller, Estimator, Subsystem, hat
from ..validate.verify import verify_certificate


@dataclass(frozen=True)
class InputCheck:
    """The verdict on one side of one input's bound ``U`` (see the module doc).

    Attributes
    ----------
    input : str
        The input ``u_j``.
    side : {"upper", "lower"}
        Which side of ``U = [lo, hi]`` was checked.
    bound : float
        ``hi_j`` or ``lo_j``.
    certified : bool
        Whether the SOS program certified ``l_j <= hi_j`` (or ``l_j >= lo_j``) on ``X x W``
        (estimates), validated; a constant law is compared exactly (its point: the domain's centre).
    worst_value : float
        The law's value at ``worst_point``: the largest (upper) or smallest (lower) value found.
    worst_point : dict
        ``{estimate name: value}`` where it was found (vertices, samples, then L-BFGS-B).
    """

    input: str
    side: str
    bound: float
    certified: bool
    worst_value: float
    worst_point: dict

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the fields."""
        return {"input": self.input, "side": self.side, "bound": self.bound, "certified": self.certified,
                "worst_value": self.worst_value, "worst_point": self.worst_point}


def _worst(poly: Polynomial, box: Box, sign: float, rng) -> tuple[float, np.ndarray]:
    """Approximate ``max sign * poly`` over the box (vertices, samples, then L-BFGS-B from the best)."""
    from scipy.optimize import minimize

    pts = np.vstack([box.corners(), box.sample(2000, rng), box.center[None, :]])
    values = sign * poly.evaluate(pts)
    start = pts[int(np.argmax(values))]
    res = minimize(lambda z: -sign * poly.evaluate(z), start, bounds=list(zip(box.lower, box.upper)),
                   method="L-BFGS-B")
    best = res.x if -res.fun > values.max() else start
    return float(poly.evaluate(best)), best


SUBDIVISION_CELLS = 4096
"""Cells of ``X x W`` on which a non-polynomial law's enclosure is checked against ``U``."""


def _enclosed_within(expr, box: Box, side: str, bound: float) -> bool:
    """Whether the arb enclosure of ``expr`` on every cell of a uniform subdivision of ``box`` is on the right
    ``side`` of ``bound`` (sound: every point of the box lies in some cell)."""
    from ..math.enclosure import enclose_on_subdivision

    lo, hi = enclose_on_subdivision(expr, box.lower, box.upper, SUBDIVISION_CELLS)
    if np.isnan(lo):
        return False
    return bool(hi <= bound) if side == "upper" else bool(lo >= bound)


def check_input_bounds(sub: Subsystem, est: Estimator, ctrl: Controller, rng=0, solver: str = "clarabel"):
    """One :class:`InputCheck` per input and side (see module doc).

    ``sub``, ``est`` and ``ctrl`` are the subsystem (its ``U``, ``X`` and ``W``), its estimator and
    the controller whose laws are checked; ``rng`` seeds the validator and the worst-point
    search, and ``solver`` names the SDP backend (default ``"clarabel"``)."""
    rng = np.random.default_rng(rng)
    names = tuple(hat(s) for s in sub.states) + tuple(hat(w) for w in sub.internal_inputs)
    boxes = [Box(names[: sub.n_states], sub.state_set.lower, sub.state_set.upper)]
    if sub.internal_inputs:
        boxes.append(Box(names[sub.n_states:], sub.internal_input_set.lower, sub.internal_input_set.upper))
    domain = Box.product(names, boxes)
    out = []
    for j, u in enumerate(sub.inputs):
        law = ctrl.law[j]
        if isinstance(law, Expression):  # SPEC 2.5.3: arb enclosures on a subdivision of X x W, no SOS
            expr = law.embed(names)
            for side, bound, sign in (("upper", sub.input_set.upper[j], 1.0), ("lower", sub.input_set.lower[j], -1.0)):
                value, point = _worst(expr, domain, sign, rng)
                out.append(InputCheck(u, side, float(bound), _enclosed_within(expr, domain, side, float(bound)),
                                      value, dict(zip(names, map(float, point)))))
            continue
        idx = [est.space.index(n) for n in names]
        poly = Polynomial(names, law.exponents[:, idx], law.coefficients)
        for side, bound, sign in (("upper", sub.input_set.upper[j], 1.0), ("lower", sub.input_set.lower[j], -1.0)):
            if poly.is_constant():  # a constant law: compared exactly (no program: its constraint may be 0)
                value = float(poly.coefficients.sum()) if poly.nterms else 0.0
                inside = value <= bound if sign > 0 else value >= bound
                out.append(InputCheck(u, side, float(bound), bool(inside), value,
                                      dict(zip(names, map(float, domain.center)))))
                continue
            prog = SOSProgram(names)
            slack = prog.new_scalar("slack", nonnegative=True)
            prog.add_nonnegative_on(sign * (bound - poly) + 0.0 * slack, domain, f"{u}-{side}")
            prog.minimize(slack)
            certified = verify_certificate(solve_program(prog, solver=solver), rng=rng).verified
            value, point = _worst(poly, domain, sign, rng)
            out.append(InputCheck(u, side, float(bound), certified, value, dict(zip(names, map(float, point)))))
    return out
