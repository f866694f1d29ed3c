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

from ..theory.bounds import Bound
from ..theory.composition import LocalConstants
from ..enums import Approach, CertificateKind, DomainMode, MeasurementModel, RhoMode
from ..errors import ModelError
from ..options import CertificationOptions
from ..math import ParametricPolynomial, Polynomial
from ..math.memo import BoundedMemo, Unkeyable, content_key
from ..math.sets import Box, SemialgebraicSet, inflate
from ..solvers import SolverSettings, SolverStatus
from ..sos import SOSProgram, solve_program
from ..sos.interior import Path
from ..models.systems import Controller, Estimator, Subsystem, hat
from ..validate.verify import CertificateStatus, Verification, VerificationSettings, verify_certificate


def solver_settings(options: CertificationOptions) -> SolverSettings:
    """The :class:`~netbarrier.conic.SolverSettings` of ``options`` (its tolerance and iteration limit)."""
    tol = options.solver_tolerance
    return SolverSettings(tolerance_gap_abs=tol, tolerance_gap_rel=tol, tolerance_feasibility=tol,
                          max_iterations=options.solver_max_iterations)


@dataclass(frozen=True)
class LadderRung:
    """One rung of a local search's ladder (one degree and κ̃ solved and validated): its size and time.

    Attributes
    ----------
    degree : int
        The barrier's degree.
    kappa : float
        The rung's κ̃.
    status : str
        The validator's verdict on the rung's point (``verified``, ``no-useful-bound``, ...).
    delta_i : float or None
        The rung's validated local bound (verified rungs only).
    variables : int or None
        Decision variables of the rung's program (None when no program was compiled).
    largest_block : int or None
        The largest Gram block solved (on a face or split: the largest block of it).
    full_block : int or None
        The largest Gram block of the full program.
    solves : int
        SDP solves of the rung (pilot included).
    total_s : float
        Build, solve and validation seconds of the rung.
    """

    degree: int
    kappa: float
    status: str
    delta_i: float | None
    variables: int | None
    largest_block: int | None
    full_block: int | None
    solves: int
    total_s: float

    @classmethod
    def of(cls, result: "LocalBarrierResult") -> "LadderRung":
        """The rung of one search's ``result`` (a :class:`LocalBarrierResult` of one degree and κ̃)."""
        info = result.solver
        problem = info.get("problem", {})
        full = problem.get("largest_psd_order")
        face = (info.get("strategy") or {}).get("face") or {}
        solved = [kept for kept, order in face.values() if order == full]
        return cls(result.options.degree, float(result.options.decay), result.status.value,
                   result.delta().value if result.verified else None, problem.get("variables"),
                   max(solved) if solved else full, full, int(info.get("solves", 1 if problem else 0)),
                   result.build_s + result.solve_s + result.verify_s)

    def to_dict(self) -> dict:
        """JSON-ready dictionary of the rung's fields."""
        return {"degree": self.degree, "kappa": self.kappa, "status": self.status, "delta_i": self.delta_i,
                "variables": self.variables, "largest_block": self.largest_block, "full_block": self.full_block,
                "solves": self.solves, "total_s": self.total_s}


@dataclass(frozen=True, eq=False)
class LocalBarrierResult:
    """A local barrier search.  Numbers are handed out only when ``status`` is verified.

    Attributes
    ----------
    approach : {"A", "B"}
        The approach searched.
    subsystem : str
        The subsystem's name.
    status : CertificateStatus
        The validator's verdict (or infeasible, failed, ...).
    reason : str
        One line on why the status is what it is.
    options : CertificationOptions
        The options of the search (``options.decay`` is the kappa~ that won, for a grid).
    barrier : Polynomial or None
        ``B`` (verified results).
    constants : LocalConstants or None
        γ, λ, κ̃, ρ̃, ψ̃ and α implied by the validated decisions (verified results).
    verification : Verification or None
        The validator's report.
    infeasible_condition : str or None
        The condition named responsible for an infeasible program (``diagnose=True``).
    build_s, solve_s, verify_s : float
        Seconds spent building, solving and validating.
    solver : dict
        The solver's report (:meth:`~netbarrier.solvers.SolverOutput.to_dict`).
    gram_margin : float
        The smallest main Gram margin the validator found (NaN when not validated).
    rungs : tuple of LadderRung
        Every rung the search solved (one per κ̃ of a grid, in order, up to the early exit), with
        its size and time; JSON: ``solver["rungs"]``.
    """

    approach: str
    subsystem: str
    status: CertificateStatus
    reason: str
    options: CertificationOptions
    barrier: Polynomial | None = None
    constants: LocalConstants | None = None
    verification: Verification | None = None
    infeasible_condition: str | None = None
    build_s: float = 0.0
    solve_s: float = 0.0
    verify_s: float = 0.0
    solver: dict = field(default_factory=dict)
    gram_margin: float = float("nan")  # smallest main Gram margin the validator found
    rungs: tuple = ()

    @property
    def verified(self) -> bool:
        """Whether the validator accepted the certificate (``status`` is verified)."""
        return self.status is CertificateStatus.VERIFIED

    def delta(self, horizon: int | None = None) -> Bound:
        """The local c-martingale bound ``(gamma + T psi_eff) / lambda`` (verified results only).

        ``horizon`` is T (default: ``options.horizon``); raises ModelError for an unverified result."""
        if not self.verified:
            raise ModelError(f"no bound: the {self.approach} certificate of {self.subsystem!r} is "
                             f"{self.status.value} ({self.reason})")
        event = ("this subsystem's state enters X_b or (strict) leaves X" if self.approach == Approach.A
                 else "this subsystem's estimate enters X_b^eps or (strict) leaves X")
        return self.constants.delta(horizon or self.options.horizon, event)

    def to_dict(self) -> dict:
        """JSON-ready dictionary: status, options in brief, timings (the rungs in ``solver["rungs"]``) and, if
        verified, γ, λ, ψ̃, ρ̃, ψ_eff and δ_i."""
        out = {"approach": self.approach, "subsystem": self.subsystem, "status": self.status.value,
               "kind": self.options.kind, "reason": self.reason, "degree": self.options.degree,
               "domain": self.options.domain,
               "kappa": self.options.decay, "build_s": self.build_s, "solve_s": self.solve_s,
               "verify_s": self.verify_s, "infeasible_condition": self.infeasible_condition,
               "solver": dict(self.solver, rungs=[r.to_dict() for r in self.rungs]) if self.rungs else self.solver}
        if self.verified:
            c = self.constants
            d = self.delta()
            out.update(gamma=c.initial_level, lambda_=c.unsafe_level, psi=c.offset_sum, rho=c.gain_sum,
                       psi_effective=c.effective_offset, delta_i=d.value, useful=d.useful,
                       min_gram_margin=self.gram_margin)
            out["lambda"] = out.pop("lambda_")
        return out


# -------------------------------------------------------------- closed loop
def closed_loop_successors(sub: Subsystem, est: Estimator, ctrl: Controller, ext, state_of, measured=None):
    """Successor polynomials over ``ext`` of the true state and the estimate: ``(x+, xh+, u)``.

    The closed loop of the subsystem ``sub``, its estimator ``est`` and its controller ``ctrl``
    (``u = l(xh, wh)`` substituted).  ``state_of`` maps the true-state names of ``sub`` to
    polynomials over ``ext`` (the true state, or ``xh + e`` in approach B); ``measured``
    overrides ``y2`` (the "paper" model).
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


def expect_over_noise(poly, sub: Subsystem):
    """Expectation of ``poly`` over the process and measurement noise of ``sub`` present in its variables.

    Exact (the noise models' moments); a noise whose variables ``poly`` lacks is left alone.
    """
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
@dataclass(frozen=True, eq=False)
class Frame:
    """The sets and maps on which the conditions of one approach are stated (no decisions yet).

    ``initial`` is A2/B2's set, ``unsafe`` and ``exits`` the named regions where ``B >= lambda``,
    ``domain`` the decrease condition's set, ``successor`` the closed-loop substitution over
    ``ext`` (space and noises) and ``inputs_energy`` the polynomial rho~ multiplies.

    Attributes
    ----------
    label : str
        ``"A"`` or ``"B"``: the prefix of the condition names (``A1``, ``B3.0``, ...).
    space : tuple of str
        The variables the conditions are stated over.
    ext : tuple of str
        ``space`` and the noise variables the successor depends on.
    barrier_vars : tuple of str
        The variables ``B`` depends on (``x, xh`` for A, ``x`` for an exact estimator, ``xh`` for B).
    energy : Polynomial
        ``|[h1(x); h1(xh)]|^2`` (A) or ``|h1(xh)|^2`` (B): the polynomial α multiplies in A1/B1.
    initial : Box or SemialgebraicSet
        The initial set of A2/B2 (``I0``, or its projection on ``xh``).
    unsafe : tuple of (str, set)
        The named unsafe regions of A3/B3.
    exits : tuple of (str, SemialgebraicSet)
        The named half-spaces outside the state set (strict domain mode; empty when assumed).
    domain : Box
        The set of the decrease condition A4/B4.
    successor : tuple of Polynomial
        The closed-loop substitution of ``ext`` (:meth:`expected` composes with it).
    inputs_energy : Polynomial
        The internal-input energy ρ̃ multiplies in A4/B4.
    in_energy : float
        The maximum of ``inputs_energy`` over the internal-input set (``psi_eff = psi + rho * in_energy``).
    """

    label: str
    space: tuple
    ext: tuple
    barrier_vars: tuple
    energy: Polynomial
    initial: object
    unsafe: tuple
    exits: tuple
    domain: Box
    successor: tuple
    inputs_energy: Polynomial
    in_energy: float

    def expected(self, barrier, sub):
        """``E[B(F(z, s))]`` over ``space``, for a (parametric or numeric) ``barrier`` over ``space``.

        The expectation over the noises of subsystem ``sub`` is exact (their moments)."""
        b = barrier.embed(self.ext) if self.ext != self.space else barrier
        return expect_over_noise(b.compose(list(self.successor)), sub).embed(self.space)


def frame(sub, est, ctrl, approach, opts) -> Frame:
    """The :class:`Frame` of approach A (``B(x, xh)``; ``B(x)`` for an exact estimator) or B (``B(xh)``).

    ``sub``, ``est`` and ``ctrl`` are the subsystem, its estimator and its controller,
    ``approach`` is ``"A"`` or ``"B"``, and ``opts`` the :class:`~netbarrier.options.CertificationOptions` (domain mode,
    ε, measurement model)."""
    xs, ws = sub.states, sub.internal_inputs
    xh, wh = tuple(hat(s) for s in xs), tuple(hat(w) for w in ws)
    errors = tuple(f"e_{s}" for s in xs) if approach == Approach.B and opts.measurement_model == MeasurementModel.ERROR_BOUNDED else ()
    ys = tuple(f"ybox_{k}" for k in range(len(sub.measurement))) if approach == Approach.B and \
        opts.measurement_model == MeasurementModel.PAPER else ()
    exact = est.exact
    if exact and approach != Approach.A:
        raise ModelError(f"subsystem {sub.name!r} is fully observed (estimator kind exact): use approach A, "
                         f"whose barrier B(x) is the classical stochastic barrier")
    if exact:
        xh, wh = (), ()
        space, barrier_vars = xs + ws, xs
    elif approach == Approach.A:
        space, barrier_vars = xs + xh + ws + wh, xs + xh
    else:
        space, barrier_vars = xh + wh + errors + ys, xh
    ext = space + tuple(n for n in sub.process_noise + sub.measurement_noise if n not in space)
    var = {n: Polynomial.variable(n, space) for n in space}
    zero = Polynomial.zero(space)
    X, W = sub.state_set, sub.internal_input_set
    Xh = Box(xh, X.lower, X.upper) if xh else None
    p = max(1, len(ws))
    h1 = [h.embed(sub.space) for h in sub.internal_output]
    to_space = {n: var.get(n, zero) for n in sub.space}
    to_hat = {n: var[hat(n)] if hat(n) in var else zero for n in sub.space}
    energy = zero
    for h in h1:  # alpha |[h1(x); h1(xh)]|^2 (A) or alpha |h1(xh)|^2 (B)
        if approach == Approach.A:
            energy = energy + h.compose(to_space) ** 2
        if not exact:
            energy = energy + h.compose(to_hat) ** 2
    label = "A" if approach == Approach.A else "B"
    pairs = sub.initial_pairs  # I0: A2 on the pairs, B2 on their projection on xh (SPEC 1)
    if exact:
        initial = Box(xs, pairs.state.lower, pairs.state.upper)
    elif approach == Approach.A:
        initial = pairs.as_set(xs, xh, xs + xh)
    else:
        initial = Box(xh, pairs.estimate_box().lower, pairs.estimate_box().upper)
    unsafe = []
    for k, piece in enumerate(sub.unsafe_set.boxes):
        if exact:
            region = piece
        elif approach == Approach.A:
            region = _box(barrier_vars, [piece, X])
        else:
            region = inflate(Box(xh, piece.lower, piece.upper), opts.epsilon)
        unsafe.append((f"{label}3.{k}", region))
    exits = []
    if opts.domain == DomainMode.STRICT:  # one half-space per face of X, for the states and the estimates certified
        for names in ((xs,) if exact else (xs, xh) if approach == Approach.A else (xh,)):
            for j, n in enumerate(names):
                for side, g in (("hi", var[n] - X.upper[j]), ("lo", X.lower[j] - var[n])):
                    exits.append((f"exit.{n}.{side}", SemialgebraicSet(space, (g,))))
    if exact:
        state_of = {s: Polynomial.variable(s, ext) for s in xs}
        true_next, _, _ = closed_loop_successors(sub, est, ctrl, ext, state_of)
        successor = true_next + [Polynomial.variable(n, ext) for n in ws]
        inputs_energy = sum((var[n] ** 2 for n in ws), zero) * (1.0 / p)
        domain = _box(space, [X] + ([W] if ws else []))
        in_energy = _energy(W, p) if ws else 0.0
    elif approach == Approach.A:
        state_of = {s: Polynomial.variable(s, ext) for s in xs}
        true_next, est_next, _ = closed_loop_successors(sub, est, ctrl, ext, state_of)
        successor = true_next + est_next + [Polynomial.variable(n, ext) for n in ws + wh]
        inputs_energy = sum((var[n] ** 2 for n in ws + wh), zero) * (1.0 / (2 * p))
        domain = _box(space, [X, Xh] + ([W, Box(wh, W.lower, W.upper)] if ws else []))
        in_energy = _energy(Box(wh, W.lower, W.upper), p) if ws else 0.0  # (|w|^2 + |wh|^2) / (2p) at most
    else:
        state_of = {s: Polynomial.variable(hat(s), ext) + (Polynomial.variable(f"e_{s}", ext) if errors else 0.0)
                    for s in xs}
        measured = [Polynomial.variable(y, ext) for y in ys] if ys else None
        _, est_next, _ = closed_loop_successors(sub, est, ctrl, ext, state_of, measured)
        successor = est_next + [Polynomial.variable(n, ext) for n in wh + errors + ys]
        inputs_energy = sum((var[n] ** 2 for n in wh), zero) * (1.0 / p)
        boxes = [Xh] + ([Box(wh, W.lower, W.upper)] if ws else [])
        if errors:
            boxes.append(Box(errors, -opts.epsilon * np.ones(len(xs)), opts.epsilon * np.ones(len(xs))))
        if ys:
            boxes.append(_measurement_box(sub, ys))
        domain = _box(space, boxes)
        in_energy = _energy(Box(wh, W.lower, W.upper), p) if ws else 0.0
    subs = {n: successor[k] for k, n in enumerate(barrier_vars + tuple(n for n in space if n not in barrier_vars))}
    mapping = tuple(subs[n] if n in subs else Polynomial.variable(n, ext) for n in ext)
    return Frame(label, space, ext, barrier_vars, energy, initial, tuple(unsafe), tuple(exits), domain, mapping,
                 inputs_energy, in_energy)


@dataclass(frozen=True)
class ProgramSize:
    """The size of a barrier program, estimated from its frame before anything is built.

    Attributes
    ----------
    variables : int
        The number of variables of the decrease condition A4/B4 (its space).
    degree : int
        The degree of that condition: ``degree(B) * max degree of the closed-loop successor``.
    gram_order : int
        The order of its main Gram block, ``C(variables + degree/2, degree/2)`` (every monomial of
        half the degree; the Newton polytope can only remove some).
    blocks : int
        How many such blocks the program holds (``T + 1`` for the time-varying kind, else 1).
    memory_bytes : float
        The memory of those dense PSD blocks in the interior-point solve
        (:func:`~netbarrier.conic.memory.psd_block_memory`): a lower bound of the solve's memory.
    """

    variables: int
    degree: int
    gram_order: int
    blocks: int
    memory_bytes: float


def estimate_program_size(sub, est, ctrl, approach, opts) -> ProgramSize:
    r"""The :class:`ProgramSize` of the barrier program of ``sub`` (with ``est`` and ``ctrl``) under
    ``approach`` and ``opts``, from the polynomial maps alone: no SOS program is built, so a model
    whose program would not fit in memory is refused in milliseconds.

    .. math::  m = \binom{n + \lceil D/2 \rceil}{\lceil D/2 \rceil},\qquad
               D = \deg B \cdot \max_i \deg F_i
    """
    from math import comb

    from ..conic.memory import psd_block_memory

    approach = Approach.parse(approach, "approach")
    f = frame(sub, est, ctrl, approach, opts)
    successor_degree = max([1] + [p.degree for p in f.successor])
    degree = max(opts.degree * successor_degree, f.inputs_energy.degree)
    half = (degree + 1) // 2
    order = comb(len(f.space) + half, half)
    blocks = opts.horizon + 1 if opts.kind == CertificateKind.TIME_VARYING else 1
    return ProgramSize(len(f.space), degree, order, blocks, psd_block_memory([order] * blocks))


@dataclass(frozen=True, eq=False)
class BarrierProgram:
    """The SOS program of one local barrier search and the decision expressions its result reads.

    Attributes
    ----------
    program : SOSProgram
        The conditions (A1-A4 or B1-B4, exits and inputs as the options ask) and the objective.
    barrier : ParametricPolynomial
        ``B`` over the program's variables (the time-varying kind: ``B_0``).
    gamma : ParametricPolynomial
        The decision scalar γ of the initial condition (A2/B2).
    psi, rho : ParametricPolynomial
        The decision scalars ψ~ and ρ~ of the decrease condition (the time-varying kind: both
        constrained to 0).
    input_energy : float
        The maximum of the internal-input energy over ``W`` (``psi_eff = psi + rho *
        input_energy``; 0 for the time-varying kind).
    """

    program: SOSProgram
    barrier: ParametricPolynomial
    gamma: ParametricPolynomial
    psi: ParametricPolynomial
    rho: ParametricPolynomial
    input_energy: float


def barrier_program(sub, est, ctrl, approach, opts, only=None, drop=None, memoised: bool = True) -> BarrierProgram:
    """Build the SOS program of one approach and kind (see the module table).

    For the time-varying kind the barrier is ``B_0 .. B_T`` and :attr:`BarrierProgram.barrier`
    is ``B_0``.

    Parameters
    ----------
    sub, est, ctrl : Subsystem, Estimator, Controller
        The subsystem, its estimator and its controller.
    approach : {"A", "B"}
        The approach (``B(x, xh)`` or ``B(xh)``).
    opts : CertificationOptions
        The search options, narrowed to one kind (kind, degree, domain mode, ...).
    only : str, optional
        Keep only the condition of this name (for diagnosing infeasibility).
    drop : str, optional
        Leave out the condition of this name.
    memoised : bool
        Take the conditions that read no dynamics from the memo of :func:`static_conditions`
        (default; the program is the same bit for bit); False builds every condition afresh.

    Returns
    -------
    BarrierProgram
        The program and the barrier, γ, ψ~, ρ~ and the input energy the result is read with.
    """
    if opts.kind == CertificateKind.TIME_VARYING:
        return _time_varying_program(sub, est, ctrl, approach, opts, only, drop)
    f = frame(sub, est, ctrl, approach, opts)
    keep = (lambda name: (only is None or only == name) and name != drop)
    if opts.input_bounds:  # the input conditions read the controller: never memoised
        prog, (barrier, gamma, psi, rho) = _static_conditions(f, opts, only, drop)
        _add_input_conditions(prog, sub, est, ctrl, f.space, barrier - opts.unsafe_level, approach,
                              opts.multiplier_degree, keep)
    else:
        prog, (barrier, gamma, psi, rho) = static_conditions(f, opts, only, drop, memoised)
    mult = opts.multiplier_degree
    decrease = opts.decay * barrier + rho * f.inputs_energy + psi - f.expected(barrier, sub)

    def reference(decisions):  # the same polynomial rebuilt numerically from the model (for validation)
        b = barrier.with_decisions(decisions)
        values = [float(e.with_decisions(decisions).constant_term()) for e in (rho, psi)]
        return opts.decay * b + values[0] * f.inputs_energy + values[1] - f.expected(b, sub)

    if keep(f"{f.label}4"):
        prog.add_nonnegative_on(decrease, f.domain, f"{f.label}4", mult, reference=reference)
    prog.minimize(gamma + opts.horizon * psi + (opts.horizon * f.in_energy) * rho)
    return BarrierProgram(prog, barrier, gamma, psi, rho, f.in_energy)


_STATIC = BoundedMemo(64 * 2**20)  # per process: static_conditions, by the exact content of what they read


def static_conditions(f: Frame, opts: CertificationOptions, only=None, drop=None, memoised: bool = True):
    """The first part of a static barrier program, the part that reads no dynamics, memoised by content.

    The decision blocks of ``B`` and of the scalars γ, ψ~, ρ~ (with the options' constraints on
    them), then the conditions 1, 2, 3.k and the exits (those ``only``/``drop`` keep, see
    :func:`barrier_program`).  They read the frame's label, space, barrier variables, energy,
    initial set, unsafe regions and exits and the options, and nothing else (not the dynamics,
    the noise or the controller), so every vehicle of a heterogeneous network whose parameters
    enter only its dynamics and noise has the same first part: it is built once per process
    (:data:`_STATIC`, keyed by :func:`~netbarrier.math.memo.content_key` of exactly those inputs) and
    each program continues from a restored copy (:meth:`SOSProgram.restore`).

    Parameters
    ----------
    f : Frame
        The frame of the approach.
    opts : CertificationOptions
        The search options (a static kind).
    only, drop : str, optional
        Keep only, or leave out, the condition of this name.
    memoised : bool
        Through the memo (default); False computes afresh and leaves the memo alone.

    Returns
    -------
    tuple
        ``(program, (barrier, gamma, psi, rho))``: a program of its own, to be continued.
    """
    if not memoised:
        return _static_conditions(f, opts, only, drop)
    try:
        key = content_key(("static-barrier-conditions", f.label, f.space, f.barrier_vars, f.energy, f.initial,
                           f.unsafe, f.exits, opts, only, drop))
    except Unkeyable:
        return _static_conditions(f, opts, only, drop)

    def build():
        prog, exprs = _static_conditions(f, opts, only, drop)
        state = prog.snapshot()
        _read_only(exprs + tuple(c.expression for c in state.equalities + state.inequalities)
                   + tuple(e for c in state.sos_constraints for e in (c.expression, c.scaled_expression)))
        return state, exprs

    state, exprs = _STATIC.get(key, build)
    return SOSProgram.restore(state), exprs


def _read_only(expressions) -> None:
    """Make the arrays of shared (memoised) parametric polynomials read-only: an in-place write fails."""
    for e in expressions:
        for array in (e.exponents, e.constant, e.linear.data, e.linear.indices, e.linear.indptr):
            array.setflags(write=False)


def _static_conditions(f: Frame, opts, only, drop):
    """:func:`static_conditions` computed afresh."""
    prog = SOSProgram(f.space)
    barrier = prog.new_polynomial("B", prog.monomials(f.barrier_vars, opts.degree))
    gamma, psi, rho = _scalars(prog, opts)
    lam, mult = opts.unsafe_level, opts.multiplier_degree
    keep = (lambda name: (only is None or only == name) and name != drop)
    if keep(f"{f.label}1"):
        prog.add_sos(barrier - opts.alpha * f.energy, f"{f.label}1")
    if keep(f"{f.label}2"):
        prog.add_nonnegative_on(gamma - barrier, f.initial, f"{f.label}2", mult)
    for name, region in f.unsafe + f.exits:
        if keep(name):
            prog.add_nonnegative_on(barrier - lam, region, name, mult)
    return prog, (barrier, gamma, psi, rho)


def _scalars(prog, opts):
    """gamma, psi~ and rho~ with the options' constraints on them."""
    gamma = prog.new_scalar("gamma", nonnegative=True)
    psi = prog.new_scalar("psi", nonnegative=True)
    rho = prog.new_scalar("rho", nonnegative=True)
    if opts.rho == RhoMode.ZERO:
        prog.add_equality(rho, "rho-zero")
    elif opts.rho == RhoMode.BOUNDED:
        prog.add_inequality(opts.rho_bound - rho, "rho-bound")
    elif opts.rho == RhoMode.FIXED:
        prog.add_equality(rho - opts.rho_bound, "rho-fixed")
    if opts.max_psi is not None:
        prog.add_inequality(opts.max_psi - psi, "psi-bound")
    return gamma, psi, rho


def _time_varying_program(sub, est, ctrl, approach, opts, only=None, drop=None):
    r"""The time-varying barrier ``B_0 .. B_T`` (finite horizon; see the module table).

    .. math::  B_k \ge 0,\quad B_0 \le \gamma \text{ on } I_0,\quad B_k \ge \lambda \text{ on the unsafe set
               (and exits) for } k \ge 1,\quad E[B_{k+1}(z^+)] \le B_k(z) \text{ on the domain for } k < T

    so ``B_{k ^ tau}(z_{k ^ tau})`` is a nonnegative supermartingale and ``P(failure within T) <=
    gamma / lambda`` (Ville's inequality, optional stopping).  Internal inputs range over ``W``
    at every step, so the certificate composes by the sound union like a static one.
    """
    f = frame(sub, est, ctrl, approach, opts)
    prog = SOSProgram(f.space)
    T = opts.horizon
    # blocks B_0 .. B_T: a block "B2" would take the name of approach B's initial condition B2
    barriers = [prog.new_polynomial(f"B_{k}", prog.monomials(f.barrier_vars, opts.degree)) for k in range(T + 1)]
    gamma, psi, rho = _scalars(prog, replace(opts, rho=RhoMode.ZERO, max_psi=0.0))
    lam, mult = opts.unsafe_level, opts.multiplier_degree
    keep = (lambda name: (only is None or only in (name, name.split("@")[0])) and drop not in (name, name.split("@")[0]))
    for k, b in enumerate(barriers):
        if keep(f"{f.label}1@{k}"):
            prog.add_sos(b - opts.alpha * f.energy, f"{f.label}1@{k}")
        if k == 0 and keep(f"{f.label}2"):
            prog.add_nonnegative_on(gamma - b, f.initial, f"{f.label}2", mult)
        for name, region in f.unsafe + f.exits if k > 0 else ():
            if keep(f"{name}@{k}"):
                prog.add_nonnegative_on(b - lam, region, f"{name}@{k}", mult)
        if opts.input_bounds and k < T:
            _add_input_conditions(prog, sub, est, ctrl, f.space, b - lam, approach, mult,
                                  lambda name, k=k: keep(f"{name}@{k}"), suffix=f"@{k}")
        if k < T and keep(f"{f.label}4@{k}"):
            nxt = barriers[k + 1]

            def reference(decisions, b=b, nxt=nxt):
                return b.with_decisions(decisions) - f.expected(nxt.with_decisions(decisions), sub)

            prog.add_nonnegative_on(b - f.expected(nxt, sub), f.domain, f"{f.label}4@{k}", mult,
                                    reference=reference)
    prog.minimize(gamma)
    return BarrierProgram(prog, barriers[0], gamma, psi, rho, 0.0)


def _add_input_conditions(prog, sub, est, ctrl, space, excess, approach, mult, keep, suffix=""):
    """``B - lambda >= 0`` where an input leaves ``U``, restricted to the states' and estimates' ``X`` and ``W``."""
    from ..math.sets import intersection

    zero = Polynomial.zero(space)
    to_space = {n: Polynomial.variable(n, space) if n in space else zero for n in est.space}
    X = sub.state_set
    if est.exact:  # the law reads x and w themselves
        to_space.update({hat(n): Polynomial.variable(n, space) for n in sub.states + sub.internal_inputs})
        boxes = [X] + ([sub.internal_input_set] if sub.internal_inputs else [])
    else:
        xh = tuple(hat(s) for s in sub.states)
        boxes = [Box(xh, X.lower, X.upper)] + ([X] if approach == Approach.A else [])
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
            prog.add_nonnegative_on(excess, intersection(*boxes, *extra, space=space), name + suffix, mult)


def _measurement_box(sub: Subsystem, ys) -> Box:
    """``Y2`` for the "paper" model: an interval outer bound of ``h2`` over ``X`` and the support of the
    measurement noise.  Unbounded noise (Gaussian) has no support box: the model is refused."""
    from ..models.network import polynomial_range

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


def _decay(opts) -> float:
    """kappa~ of the certificate: the options' for a static barrier; 1 for ``B_0..B_T`` (no decay
    of one polynomial is claimed, so no max form exists)."""
    return 1.0 if opts.kind == CertificateKind.TIME_VARYING else opts.decay


def _conditions(prog) -> list[str]:
    return [c.name for c in prog.sos_constraints]


def synthesize_local_barrier(subsystem: Subsystem, estimator: Estimator, controller: Controller,
                             approach: str = "A", options: CertificationOptions | None = None, rng=0,
                             diagnose: bool = True, decays=None) -> LocalBarrierResult:
    """Search and validate a local barrier for one subsystem (see module doc).

    Parameters
    ----------
    subsystem : Subsystem
        The subsystem (dynamics, sets, noises).
    estimator : Estimator
        Its state estimator (``exact`` for a fully observed one: approach A only).
    controller : Controller
        Its feedback law ``u = l(xh, wh)``.
    approach : {"A", "B"}
        Augmented system ``B(x, xh)`` or estimator-only ``B(xh)``.
    options : CertificationOptions, optional
        The search options, narrowed to one kind (default ``CertificationOptions()``).
    rng : int or Generator, optional
        Seed of the validator's falsifier (default 0).
    diagnose : bool
        On infeasibility, name the condition responsible (see :func:`_first_infeasible`).
    decays : sequence of float, optional
        A grid of kappa~ values, the rungs of a ladder climbed in the given order: each is one
        search, and the verified result with the smallest local bound ``delta_i`` is returned
        (default: ``options.decay`` only).  The ladder stops early at the first rung whose
        validated bound is no better than the last validated one (:func:`climb`); every rung
        solved is in the result's ``rungs``.
    """
    opts = options or CertificationOptions()
    if not decays:
        one = _synthesize_one(subsystem, estimator, controller, approach, opts, rng, diagnose)
        return replace(one, rungs=(LadderRung.of(one),))
    last = float(decays[-1])
    return climb([float(k) for k in decays],
                 lambda k: _synthesize_one(subsystem, estimator, controller, approach, replace(opts, kappa=k), rng,
                                           diagnose and k == last))


def climb(values, search) -> LocalBarrierResult:
    """Climb a ladder: ``search(v)`` for each of ``values`` in turn, until a rung's validated bound is no better
    than the last validated one (the early exit: a worse rung says the ladder has passed its best).

    Parameters
    ----------
    values : sequence
        The rungs' parameters (κ̃ values), in the order they are tried.
    search : callable
        ``search(value) -> LocalBarrierResult``.

    Returns
    -------
    LocalBarrierResult
        The verified rung with the smallest ``delta_i`` (else the last rung solved), with every rung
        solved in ``rungs``.  Unverified rungs never stop the ladder.
    """
    results, best = [], None
    for value in values:
        result = search(value)
        results.append(result)
        if not result.verified:
            continue
        bound = result.delta().value
        if best is not None and bound >= best.delta().value:
            break
        best = result
    rungs = tuple(LadderRung.of(r) for r in results)
    return replace(best if best is not None else results[-1], rungs=rungs)


STRICTER_SOLVE_FACTOR = 1e-2  # a point failing its Gram margins is re-solved at this times the tolerance
STRICTER_SOLVE_FLOOR = 1e-12  # ... but never below this tolerance


def gram_margin_failed(verification: Verification | None) -> bool:
    """Whether ``verification`` rejected its point for a Gram margin (``lambda_min < n max|r| + fp`` on
    some SOS condition): the failure a stricter solve (smaller residual ``r``) can cure."""
    if verification is None or verification.status is not CertificateStatus.UNVERIFIED:
        return False
    return any(not c.passed and any(g.margin < 0 for g in c.grams) for c in verification.checks if c.kind == "sos")


def _synthesize_one(subsystem: Subsystem, estimator: Estimator, controller: Controller, approach: str,
                    options: CertificationOptions, rng, diagnose: bool) -> LocalBarrierResult:
    """One kappa~ value of :func:`synthesize_local_barrier`.

    A point that fails validation on a Gram margin (a residual too large for the margin it
    has, which depends on the machine's floating point: issue 19) is searched once more with a
    stricter solve, the solver tolerance times :data:`STRICTER_SOLVE_FACTOR` (at least
    :data:`STRICTER_SOLVE_FLOOR`).  The validator is the same: the retried point is verified only
    if it passes every check; the result's options stay those asked for (the program is the same),
    ``solver["stricter_solve"]`` records the retry and the seconds of both searches are counted.
    """
    if approach not in (Approach.A, Approach.B):
        raise ModelError(f"approach must be 'A' or 'B', got {approach!r}")
    first = _search_one(subsystem, estimator, controller, approach, options, rng, diagnose, options.solver_tolerance)
    tolerance = max(STRICTER_SOLVE_FLOOR, options.solver_tolerance * STRICTER_SOLVE_FACTOR)
    if not gram_margin_failed(first.verification) or tolerance >= options.solver_tolerance:
        return first
    retry = _search_one(subsystem, estimator, controller, approach, options, rng, diagnose, tolerance)
    note = {"tolerance": tolerance, "first_tolerance": options.solver_tolerance, "first_reason": first.reason,
            "first_solve_s": first.solve_s, "verified": retry.verified}
    reason = (f"{retry.reason} (re-solved at solver tolerance {tolerance:g}: the point of the solve at "
              f"{options.solver_tolerance:g} failed its Gram margins)")
    return replace(retry, reason=reason, build_s=first.build_s + retry.build_s, solve_s=first.solve_s + retry.solve_s,
                   verify_s=first.verify_s + retry.verify_s, solver=dict(retry.solver, stricter_solve=note))


def _search_one(subsystem: Subsystem, estimator: Estimator, controller: Controller, approach: str,
                options: CertificationOptions, rng, diagnose: bool, tolerance: float) -> LocalBarrierResult:
    """One search of :func:`_synthesize_one` with the solver at ``tolerance`` (an almost-optimal stop
    may fall back to the options' own tolerance, never looser than the solve ladder's default)."""
    opts = options
    start = time.perf_counter()
    built = barrier_program(subsystem, estimator, controller, approach, opts)
    prog = built.program
    face, pilot_s = (_pilot_face(subsystem, estimator, controller, approach, opts, prog)
                     if opts.degree >= FACE_FROM_DEGREE and opts.margin_first is not None else (None, 0.0))
    stricter = tolerance < opts.solver_tolerance
    result = solve_program(prog, solver=opts.solver, settings=solver_settings(replace(opts, solver_tolerance=tolerance)),
                           retry_tolerances=(opts.solver_tolerance,) if stricter else (1e-7,),
                           build_started=start, margin_first=opts.margin_first, face=face,
                           useful_below=opts.unsafe_level if opts.stop_without_bound else None,
                           validate=lambda candidate: verify_certificate(candidate, FLOAT_ONLY, rng=rng),
                           rescue=lambda candidate: verify_certificate(candidate, rng=rng))
    outcome = result.outcome
    verify_s = outcome.validate_s
    if outcome.path is Path.NO_USEFUL_BOUND:
        return LocalBarrierResult(
            approach=approach, subsystem=subsystem.name, options=opts, status=CertificateStatus.NO_USEFUL_BOUND,
            reason=f"no useful bound at this degree: {outcome.reason} (lambda = {opts.unsafe_level:g}), so no "
                   f"certificate of degree {opts.degree} gives a bound below 1", build_s=result.build_time,
            solve_s=result.solve_time + pilot_s, verify_s=verify_s, solver=_solver_info(result, pilot_s))
    verification = outcome.verification
    if verification is None:  # no candidate reached the validator: it judges the point handed out
        t_verify = time.perf_counter()
        verification = verify_certificate(result, rng=rng)
        verify_s += time.perf_counter() - t_verify
    base = dict(approach=approach, subsystem=subsystem.name, options=opts, build_s=result.build_time,
                solve_s=result.solve_time + pilot_s, verify_s=verify_s, solver=_solver_info(result, pilot_s),
                verification=verification)
    if not verification.verified:
        condition = None
        if verification.status is CertificateStatus.INFEASIBLE and diagnose:
            condition = _first_infeasible(subsystem, estimator, controller, approach, opts, prog)
        reason = verification.reason + (f"; infeasible on its own: {condition}" if condition else "")
        return LocalBarrierResult(status=verification.status, reason=reason, infeasible_condition=condition,
                                  **base)
    return _verified(built, verification, opts, _implied_scalars(built, verification.decisions), base)


def _implied_scalars(built: BarrierProgram, decisions) -> dict:
    """``{"gamma", "psi", "rho"}``: the values of the program's scalars at ``decisions``."""
    return {name: float(expr.with_decisions(decisions).constant_term()) for name, expr in
            (("gamma", built.gamma), ("psi", built.psi), ("rho", built.rho))}


def _verified(built: BarrierProgram, verification, options, implied: dict, base: dict) -> LocalBarrierResult:
    """The verified result of a validated point: the barrier and the constants it implies (``implied``,
    :func:`_implied_scalars`), with a reason that says when ``gamma >= lambda`` leaves no useful bound."""
    constants = LocalConstants(implied["gamma"], options.unsafe_level, _decay(options), implied["rho"],
                               implied["psi"], options.alpha, built.input_energy)
    reason = verification.reason
    if constants.initial_level >= constants.unsafe_level:
        reason = "verified, but gamma >= lambda: no useful bound"
    return LocalBarrierResult(status=CertificateStatus.VERIFIED, reason=reason,
                              barrier=built.barrier.with_decisions(verification.decisions), constants=constants,
                              gram_margin=verification.min_margin(), **base)


FLOAT_ONLY = VerificationSettings(exact=False)  # the ladder's judge; the exact re-check only rescues (below)
FACE_FROM_DEGREE = 6  # from this degree on, a pilot solve two degrees lower proposes a face (see _pilot_face)
PILOT_THRESHOLD = 1e-4  # a pilot monomial is weak when its Gram diagonal is <= this * the block's largest


def _solver_info(result, pilot_s: float) -> dict:
    """The solver's report of ``result``: the point's solve, every solve of the strategy, the pilot."""
    from ..conic.memory import estimate_solver_memory

    info = result.output.to_dict()
    info["problem"] = dict(result.compiled.problem.describe(),
                           memory_estimate_bytes=estimate_solver_memory(result.compiled.problem))
    if result.outcome is not None:
        info["strategy"] = result.outcome.to_dict()
        info["solves"] = len(result.outcome.phases) + (1 if pilot_s else 0)
    if pilot_s:
        info["pilot_solve_s"] = pilot_s
    return info


def _pilot_face(sub, est, ctrl, approach, opts, full) -> tuple[dict | None, float]:
    """A face to try first at degree ``d >= FACE_FROM_DEGREE``: ``({block: kept indices}, pilot seconds)``.

    One solve at degree ``d - 2`` (no interior re-solve) finds the monomials whose Gram
    diagonal is negligible at its optimum (``<= PILOT_THRESHOLD`` of the block's largest: on the
    ACC vehicle those of degree 2 in the internal inputs ``w, wh``, whose coefficients carry
    ``tau^2``).  At degree ``d`` every basis monomial that is a multiple of a weak pilot
    monomial of degree >= 2 is dropped (:func:`netbarrier.sos.face.lift_face`) from the main Gram
    block of the same condition (dropping them from the multipliers too cost 3.5x in the ACC
    objective: their small entries matter).  Sound whatever it proposes: a face is a
    smaller basis, and the full basis is solved when no point of the face is accepted.  ``full``
    is the degree-``d`` program.
    """
    from ..sos.face import lift_face, weak_monomials

    pilot_opts = replace(opts, degree=opts.degree - 2)
    pilot = barrier_program(sub, est, ctrl, approach, pilot_opts).program
    solved = solve_program(pilot, solver=opts.solver, settings=solver_settings(opts), interior=False)
    if solved.outcome.output.x is None or not solved.status.has_solution:
        return None, solved.solve_time
    weak_by_condition = {}
    for con in pilot.sos_constraints:
        main = con.blocks[0]
        weak = weak_monomials(solved.gram(main), PILOT_THRESHOLD)
        if weak.size:
            weak_by_condition[con.name] = main.basis[weak]
    face = {}
    for con in full.sos_constraints:
        if con.name not in weak_by_condition:
            continue
        block = con.blocks[0]  # the main block only: the multipliers' small entries still matter
        drop = lift_face(weak_by_condition[con.name], block.basis)
        if drop.size and drop.size < block.order:
            face[block.name] = np.setdiff1d(np.arange(block.order), drop)
    return face or None, solved.solve_time


def _first_infeasible(sub, est, ctrl, approach, opts, prog) -> str | None:
    """The first condition infeasible on its own; else every condition whose removal restores feasibility."""
    names = _conditions(prog)
    for name in names:
        single = barrier_program(sub, est, ctrl, approach, opts, only=name).program
        if solve_program(single, solver=opts.solver, interior=False).status == SolverStatus.INFEASIBLE:
            return name
    culprits = []
    for name in names:
        rest = barrier_program(sub, est, ctrl, approach, opts, drop=name).program
        if solve_program(rest, solver=opts.solver, interior=False).status != SolverStatus.INFEASIBLE:
            culprits.append(name)
    return f"none alone; feasible without any one of {', '.join(culprits)}" if culprits else None


def revalidate_local_barrier(subsystem: Subsystem, estimator: Estimator, controller: Controller, approach: str,
                             options: CertificationOptions, decisions, claimed: dict | None, rng=0,
                             settings=None) -> LocalBarrierResult:
    """Re-validate a saved certificate against the model, without solving anything.

    The program is rebuilt from the model (``options.decay`` is the kappa~ it is rebuilt
    with); the saved decision vector (barrier, scalars and every Gram matrix) is checked by
    :func:`verify_certificate` (nothing is compiled: the validator reads the program and the
    point), and the claimed ``gamma``, ``psi`` and ``rho`` must be the ones the decisions
    imply (``claimed=None``: no claim to compare).  The constants of the result are always
    the ones the re-validated decisions imply.  ``settings`` are the validator's
    (:class:`~netbarrier.validate.verify.VerificationSettings`, default: its defaults).

    Parameters
    ----------
    subsystem, estimator, controller : Subsystem, Estimator, Controller
        The model's subsystem, estimator and controller the certificate claims to be for.
    approach : {"A", "B"}
        The approach of the certificate.
    options : CertificationOptions
        The model's options, with the certificate's kappa~ as ``decay``.
    decisions : array_like of float
        The saved decision vector.
    claimed : dict or None
        The saved ``gamma``, ``psi`` and ``rho``.
    rng : int or Generator, optional
        Seed of the validator's falsifier (default 0).
    settings : VerificationSettings, optional
        The validator's settings.
    """
    from ..sos import validation_result

    start = time.perf_counter()
    built = barrier_program(subsystem, estimator, controller, approach, options)
    prog = built.program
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
    implied = _implied_scalars(built, verification.decisions)
    wrong = [] if claimed is None else [f"{k} claimed {claimed[k]!r}, certificate gives {v!r}"
                                        for k, v in implied.items()
                                        if not np.isclose(claimed[k], v, rtol=1e-12, atol=0)]
    if wrong:
        return LocalBarrierResult(status=CertificateStatus.UNVERIFIED, reason="; ".join(wrong), **base)
    return _verified(built, verification, options, implied, base)
