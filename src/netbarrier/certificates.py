"""Local control barrier functions by SOS (SPEC sections 2.1-2.2), validated before use.

=========  =============================================================  ======================
cond.      polynomial identity (sum form, ``u = l(xh, wh)`` substituted)   set
=========  =============================================================  ======================
A1 / B1    ``B - alpha |[h1(x); h1(xh)]|^2``   (B1: ``B - alpha |h1(xh)|^2``)  everywhere (SOS)
A2 / B2    ``gamma - B``                                                    ``I0`` / its projection on ``xh``
A3 / B3    ``B - lambda``                                                   ``X_b,k x X`` / ``X_b,k^eps``
exits      ``B - lambda`` (``strict`` domain mode only)                     each half-space outside ``X``
inputs     ``B - lambda`` (``input_bounds`` only)                           ``{l_j >= hi_j}``, ``{l_j <= lo_j}`` in ``X x X x W``
A4         ``kappa B + rho |[w; wh]|^2/(2p) + psi - E[B(f, fh)]``           ``X x X x W x W``
B4         ``kappa B + rho |wh|^2/p + psi - E[B(fh)]``, ``y2 = h2(xh + e, s2)`` ``X x W x E_eps``
=========  =============================================================  ======================

``lambda = 1``; the objective is ``gamma + T * psi_eff`` with ``psi_eff = psi + rho max|.|^2``
(the offset the sound composition must use).  The expectation is exact (noise
moments); the A4/B4 polynomial is rebuilt for validation from the model by
numeric composition, independently of the parametric path the program used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .bounds import Bound
from .composition import LocalConstants
from .errors import ModelError
from .poly import Polynomial
from .sets import Box, SemialgebraicSet, inflate
from .sos import SOSProgram, solve_program
from .systems import Controller, Estimator, Subsystem, hat
from .verify import CertificateStatus, Verification, verify_certificate


@dataclass(frozen=True)
class BarrierOptions:
    """Options of a local barrier search.

    Attributes
    ----------
    degree : int
        Total degree of ``B`` (default 4).
    multiplier_degree : int or None
        Degree of the Putinar multipliers (default: automatic, SPEC 2.2).
    decay : float
        kappa~ in ``(0, 1]`` (default 0.95).
    rho : {"bounded", "fixed", "free", "zero"}
        rho~ bounded by ``rho_bound``, equal to it (a prescribed gain), free, or 0 (default "bounded").
    rho_bound : float
        Upper bound of rho~ in "bounded" mode, its value in "fixed" mode (default 4e-8).
    alpha : float
        alpha in ``B >= alpha |h1|^2`` (default 1e-5).  ``0`` asks only ``B >= 0``, all that the sound
        union needs; the paper-max composition needs ``alpha > 0``.
    unsafe_level : float
        lambda (default 1).
    domain : {"strict", "assumed"}
        Certify ``B >= lambda`` also outside the state set (default "strict").
    horizon : int
        T in the objective ``gamma + T psi_eff`` (default 10).
    epsilon : float
        Approach B: the estimation-error radius (default 0.01).
    measurement_model : {"error-bounded", "paper"}
        Approach B: how ``y2`` enters B4 (default "error-bounded").
    max_psi : float or None
        Upper bound on psi~ (default None: free).  ``0`` asks for a decrease without offset.
    solver : str
        SDP backend (default "clarabel").
    margin_first : float or None
        Cap of the one-solve interior path (:func:`netbarrier.sos.solve_program`, default
        ``1e-7``; ``None``: always solve, then re-solve for an interior point).
    input_bounds : bool
        Also require ``B >= lambda`` wherever the controller leaves ``U`` (default False): then
        ``u`` stays in ``U`` until ``B`` first reaches ``lambda``, and the bound also covers "some
        input leaves U".
    """

    degree: int = 4
    multiplier_degree: int | None = None
    decay: float = 0.95
    rho: str = "bounded"
    rho_bound: float = 4e-8
    alpha: float = 1e-5
    unsafe_level: float = 1.0
    domain: str = "strict"
    horizon: int = 10
    epsilon: float = 0.01
    measurement_model: str = "error-bounded"
    max_psi: float | None = None
    solver: str = "clarabel"
    margin_first: float | None = 1e-7
    input_bounds: bool = False

    def __post_init__(self):
        if self.degree < 2 or self.degree % 2:
            raise ModelError(f"barrier degree must be an even integer >= 2, got {self.degree}")
        if not 0 < self.decay <= 1:
            raise ModelError(f"decay (kappa~) must lie in (0, 1], got {self.decay}")
        if self.rho not in ("bounded", "fixed", "free", "zero"):
            raise ModelError(f"rho must be 'bounded', 'fixed', 'free' or 'zero', got {self.rho!r}")
        if self.domain not in ("strict", "assumed"):
            raise ModelError(f"domain must be 'strict' or 'assumed', got {self.domain!r}")
        if self.measurement_model not in ("error-bounded", "paper"):
            raise ModelError(f"measurement_model must be 'error-bounded' or 'paper', got {self.measurement_model!r}")
        if self.alpha < 0 or self.unsafe_level <= 0 or self.epsilon <= 0 or self.rho_bound < 0:
            raise ModelError("unsafe_level and epsilon must be > 0, alpha and rho_bound >= 0")


@dataclass(frozen=True, eq=False)
class LocalBarrierResult:
    """A local barrier search.  Numbers are handed out only when ``status`` is verified."""

    approach: str
    subsystem: str
    status: CertificateStatus
    reason: str
    options: BarrierOptions
    barrier: Polynomial | None = None
    constants: LocalConstants | None = None
    verification: Verification | None = None
    infeasible_condition: str | None = None
    build_s: float = 0.0
    solve_s: float = 0.0
    verify_s: float = 0.0
    solver: dict = field(default_factory=dict)
    gram_margin: float = float("nan")  # smallest main Gram margin the validator found

    @property
    def verified(self) -> bool:
        return self.status is CertificateStatus.VERIFIED

    def delta(self, horizon: int | None = None) -> Bound:
        """The local c-martingale bound ``(gamma + T psi_eff) / lambda`` (verified results only)."""
        if not self.verified:
            raise ModelError(f"no bound: the {self.approach} certificate of {self.subsystem!r} is "
                             f"{self.status.value} ({self.reason})")
        event = ("this subsystem's state enters X_b or (strict) leaves X" if self.approach == "A"
                 else "this subsystem's estimate enters X_b^eps or (strict) leaves X")
        return self.constants.delta(horizon or self.options.horizon, event)

    def to_dict(self) -> dict:
        out = {"approach": self.approach, "subsystem": self.subsystem, "status": self.status.value,
               "reason": self.reason, "degree": self.options.degree, "domain": self.options.domain,
               "kappa": self.options.decay, "build_s": self.build_s, "solve_s": self.solve_s,
               "verify_s": self.verify_s, "solver": self.solver, "infeasible_condition": self.infeasible_condition}
        if self.verified:
            c = self.constants
            d = self.delta()
            out.update(gamma=c.initial_level, lambda_=c.unsafe_level, psi=c.offset_sum, rho=c.gain_sum,
                       psi_effective=c.effective_offset, delta_i=d.value, useful=d.useful,
                       min_gram_margin=self.gram_margin)
            out["lambda"] = out.pop("lambda_")
        return out


# -------------------------------------------------------------- closed loop
def _closed_loop(sub: Subsystem, est: Estimator, ctrl: Controller, space, ext, state_of, measured=None):
    """Successor polynomials over ``ext`` of the true state and the estimate.

    ``state_of`` maps the true-state names of ``sub`` to polynomials over ``ext`` (the true
    state, or ``xh + e`` in approach B); ``measured`` overrides ``y2`` (the "paper" model).
    """
    var = {n: Polynomial.variable(n, ext) for n in ext}
    zero = Polynomial.zero(ext)
    est_sub = {}
    for name in est.space:
        est_sub[name] = var[name] if name in var else zero
    if est.exact:  # fully observed: the law reads the true state and the true internal inputs
        for s in sub.states:
            est_sub[hat(s)] = state_of[s]
        for w in sub.internal_inputs:
            est_sub[hat(w)] = var.get(w, zero)
    law = [p.compose(est_sub) for p in ctrl.law]
    sub_map = {}
    for name in sub.space:
        if name in sub.states:
            sub_map[name] = state_of[name]
        elif name in sub.inputs:
            sub_map[name] = law[sub.inputs.index(name)]
        else:
            sub_map[name] = var.get(name, zero)
    y2 = measured if measured is not None else [h.compose(sub_map) for h in sub.measurement]
    est_map = dict(est_sub)
    for k, name in enumerate(sub.inputs):
        est_map[name] = law[k]
    for k, name in enumerate(est.measurements):
        est_map[name] = y2[k]
    true_next = [f.compose(sub_map) for f in sub.dynamics]
    est_next = list(true_next) if est.exact else [f.compose(est_map) for f in est.dynamics]
    return true_next, est_next, law


def _expect(poly, sub: Subsystem):
    """Expectation over the process and measurement noise present in ``poly``'s variables."""
    for names, model in ((sub.process_noise, sub.process_noise_model),
                         (sub.measurement_noise, sub.measurement_noise_model)):
        if names and all(n in poly.variables for n in names):
            poly = model.expectation(poly, names)
    return poly


def _box(names, boxes):
    lower = np.concatenate([b.lower for b in boxes])
    upper = np.concatenate([b.upper for b in boxes])
    return Box(tuple(names), lower, upper)


def _energy(box: Box, divisor: float) -> float:
    """``max_{box} |z|_2^2 / divisor``."""
    return float(np.sum(np.maximum(box.lower**2, box.upper**2)) / divisor)


# -------------------------------------------------------------- the program
def _program(sub, est, ctrl, approach, opts, only=None, drop=None):
    """Build the SOS program of one approach; ``only`` keeps one condition, ``drop`` removes one."""
    xs = sub.states
    xh = tuple(hat(s) for s in xs)
    ws = sub.internal_inputs
    wh = tuple(hat(w) for w in ws)
    errors = tuple(f"e_{s}" for s in xs) if approach == "B" and opts.measurement_model == "error-bounded" else ()
    ys = tuple(f"ybox_{k}" for k in range(len(sub.measurement))) if approach == "B" and \
        opts.measurement_model == "paper" else ()
    exact = est.exact
    if exact and approach != "A":
        raise ModelError(f"subsystem {sub.name!r} is fully observed (estimator kind exact): use approach A, "
                         f"whose barrier B(x) is the classical stochastic barrier")
    if exact:
        xh, wh = (), ()
        space = xs + ws
        barrier_vars = xs
    elif approach == "A":
        space = xs + xh + ws + wh
        barrier_vars = xs + xh
    else:
        space = xh + wh + errors + ys
        barrier_vars = xh
    noise = sub.process_noise + sub.measurement_noise
    ext = space + tuple(n for n in noise if n not in space)
    prog = SOSProgram(space)
    var = {n: Polynomial.variable(n, space) for n in space}
    barrier = prog.new_polynomial("B", prog.monomials(barrier_vars, opts.degree))
    gamma = prog.new_scalar("gamma", nonnegative=True)
    psi = prog.new_scalar("psi", nonnegative=True)
    rho = prog.new_scalar("rho", nonnegative=True)
    if opts.rho == "zero":
        prog.add_equality(rho, "rho-zero")
    elif opts.rho == "bounded":
        prog.add_inequality(opts.rho_bound - rho, "rho-bound")
    elif opts.rho == "fixed":
        prog.add_equality(rho - opts.rho_bound, "rho-fixed")
    if opts.max_psi is not None:
        prog.add_inequality(opts.max_psi - psi, "psi-bound")
    lam = opts.unsafe_level
    mult = opts.multiplier_degree
    X = sub.state_set
    Xh = Box(xh, X.lower, X.upper) if xh else None
    W = sub.internal_input_set
    p = max(1, len(ws))
    keep = (lambda name: (only is None or only == name) and name != drop)
    # (1) positivity with the alpha term
    h1 = [h.embed(sub.space) for h in sub.internal_output]
    to_space = {n: var.get(n, Polynomial.zero(space)) for n in sub.space}
    to_hat = {n: var[hat(n)] if hat(n) in var else Polynomial.zero(space) for n in sub.space}
    energy = Polynomial.zero(space)
    for h in h1:
        if approach == "A":
            energy = energy + h.compose(to_space) ** 2
        if not exact:
            energy = energy + h.compose(to_hat) ** 2
    label = "A" if approach == "A" else "B"
    if keep(f"{label}1"):
        prog.add_sos(barrier - opts.alpha * energy, f"{label}1")
    # (2) initial set, (3) unsafe set
    pairs = sub.initial_pairs  # I0: A2 on the pairs, B2 on their projection on xh (SPEC 1)
    if keep(f"{label}2"):
        if exact:
            init = Box(xs, pairs.state.lower, pairs.state.upper)
        elif approach == "A":
            init = pairs.as_set(xs, xh, xs + xh)
        else:
            init = Box(xh, pairs.estimate_box().lower, pairs.estimate_box().upper)
        prog.add_nonnegative_on(gamma - barrier, init, f"{label}2", mult)
    for k, piece in enumerate(sub.unsafe_set.boxes):
        name = f"{label}3.{k}"
        if keep(name):
            if exact:
                region = piece
            elif approach == "A":
                region = _box(barrier_vars, [piece, X])
            else:
                region = inflate(Box(xh, piece.lower, piece.upper), opts.epsilon)
            prog.add_nonnegative_on(barrier - lam, region, name, mult)
    # exits of the domain (strict mode): one half-space per face
    if opts.domain == "strict":
        for names in ((xs,) if exact else (xs, xh) if approach == "A" else (xh,)):
            for j, n in enumerate(names):
                for side, g in (("hi", var[n] - X.upper[j]), ("lo", X.lower[j] - var[n])):
                    name = f"exit.{n}.{side}"
                    if keep(name):
                        prog.add_nonnegative_on(barrier - lam, SemialgebraicSet(space, (g,)), name, mult)
    if opts.input_bounds:
        _add_input_conditions(prog, sub, est, ctrl, space, barrier - lam, approach, mult, keep)
    # (4) decrease
    if exact:
        state_of = {s: Polynomial.variable(s, ext) for s in xs}
        true_next, _, _ = _closed_loop(sub, est, ctrl, space, ext, state_of)
        successor = true_next + [Polynomial.variable(n, ext) for n in ws]
        inputs_energy = sum((var[n] ** 2 for n in ws), Polynomial.zero(space)) * (1.0 / p)
        domain = _box(space, [X] + ([W] if ws else []))
        in_energy = _energy(W, p) if ws else 0.0
    elif approach == "A":
        state_of = {s: Polynomial.variable(s, ext) for s in xs}
        true_next, est_next, _ = _closed_loop(sub, est, ctrl, space, ext, state_of)
        successor = true_next + est_next + [Polynomial.variable(n, ext) for n in ws + wh]
        inputs_energy = sum((var[n] ** 2 for n in ws + wh), Polynomial.zero(space)) * (1.0 / (2 * p))
        domain = _box(space, [X, Xh] + ([W, Box(wh, W.lower, W.upper)] if ws else []))
        in_energy = _energy(Box(wh, W.lower, W.upper), p) if ws else 0.0  # (|w|^2 + |wh|^2) / (2p) at most
    else:
        state_of = {s: Polynomial.variable(hat(s), ext) + (Polynomial.variable(f"e_{s}", ext) if errors else 0.0)
                    for s in xs}
        measured = None
        if ys:
            measured = [Polynomial.variable(y, ext) for y in ys]
        _, est_next, _ = _closed_loop(sub, est, ctrl, space, ext, state_of, measured)
        successor = est_next + [Polynomial.variable(n, ext) for n in wh + errors + ys]
        inputs_energy = sum((var[n] ** 2 for n in wh), Polynomial.zero(space)) * (1.0 / p)
        boxes = [Xh] + ([Box(wh, W.lower, W.upper)] if ws else [])
        if errors:
            boxes.append(Box(errors, -opts.epsilon * np.ones(len(xs)), opts.epsilon * np.ones(len(xs))))
        if ys:
            boxes.append(_measurement_box(sub, ys))
        domain = _box(space, boxes)
        in_energy = _energy(Box(wh, W.lower, W.upper), p) if ws else 0.0
    barrier_ext = barrier.embed(ext) if ext != space else barrier
    subs = {n: successor[k] for k, n in enumerate(barrier_vars + tuple(n for n in space if n not in barrier_vars))}
    expected = _expect(barrier_ext.compose([subs[n] if n in subs else Polynomial.variable(n, ext) for n in ext]), sub)
    decrease = opts.decay * barrier + rho * inputs_energy + psi - expected.embed(space)

    def reference(decisions):
        b = barrier.with_decisions(decisions).embed(ext) if ext != space else barrier.with_decisions(decisions)
        e = _expect(b.compose([subs[n] if n in subs else Polynomial.variable(n, ext) for n in ext]), sub)
        values = {name: float(expr.with_decisions(decisions).constant_term()) for name, expr in
                  (("rho", rho), ("psi", psi))}
        return (opts.decay * barrier.with_decisions(decisions) + values["rho"] * inputs_energy + values["psi"]
                - e.embed(space))

    if keep(f"{label}4"):
        prog.add_nonnegative_on(decrease, domain, f"{label}4", mult, reference=reference)
    prog.minimize(gamma + opts.horizon * psi + (opts.horizon * in_energy) * rho)
    return prog, barrier, gamma, psi, rho, in_energy


def _add_input_conditions(prog, sub, est, ctrl, space, excess, approach, mult, keep):
    """``B - lambda >= 0`` where an input leaves ``U``, restricted to the states' and estimates' ``X`` and ``W``."""
    from .sets import intersection

    zero = Polynomial.zero(space)
    to_space = {n: Polynomial.variable(n, space) if n in space else zero for n in est.space}
    X = sub.state_set
    if est.exact:  # the law reads x and w themselves
        to_space.update({hat(n): Polynomial.variable(n, space) for n in sub.states + sub.internal_inputs})
        boxes = [X] + ([sub.internal_input_set] if sub.internal_inputs else [])
    else:
        xh = tuple(hat(s) for s in sub.states)
        boxes = [Box(xh, X.lower, X.upper)] + ([X] if approach == "A" else [])
        if sub.internal_inputs:
            boxes.append(Box(tuple(hat(w) for w in sub.internal_inputs), sub.internal_input_set.lower,
                             sub.internal_input_set.upper))
    for j, u in enumerate(sub.inputs):
        law = ctrl.law[j].compose(to_space)
        hi, lo = sub.input_set.upper[j], sub.input_set.lower[j]
        for side, g in (("hi", law - hi), ("lo", lo - law)):
            name = f"input.{u}.{side}"
            if not keep(name) or (g.degree < 1 and g.constant_term() < 0):
                continue  # a constant law inside U never leaves it
            extra = (SemialgebraicSet(space, (g,)),) if g.degree >= 1 else ()
            prog.add_nonnegative_on(excess, intersection(*boxes, *extra, space=space), name, mult)


def _measurement_box(sub: Subsystem, ys) -> Box:
    """``Y2`` for the "paper" model: an interval outer bound of ``h2`` over ``X`` and the support of the
    measurement noise.  Unbounded noise (Gaussian) has no support box: the model is refused."""
    from .network import polynomial_range

    support = sub.measurement_noise_model.support()
    if support is None:
        raise ModelError(f"subsystem {sub.name!r}: the 'paper' measurement model needs bounded measurement noise "
                         f"(Y2 must contain every measurement); this noise is unbounded or its support is unknown, "
                         f"use certificate.measurement_model = \"error-bounded\"")
    lower, upper = [], []
    for h in sub.measurement:
        names = sub.states + sub.measurement_noise
        poly = Polynomial(names, h.exponents[:, [sub.space.index(n) for n in names]], h.coefficients)
        box = Box(names, np.concatenate([sub.state_set.lower, support[0]]),
                  np.concatenate([sub.state_set.upper, support[1]]))
        lo, hi = polynomial_range(poly, box)
        lower.append(lo)
        upper.append(hi)
    return Box(tuple(ys), lower, upper)


def _conditions(prog) -> list[str]:
    return [c.name for c in prog.sos_constraints]


def synthesize_local_barrier(subsystem: Subsystem, estimator: Estimator, controller: Controller,
                             approach: str = "A", options: BarrierOptions | None = None, rng=0,
                             diagnose: bool = True, decays=None) -> LocalBarrierResult:
    """Search and validate a local barrier for one subsystem (see module doc).

    Parameters
    ----------
    approach : {"A", "B"}
        Augmented system ``B(x, xh)`` or estimator-only ``B(xh)``.
    options : BarrierOptions
    rng : seed or Generator for the validator's falsifier.
    diagnose : bool
        On infeasibility, name the condition responsible (see :func:`_first_infeasible`).
    decays : sequence of float, optional
        A grid of kappa~ values; each is one SDP and the verified result with the smallest
        local bound ``delta_i`` is returned (default: ``options.decay`` only).
    """
    opts = options or BarrierOptions()
    if not decays:
        return _synthesize_one(subsystem, estimator, controller, approach, opts, rng, diagnose)
    results = [_synthesize_one(subsystem, estimator, controller, approach, replace(opts, decay=float(k)), rng,
                               diagnose and k == decays[-1]) for k in decays]
    verified = [r for r in results if r.verified]
    if not verified:
        return results[-1]
    return min(verified, key=lambda r: r.delta().value)


def _synthesize_one(subsystem: Subsystem, estimator: Estimator, controller: Controller, approach: str,
                    options: BarrierOptions, rng, diagnose: bool) -> LocalBarrierResult:
    """One kappa~ value of :func:`synthesize_local_barrier`."""
    if approach not in ("A", "B"):
        raise ModelError(f"approach must be 'A' or 'B', got {approach!r}")
    opts = options
    start = time.perf_counter()
    prog, barrier, gamma, psi, rho, in_energy = _program(subsystem, estimator, controller, approach, opts)
    result = solve_program(prog, solver=opts.solver, build_started=start, margin_first=opts.margin_first)
    t_verify = time.perf_counter()
    verification = verify_certificate(result, rng=rng)
    verify_s = time.perf_counter() - t_verify
    if not verification.verified and result.output.extra.get("interior") == "margin-first":
        first_try = result.solve_time  # the one-solve path did not validate: the two-phase path decides
        result = solve_program(prog, solver=opts.solver, build_started=time.perf_counter())
        result = replace(result, output=replace(result.output, solve_time=result.solve_time + first_try))
        t_verify = time.perf_counter()
        verification = verify_certificate(result, rng=rng)
        verify_s += time.perf_counter() - t_verify
    solver_info = result.output.to_dict()
    base = dict(approach=approach, subsystem=subsystem.name, options=opts, build_s=result.build_time,
                solve_s=result.solve_time, verify_s=verify_s, solver=solver_info, verification=verification)
    if not verification.verified:
        condition = None
        if verification.status is CertificateStatus.INFEASIBLE and diagnose:
            condition = _first_infeasible(subsystem, estimator, controller, approach, opts, prog)
        reason = verification.reason + (f"; infeasible on its own: {condition}" if condition else "")
        return LocalBarrierResult(status=verification.status, reason=reason, infeasible_condition=condition,
                                  **base)
    d = verification.decisions
    value = lambda e: float(e.with_decisions(d).constant_term())  # noqa: E731
    constants = LocalConstants(value(gamma), opts.unsafe_level, opts.decay, value(rho), value(psi), opts.alpha,
                               in_energy)
    reason = verification.reason
    if constants.initial_level >= constants.unsafe_level:
        reason = "verified, but gamma >= lambda: no useful bound"
    return LocalBarrierResult(status=CertificateStatus.VERIFIED, reason=reason, barrier=barrier.with_decisions(d),
                              constants=constants, gram_margin=verification.min_margin(), **base)


def _first_infeasible(sub, est, ctrl, approach, opts, prog) -> str | None:
    """The first condition infeasible on its own; else every condition whose removal restores feasibility."""
    names = _conditions(prog)
    for name in names:
        single, *_ = _program(sub, est, ctrl, approach, opts, only=name)
        if solve_program(single, solver=opts.solver, interior=False).status.value == "infeasible":
            return name
    culprits = []
    for name in names:
        rest, *_ = _program(sub, est, ctrl, approach, opts, drop=name)
        if solve_program(rest, solver=opts.solver, interior=False).status.value != "infeasible":
            culprits.append(name)
    return f"none alone; feasible without any one of {', '.join(culprits)}" if culprits else None


def revalidate_local_barrier(subsystem: Subsystem, estimator: Estimator, controller: Controller, approach: str,
                             options: BarrierOptions, decisions, claimed: dict | None, rng=0,
                             settings=None) -> LocalBarrierResult:
    """Re-validate a saved certificate against the model, without solving anything.

    The program is rebuilt from the model (``options.decay`` is the kappa~ it is rebuilt
    with); the saved decision vector (barrier, scalars and every Gram matrix) is checked by
    :func:`verify_certificate` (nothing is compiled: the validator reads the program and the
    point), and the claimed ``gamma``, ``psi`` and ``rho`` must be the ones the decisions
    imply (``claimed=None``: no claim to compare).  The constants of the result are always
    the ones the re-validated decisions imply.  ``settings`` are the validator's
    (:class:`~netbarrier.verify.VerificationSettings`, default: its defaults).
    """
    from .sos import validation_result

    start = time.perf_counter()
    prog, barrier, gamma, psi, rho, in_energy = _program(subsystem, estimator, controller, approach, options)
    decisions = np.asarray(decisions, dtype=float)
    if decisions.shape != (prog.width,):
        raise ModelError(f"the saved certificate has {decisions.size} decision values but the model's program "
                         f"has {prog.width}: the certificate does not match this model")
    base = dict(approach=approach, subsystem=subsystem.name, options=options, solver={"solver": "saved certificate"})
    if not np.all(np.isfinite(decisions)):
        return LocalBarrierResult(status=CertificateStatus.UNVERIFIED, reason="the saved decision vector has "
                                  "non-finite values", **base)
    verification = verify_certificate(validation_result(prog, decisions), settings, rng=rng)
    base.update(verification=verification, build_s=0.0, verify_s=time.perf_counter() - start)
    if not verification.verified:
        return LocalBarrierResult(status=verification.status, reason=verification.reason, **base)
    d = verification.decisions
    implied = {name: float(expr.with_decisions(d).constant_term()) for name, expr in
               (("gamma", gamma), ("psi", psi), ("rho", rho))}
    wrong = [] if claimed is None else [f"{k} claimed {claimed[k]!r}, certificate gives {v!r}"
                                        for k, v in implied.items()
                                        if not np.isclose(claimed[k], v, rtol=1e-12, atol=0)]
    if wrong:
        return LocalBarrierResult(status=CertificateStatus.UNVERIFIED, reason="; ".join(wrong), **base)
    constants = LocalConstants(implied["gamma"], options.unsafe_level, options.decay, implied["rho"],
                               implied["psi"], options.alpha, in_energy)
    reason = verification.reason
    if constants.initial_level >= constants.unsafe_level:
        reason = "verified, but gamma >= lambda: no useful bound"
    return LocalBarrierResult(status=CertificateStatus.VERIFIED, reason=reason,
                              barrier=barrier.with_decisions(d), constants=constants,
                              gram_margin=verification.min_margin(), **base)
