"""End-to-end certification of a model: local certificates per distinct subsystem, compositions,
published constants.  Orchestration only: the mathematics lives in the modules it calls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..options import BARRIER_KINDS, CertificationOptions
from ..solvers import get_backend
from ..enums import Approach, CertificateKind, CertificateStatus, CompositionSemantics, DomainMode, GuaranteeStatus
from ..theory.composition import Guarantee, compose_paper_max, compose_sound_union
from ..theory.convert import best_max_form
from ..theory.events import Event, certified_event
from ..models.model import Model
from ..models.network import UNCOVERED_EDGE_RULE
from ..certificates.barrier import LocalBarrierResult
from .jobs import LocalOutcome, LocalProblem, ResultCache, RunStats, solve_local_problems
from .kinds import KINDS, LOCAL, NETWORK
from ..math.rounding import complement_down
from ..math.sets import Box
from ..errors import ModelError


@dataclass(frozen=True, eq=False)
class ApproachReport:
    """Everything certified for one approach: local results, SPSFs, guarantees and their cost.

    Attributes
    ----------
    approach : {"A", "B"}
        The approach.
    controller : str
        The name of the controller certified on every instance.
    locals : list of (str, tuple, int, LocalBarrierResult)
        ``(type, parameters, instance count, result)`` per distinct subsystem (the best kind).
    spsf : list of (str, tuple, SPSFResult)
        Approach B: the SPSF of each distinct subsystem.
    guarantees : list of Guarantee
        The sound-union and paper-max compositions.
    range_problems : list of str
        Edges whose ``W`` does not cover the neighbour's output (the sound composition is refused).
    seconds : float
        Wall time of the approach.
    stats : RunStats or None
        Distinct problems, cache hits, solves and jobs that raised.
    alternatives : list of dict
        Every certificate kind searched per subsystem, with its status and ``delta_i``.
    tube : NetworkTubeResult or None
        The network's tube certificates, when searched.
    """

    approach: str
    controller: str
    locals: list = field(default_factory=list)      # (type, params, count, LocalBarrierResult)
    spsf: list = field(default_factory=list)        # (type, params, SPSFResult) for approach B
    guarantees: list = field(default_factory=list)  # Guarantee
    range_problems: list = field(default_factory=list)
    seconds: float = 0.0
    stats: RunStats | None = None  # distinct problems, cache hits, solves, jobs that raised
    alternatives: list = field(default_factory=list)  # every kind searched per subsystem, with its delta_i
    tube: object = None  # the network's tube certificates (netbarrier.certificates.tube.NetworkTubeResult) when searched

    def any_verified(self) -> bool:
        """Whether at least one local certificate of this approach was verified."""
        return any(r.verified for *_, r in self.locals)

    def has_guarantee(self) -> bool:
        """Whether the sound guarantee of this approach is verified (a failure bound below 1)."""
        return self.guarantees[0].status is GuaranteeStatus.VERIFIED


def kappa_grid(model: Model):
    """The model's kappa~ grid, or None when it gives a single value."""
    return model.certificate.kappa if isinstance(model.certificate.kappa, tuple) else None


def barrier_options(model: Model, domain: DomainMode | None = None, degree: int | None = None,
                    kind: CertificateKind = CertificateKind.BARRIER) -> CertificationOptions:
    """The options of one barrier search that the model's ``[certificate]`` table prescribes.

    ``domain`` and ``degree`` override the model's when given; the options are narrowed to
    ``kind`` and to the first κ̃ of the model's grid (the grid itself is searched through
    :func:`local_problems`' ``decays``); ``horizon`` is the model's T.
    """
    changes = {name: value for name, value in (("domain", domain), ("degree", degree)) if value}
    return replace(model.certificate, **changes).for_search(kind=kind)


def local_problems(model: Model, approach: str, opts: CertificationOptions,
                   controller: str | None = None, network=None) -> list[LocalProblem]:
    """One :class:`LocalProblem` per distinct ``(type, parameters)`` of the model, with its instances.

    ``approach`` is ``"A"`` or ``"B"`` and ``opts`` the options of every search (approach B also
    takes its ε for the neighbours' deviation).  ``controller`` names the controller of every
    instance (default: the one named like the approach); ``network`` is the model's network with
    that controller when the caller has built it already (default None: built here).
    """
    network = network if network is not None else model.network(controller or approach)
    groups: dict = {}
    for name, type_name, params in model.instances:
        groups.setdefault((type_name, params), []).append(name)
    out = []
    for (type_name, params), names in groups.items():
        inst = network.instances[network.index(names[0])]
        deviation = neighbour_deviation(network, names, opts.epsilon) if approach == Approach.B else None
        decays = kappa_grid(model) if opts.kind == CertificateKind.BARRIER else None  # B_0..B_T need no kappa~
        out.append(LocalProblem(tuple(names), type_name, params, inst.subsystem, inst.estimator, inst.controller,
                                approach, opts, decays, model.horizon, deviation))
    return out


def refuse_oversized_programs(problems) -> None:
    """Raise :class:`~netbarrier.errors.ProblemTooLarge` (exit 2) before anything is built when the
    barrier program of one of the local ``problems`` would not fit in the memory budget.

    Each subsystem type's program size is estimated once from its polynomial maps
    (:func:`~netbarrier.certificates.barrier.estimate_program_size`, milliseconds); the budget is
    :func:`~netbarrier.conic.memory.memory_budget` (``--memory-budget`` or
    ``NETBARRIER_MEMORY_BUDGET``, else half the memory available).  The estimate counts the main
    Gram blocks only, a lower bound of the solve's memory, and applies to the Clarabel backend
    (whose dense KKT blocks it measures); the compiled program is checked again before each solve.
    """
    from ..certificates.barrier import estimate_program_size
    from ..conic.memory import format_bytes, memory_budget
    from ..errors import ProblemTooLarge

    budget, source = memory_budget()
    if budget is None:
        return
    seen = set()
    for p in problems:
        key = (p.type_name, p.approach, p.options.kind)
        if key in seen or p.options.solver != "clarabel":
            continue
        seen.add(key)
        size = estimate_program_size(p.subsystem, p.estimator, p.controller, p.approach, p.options)
        if size.memory_bytes > budget:
            raise ProblemTooLarge(
                f"certificate.degree = {p.options.degree}: the {p.options.kind} program of type {p.type_name!r} "
                f"(approach {p.approach}) needs at least {format_bytes(size.memory_bytes)} of memory ("
                f"{size.blocks} Gram block(s) of order {size.gram_order}: degree {size.degree} in "
                f"{size.variables} variables), more than the budget of {format_bytes(budget)} ({source}); "
                f"lower certificate.degree or raise the budget (--memory-budget)")


def neighbour_deviation(network, names, epsilon: float) -> Box | None:
    """The box of ``w - wh = h1(x_j) - h1(xh_j)`` per internal input, over every edge of ``network`` into ``names``.

    Each neighbour's estimation error is at most ``epsilon`` (the event the SPSFs bound), so the
    deviation lies in :func:`netbarrier.certificates.spsf.deviation_bounds` of the feeding output; an unfed
    input has ``w = wh = w0`` and no deviation (SPEC 4.2).
    """
    from ..certificates.spsf import deviation_bounds

    sub = network.instances[network.index(names[0])].subsystem
    if not sub.internal_inputs:
        return None
    lower, upper = np.zeros(len(sub.internal_inputs)), np.zeros(len(sub.internal_inputs))
    wiring = network.wiring()
    fed = wiring.edges_into([network.index(name) for name in names])  # one bound per (source class, output, input)
    kinds = np.unique(np.stack([wiring.classes[wiring.source[fed]], wiring.output[fed], wiring.input[fed]], axis=1),
                      axis=0)
    seen = {}
    for cls, output, j in kinds.tolist():
        if (cls, output) not in seen:
            source = network.instances[int(wiring.representatives[cls])].subsystem
            seen[(cls, output)] = deviation_bounds(source, epsilon, output)
        lo, hi = seen[(cls, output)]
        lower[j], upper[j] = min(lower[j], lo), max(upper[j], hi)
    return Box(tuple(sub.internal_inputs), lower, upper)


SYNTHESIZED = "synthesized"


def synthesize_controllers(model: Model, domain: str | None = None, budget: int = 20,
                           progress=None) -> tuple[Model, list[dict]]:
    """An LMI design refined by certified search for every distinct subsystem (SPEC 6.2, 6.3).

    The LMIs are posed in the model's domain mode and, when that is infeasible, in "assumed" mode
    (a design only: the refinement and the final certificate use the model's mode).  Returns the
    model with a controller named ``"synthesized"`` on every type, and one record per distinct
    subsystem; a subsystem whose design fails keeps no controller and the model is returned as is.
    ``domain`` overrides the model's domain mode, ``budget`` is the refinement's number of
    certified evaluations per subsystem (default 20) and ``progress`` (a tqdm-like object with
    ``update``, or None) advances once per subsystem.
    """
    from ..analysis.refinement import refine_controller
    from ..analysis.synthesis import design_controller

    opts = replace(barrier_options(model, domain), input_bounds=True)
    design = replace(model.certificate, domain=opts.domain)  # its kappa grid, or synthesis_kappa
    records, designed = [], {}
    for type_name, params, _ in model.distinct_subsystems():
        sub, est = model.subsystem(type_name, params)
        record = {"type": type_name, "parameters": dict(params)}
        attempts = design_controller(sub, est, design)
        record["lmi"] = [dict(result.to_dict(), domain=mode) for mode, result in attempts]
        lmi = attempts[-1][1]
        if lmi.verified:
            refined = refine_controller(sub, est, lmi.controller, Approach.A, opts, budget=budget)
            record["refinement"] = refined.to_dict()
            designed[(type_name, params)] = replace(refined.controller, synthesized=True)
        records.append(record)
        if progress is not None:
            progress.update(1)
    if len(designed) < len(model.distinct_subsystems()):
        return model, records
    return model.with_controllers(SYNTHESIZED, designed), records


def certify_approach(model: Model, approach: str, domain: str | None = None, progress=None, jobs: int = 1,
                     cluster: str | None = None, cache: ResultCache | None = None,
                     controller: str | None = None, network=None) -> ApproachReport:
    """Local certificates of every distinct subsystem, then the sound and the paper-max compositions.

    Distinct problems are solved once (:func:`netbarrier.orchestration.jobs.solve_local_problems`): serially,
    in a process pool of ``jobs`` workers, or on the Dask scheduler at ``cluster``, reading and
    writing ``cache`` when given.  ``controller`` names the controller (default: the approach's
    name); the synthesized controller is certified with the input conditions on.

    ``model`` is the parsed model, ``approach`` ``"A"`` or ``"B"``, ``domain`` overrides the
    model's domain mode, and ``progress`` (a tqdm-like object, or None) advances once per solved
    problem.  ``network`` is ``model.network(controller)`` when the caller has built it already
    (default None: built here); it serves the local problems, the tube and the paper-max gains.
    """
    start = time.perf_counter()
    controller = controller or approach
    network = network if network is not None else model.network(controller)
    opts = barrier_options(model, domain)
    if any(inst.controller.synthesized for inst in network.instances):
        opts = replace(opts, input_bounds=True)  # a designed law is certified to stay in U
    automatic = model.certificate.automatic_kinds
    asked = [KINDS[k] for k in KINDS if k in model.certificate.kinds]  # in the table's order
    tube = None
    for kind in (k for k in asked if k.scope == NETWORK):  # the network kinds may make the local ones moot
        tube = _network_tube(model, network, opts, approach, kind, automatic)
    skipped = _skip_reason(opts, tube, start)
    searches, outcomes = [], {}  # (kind, problems searched); {(kind, problem index): outcome} of those not searched
    costs = {}  # the kinds' estimates, once per type where they read only the type's sizes
    for kind in (k for k in asked if k.scope == LOCAL):
        if approach not in kind.approaches:
            continue
        mine = local_problems(model, approach, opts.for_search(kind=kind.kind), controller, network)
        searched = []
        too_costly = None if skipped else _over_budget(kind, mine, automatic, opts, start, costs, jobs)
        for g, problem in enumerate(mine):
            why = skipped or kind.obstacle(problem) or too_costly
            if why is None:
                searched.append(_within_time_budget(problem, opts, start))
                continue
            if not automatic and skipped is None:
                raise ModelError(f"certificate.kinds: the {kind.kind.value} kind does not apply to type "
                                 f"{problem.type_name!r}: {why}")
            outcomes[(kind.kind, g)] = LocalOutcome(_not_searched(problem, why), None)
        searches.append((kind.kind, mine, searched))
    problems = searches[0][1] if searches else local_problems(model, approach, opts, controller, network)
    if not searches:  # only network kinds were asked for: the local kinds say why nothing was searched
        why = skipped or "no local certificate kind requested: certificate.kinds names only the tube"
        searches.append((CertificateKind.BARRIER, problems, []))
        for g, problem in enumerate(problems):
            outcomes[(CertificateKind.BARRIER, g)] = LocalOutcome(_not_searched(problem, why), None)
    queue = [p for _, _, searched in searches for p in searched]
    for solver in sorted({p.options.solver for p in queue if p.options.kind in BARRIER_KINDS}):
        get_backend(solver)  # a solver that is not installed stops the run here (the machine: exit 4)
    refuse_oversized_programs([p for p in queue if p.options.kind in BARRIER_KINDS])
    if queue and hasattr(progress, "expect"):  # a first estimate, before any problem is done
        progress.expect(sum(_cost(KINDS[p.options.kind], p, costs).seconds for p in queue)
                        / max(1, min(jobs, len(queue))))
    solved, stats = solve_local_problems(queue, jobs, cluster, cache, progress)
    answers = iter(solved)
    kinds, per_kind = [], []
    for kind, mine, searched in searches:
        kinds.append(kind)
        per_kind.append([outcomes[(kind, g)] if (kind, g) in outcomes else next(answers) for g in range(len(mine))])
    locals_, spsfs, alternatives = [], [], []
    for g, problem in enumerate(problems):
        candidates = [(kind, per_kind[k][g]) for k, kind in enumerate(kinds)]
        alternatives += [{"type": problem.type_name, "parameters": dict(problem.parameters), "kind": kind,
                          "subsystem": o.result.subsystem, "status": o.result.status.value, "reason": o.result.reason,
                          "seconds": o.result.build_s + o.result.solve_s + o.result.verify_s,
                          "delta_i": o.result.delta().value if o.result.verified else None,
                          "hints": getattr(o.result, "hints", ())}
                         for kind, o in candidates]
        verified = [o for _, o in candidates if o.result.verified]
        best = min(verified, key=lambda o: o.result.delta().value) if verified else candidates[0][1]
        locals_.append((problem.type_name, problem.parameters, len(problem.instances), best.result))
        if best.spsf is not None:
            spsfs.append((problem.type_name, problem.parameters, best.spsf))
    range_problems = model.range_problems()
    sound = _sound(model, approach, opts, problems, locals_, spsfs, range_problems)
    if tube is not None:
        sound = _best_of(sound, tube, certified_event(approach, opts.domain, opts.input_bounds, opts.reach))
    guarantees = [sound, replace(_paper_max(model, approach, locals_, spsfs, network), event_id=Event.ALL_UNSAFE.value)]
    return ApproachReport(approach, controller, locals_, spsfs, guarantees, range_problems,
                          time.perf_counter() - start, stats, alternatives, tube)


AUTOMATIC_BUDGET_S = 600.0
"""The automatic choice (SPEC 2.6, no ``certificate.kinds``) skips a kind whose estimated cost on the model
(:meth:`~netbarrier.orchestration.kinds.Kind.cost`, summed over the distinct subsystems) exceeds this many
seconds, or ``time_budget_s`` when it is set; a kind named in ``certificate.kinds`` runs whatever its cost."""


def _network_tube(model: Model, network, opts, approach, kind, automatic: bool):
    """The network kind ``kind`` (the tube) of ``network``: searched, or unavailable with the reason when the
    automatic choice finds it too costly; a tube named alone that does not apply is refused (exit 2)."""
    from ..certificates.tube import unavailable_network_tube

    from ..certificates.tube import estimated_seconds

    if opts.reach is not None:
        tube = unavailable_network_tube(model.horizon, model.certificate.domain, (
            "the tube bounds safety only, not a reach-avoid target (SPEC 2.7: the grid does)"))
        if not automatic and tuple(model.certificate.kinds) == (kind.kind,):
            raise ModelError('certificate.kinds = ["tube"]: the tube bounds safety only, not the reach-avoid '
                             'target of this model; name "grid" or leave certificate.kinds out')
        return tube
    seconds = min(estimated_seconds(network, model.horizon))  # the cheaper computation, at least, must fit
    if automatic and seconds > AUTOMATIC_BUDGET_S:  # it runs first: time_budget_s is spent after it
        return unavailable_network_tube(model.horizon, model.certificate.domain, (
            f"skipped by the automatic choice: its estimated cost, {seconds:.0f} s "
            f"({len(model.distinct_subsystems())} distinct subsystems), is above {AUTOMATIC_BUDGET_S:g} s (name it "
            f"in certificate.kinds to run it anyway)"))
    tube = network_tube(network, model.horizon, opts, approach, AUTOMATIC_BUDGET_S if automatic else None)
    if tube.status == CertificateStatus.UNAVAILABLE and tuple(model.certificate.kinds) == (kind.kind,) \
            and not automatic:  # named alone: nothing else would certify
        raise ModelError(f"certificate.kinds = [\"tube\"]: {tube.reason.replace('skipped, ', '', 1)}; name "
                         f"another kind (barrier, time-varying, grid) or leave certificate.kinds out")
    return tube


def _over_budget(kind, problems, automatic: bool, opts, start: float, costs: dict, jobs: int) -> str | None:
    """Why the automatic choice does not search ``problems`` (one kind's, one per distinct subsystem) with
    ``kind``: the largest estimated memory above the budget, or the estimated seconds of them all (over ``jobs``
    workers) above :data:`AUTOMATIC_BUDGET_S` or what is left of ``time_budget_s``; else None.  A kind named in
    ``certificate.kinds`` is never skipped for its estimate (the barrier's memory is refused before the build by
    :func:`refuse_oversized_programs`)."""
    if not automatic or not problems:
        return None
    from ..conic.memory import format_bytes, memory_budget

    estimates = [_cost(kind, p, costs) for p in problems]
    memory, _ = memory_budget()
    largest = max(c.bytes for c in estimates)
    if memory is not None and largest > memory:
        return (f"skipped by the automatic choice: it would need about {format_bytes(largest)} of memory, more "
                f"than the budget of {format_bytes(memory)}")
    seconds = sum(c.seconds for c in estimates) / max(1, min(jobs, len(problems)))
    left = AUTOMATIC_BUDGET_S if opts.time_budget_s is None else opts.time_budget_s - (time.perf_counter() - start)
    if seconds > left:
        return (f"skipped by the automatic choice: its estimated cost on {len(problems)} distinct subsystems, "
                f"{seconds:.3g} s, is above the {left:.3g} s left of the budget")
    return None


def _cost(kind, problem: LocalProblem, memo: dict):
    """``kind.cost(problem)``; a barrier kind's is estimated once per type and approach in ``memo`` (it reads the
    type's dimensions and degrees, not its parameter values), a grid's per problem (its cells follow the noise)."""
    if kind.kind not in BARRIER_KINDS:
        return kind.cost(problem)
    key = (kind.kind, problem.type_name, problem.approach)
    if key not in memo:
        memo[key] = kind.cost(problem)
    return memo[key]


def _within_time_budget(problem: LocalProblem, opts, start: float) -> LocalProblem:
    """``problem`` with what is left of ``time_budget_s`` (when set) as the time budget of its own search
    (the grid reads it: no refinement starts that would end after it)."""
    if opts.time_budget_s is None:
        return problem
    left = max(opts.time_budget_s - (time.perf_counter() - start), 1e-9)
    own = problem.options.grid_time_budget_s
    return replace(problem, options=replace(problem.options, grid_time_budget_s=left if own is None else min(own, left)))


def _not_searched(problem: LocalProblem, reason: str):
    """The result of a local ``problem`` that is not searched: ``unavailable``, with the ``reason``."""
    if problem.options.kind == CertificateKind.GRID:
        from ..certificates.grid import grid_unavailable

        return grid_unavailable(problem.subsystem.name, problem.options, reason)
    return LocalBarrierResult(problem.approach, problem.subsystem.name, CertificateStatus.UNAVAILABLE, reason,
                              problem.options)


def _skip_reason(opts: CertificationOptions, tube, start: float) -> str | None:
    """Why the local kinds are not searched after the tube: its validated bound already meets
    ``target_failure``, or ``time_budget_s`` is spent; None: search them."""
    if opts.target_failure is not None and tube is not None and tube.verified and tube.delta <= opts.target_failure:
        return (f"skipped: the tube's validated bound {tube.delta:.3g} already meets certificate.target_failure = "
                f"{opts.target_failure:g}")
    if opts.time_budget_s is not None and time.perf_counter() - start > opts.time_budget_s:
        return f"skipped for time: certificate.time_budget_s = {opts.time_budget_s:g} s was spent by the tube"
    return None


def network_tube(network, horizon: int, opts, approach: str = "A", budget_s: float | None = None):
    """Tube certificates of the whole network (SPEC 2.4, :mod:`netbarrier.certificates.tube`): the local tubes
    (functional truncation where the closed loops are affine with Gaussian noise, per-sample boxes
    otherwise) and the network tube (the whole network as one affine system), the smaller validated
    bound wins (:func:`~netbarrier.certificates.tube.best_network_tube`).

    ``network`` carries the controllers, ``horizon`` is T and ``opts`` the
    :class:`~netbarrier.options.CertificationOptions` whose domain mode and input conditions apply.
    ``approach`` names the event bounded (approach B: estimate exits only; the local tubes bound approach
    A's, which contains it).  A model the kind does not apply to (a moment-table noise has no tail
    formula) gets an ``unavailable`` result whose one-line reason says why: the kind is skipped, not a crash.
    ``budget_s`` (the automatic choice's) lets the more expensive of the two tube computations run only when its
    estimate fits (see :func:`~netbarrier.certificates.tube.best_network_tube`).
    """
    from ..certificates.tube import best_network_tube

    return best_network_tube(network, horizon, opts.domain, opts.input_bounds, approach, opts.target_failure,
                             budget_s)


def _best_of(sound: Guarantee, tube, event) -> Guarantee:
    """The sound guarantee with the smaller verified bound: the union of the local barriers, or the
    network's tube (both bound the same event; a tube is used for every subsystem or for none,
    because its tightened internal-input sets hold only while every neighbour stays in its tube)."""
    if not tube.verified:
        sound = replace(sound, warnings=sound.warnings + (f"tube: {tube.reason}",))
        if sound.status == GuaranteeStatus.UNVERIFIED:  # the tube's reason, before the kinds not searched
            lines = sound.constants.get("unverified", [])
            searched = [line for line in lines if f"{CertificateStatus.UNAVAILABLE.value} (" not in line]
            sound = replace(sound, constants=dict(sound.constants, unverified=[f"tube: {tube.reason}", *searched]))
        return sound
    if tube.delta >= 1:  # validated, but no use: it is the verdict when the local kinds gave nothing better
        if sound.status == GuaranteeStatus.VERIFIED:
            return sound
        why = f"tube: its validated bound is {tube.delta:.6g} ({tube.reason})"
        searched = [line for key in ("no_useful_bound", "unverified") for line in sound.constants.get(key, ())
                    if f"{CertificateStatus.UNAVAILABLE.value} (" not in line]  # kinds not searched say nothing
        return replace(sound, status=GuaranteeStatus.NO_USEFUL_BOUND, constants={"no_useful_bound": [why, *searched]})
    if sound.status == GuaranteeStatus.VERIFIED and sound.failure_bound <= tube.delta:
        return sound
    constants = {"kind": "tube", "tube": tube.to_dict(), "barrier_union": sound.to_dict()}
    return Guarantee(CompositionSemantics.SOUND_UNION, event.description, GuaranteeStatus.VERIFIED, tube.delta, None, complement_down(tube.delta),
                     f"tube certificates (SPEC 2.4, {tube.truncation} truncation): union of the noise-tail events",
                     constants, sound.warnings, event.value)


def _sound(model, approach, opts, local, locals_, spsfs, problems) -> Guarantee:
    event = certified_event(approach, opts.domain, opts.input_bounds, opts.reach)
    warnings = []
    if opts.domain == DomainMode.ASSUMED and opts.reach is None:
        warnings.append("assumed domain mode: leaving the state set is not certified; the bound is on the "
                        "failure happening before any exit (not a conditional probability)")
    base = dict(event_id=event.value)
    if problems:
        return Guarantee(CompositionSemantics.SOUND_UNION, event.description, GuaranteeStatus.REFUSED, None, None, None, "union bound",
                         {"range_problems": problems},
                         tuple(warnings + [f"{p} ({UNCOVERED_EDGE_RULE})" for p in problems]),
                         **base)
    failed = [(p, r) for p, (*_, r) in zip(local, locals_) if not r.verified]
    if failed:
        useless = all(r.status == CertificateStatus.NO_USEFUL_BOUND for _, r in failed)  # a local delta_i >= 1: so is the sum
        return Guarantee(CompositionSemantics.SOUND_UNION, event.description, GuaranteeStatus.NO_USEFUL_BOUND if useless else GuaranteeStatus.UNVERIFIED, None,
                         None, None, "union bound",
                         {"no_useful_bound" if useless else "unverified":
                          [f"{p.label}: {r.status.value} ({r.reason})" for p, r in failed]},
                         tuple(warnings), **base)
    thetas = None
    if approach == Approach.B:
        thetas = []
        for (_, _, count, _), (_, _, spsf) in zip(locals_, spsfs):
            thetas.append((spsf.theta.value if spsf.status == CertificateStatus.VERIFIED else 1.0, count))
        for _, _, spsf in spsfs:
            if spsf.status != CertificateStatus.VERIFIED:
                warnings.append(f"no estimation-error bound: theta_i = 1 ({spsf.reason})")
        warnings.append("delta is the barrier component only; the bound on the event is delta + theta "
                        "(Theorem 3.8), theta from I0 and the neighbours' output deviations (SPEC 4.2)")
    g = compose_sound_union([(r.constants, count) for _, _, count, r in locals_], model.horizon, thetas,
                            event.description)
    return replace(g, theorem=_union_theorem(g.theorem, locals_), warnings=tuple(dict.fromkeys(warnings)), **base)


def _union_theorem(theorem: str, locals_) -> str:
    """The sound union's theorem text naming the kinds of the local bounds it sums (grid: SPEC 2.5)."""
    kinds = {}
    for type_name, _, _, r in locals_:
        kinds.setdefault(CertificateKind.parse(r.options.kind, "kind"), []).append(type_name)
    if set(kinds) <= set(BARRIER_KINDS):
        return theorem
    parts = [f"grid bounds, SPEC 2.5 ({len(v)} distinct subsystem{'s' if len(v) > 1 else ''})"
             if k == CertificateKind.GRID else
             f"{k.value} c-martingale bounds ({len(v)} distinct subsystem{'s' if len(v) > 1 else ''})"
             for k, v in kinds.items()]
    return theorem.replace("union bound over local c-martingale bounds", "union bound over local " + " and ".join(parts))


def check_contradictions(guarantees, monte_carlo, confidence: float = 0.999) -> tuple[list, list[dict]]:
    """Compare every verified sound guarantee with the Monte Carlo frequency of its own event.

    A verified bound below the one-sided ``confidence`` Clopper-Pearson lower bound of the
    observed frequency is contradicted: its status becomes ``contradicted`` and it hands out
    no number (a bug or a violated assumption, never a guarantee).  Returns the guarantees and
    one record per comparison.  ``monte_carlo`` is the
    :class:`~netbarrier.analysis.simulate.MonteCarloResult` of the same controller.
    """
    from ..analysis.simulate import clopper_pearson_interval

    out, records = [], []
    for g in guarantees:
        if g.semantics != CompositionSemantics.SOUND_UNION or g.status != GuaranteeStatus.VERIFIED or g.event_id not in monte_carlo.events:
            out.append(g)
            continue
        freq = monte_carlo.events[g.event_id]
        lower, _ = clopper_pearson_interval(freq.count, freq.runs, 1 - 2 * (1 - confidence))
        contradicted = lower > g.failure_bound
        records.append({"semantics": g.semantics, "event": g.event_id, "bound": g.failure_bound,
                        "frequency": freq.frequency, "clopper_pearson_lower_99_9": lower,
                        "contradicted": contradicted})
        if contradicted:
            g = replace(g, status=GuaranteeStatus.CONTRADICTED, safety_probability_lower_bound=None, warnings=g.warnings + (
                f"CONTRADICTED: the Monte Carlo frequency {freq.frequency:.4g} of this event ({freq.count} of "
                f"{freq.runs} runs, 99.9 % lower bound {lower:.4g}) exceeds the bound {g.failure_bound:.4g}",))
        out.append(g)
    return out, records


def _paper_max(model, approach, locals_, spsfs, network) -> Guarantee:
    """Theorems 5.2/5.3.  Max forms minimise each local bound; when that breaks the small-gain
    condition, they are re-chosen with ``rho < alpha`` (every gain below 1) before giving up."""
    by_type = {(t, p): r for t, p, _, r in locals_}
    event = Event.ALL_UNSAFE.description
    if not all(r.verified for r in by_type.values()):
        useless = all(r.verified or r.status == CertificateStatus.NO_USEFUL_BOUND for r in by_type.values())
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NO_USEFUL_BOUND if useless else GuaranteeStatus.UNVERIFIED, None, None, None,
                         "Theorems 5.2/5.3", {}, ())
    if not all(r.options.kind == CertificateKind.BARRIER for r in by_type.values()):
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NOT_APPLICABLE, None, None, None, "Theorems 5.2/5.3",
                         {"reason": "the paper's composition needs a static barrier for every subsystem"}, ())
    if not all(r.constants.alpha > 0 for r in by_type.values()):
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NOT_APPLICABLE, None, None, None, "Theorems 5.2/5.3",
                         {"reason": "the gains rho/alpha need alpha > 0 (certificate.alpha; the sound union "
                                    "needs only B >= 0)"}, ())
    if not all(0 < r.constants.decay_sum < 1 for r in by_type.values()):
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NOT_APPLICABLE, None, None, None, "Theorems 5.2/5.3",
                         {"reason": "the max form needs kappa~ < 1"}, ())
    wiring = network.wiring()
    edges = np.stack([wiring.source, wiring.target], axis=1)  # (j, i): j feeds i
    g = None
    for capped in (False, True):
        forms = {}
        for key, r in by_type.items():
            c = r.constants
            forms[key] = best_max_form(c.decay_sum, c.gain_sum, c.offset_sum, c.initial_level, c.unsafe_level,
                                       model.horizon, max_gain=0.99 * c.alpha if capped else None)
        if any(f is None for f in forms.values()):
            break
        per_instance = [(by_type[(t, p)].constants, forms[(t, p)][0]) for _, t, p in model.instances]
        attempt = compose_paper_max([c.initial_level for c, _ in per_instance],
                                    [c.unsafe_level for c, _ in per_instance], [f.decay for _, f in per_instance],
                                    [f.offset for _, f in per_instance], [f.gain for _, f in per_instance],
                                    [c.alpha for c, _ in per_instance], edges, model.horizon)
        if g is None or (attempt.status != GuaranteeStatus.SMALL_GAIN_VIOLATED and (
                g.delta is None or (attempt.delta is not None and attempt.delta < g.delta))):
            g = attempt  # the capped forms (every gain below 1) can also keep the scalings in range
        if g.status == GuaranteeStatus.COMPUTED_UNSOUND:
            break
    if g is None:
        return Guarantee(CompositionSemantics.PAPER_MAX, event, GuaranteeStatus.NOT_APPLICABLE, None, None, None, "Theorems 5.2/5.3",
                         {"reason": "no p1, p2 gives a max form with kappa < 1"}, ())
    if g.status == GuaranteeStatus.SMALL_GAIN_VIOLATED:
        cycle = [network.instances[k].name for k in g.constants["cycle"]]
        return replace(g, constants=dict(g.constants, cycle=cycle),
                       warnings=g.warnings + (f"small-gain violated on the cycle {' -> '.join(cycle + cycle[:1])} "
                                              f"(cycle gain {g.constants['max_cycle_gain']:.4g} >= 1)",))
    if approach == Approach.B and g.delta is not None:
        theta = _paper_max_theta(model, spsfs, edges)
        return Guarantee(g.semantics, g.event + " (+ theta: Theorem 3.8)", g.status, g.delta, theta,
                         complement_down(g.delta, theta), g.theorem + " + Theorem 3.8", g.constants, g.warnings)
    return g


def _paper_max_theta(model, spsfs, edges) -> float:
    """theta of Proposition 5.5 from quadratic SPSFs (max form, best p1, p2 on a grid); 1 when unavailable."""
    from ..theory.composition import compose_paper_max_ssf
    from ..theory.convert import max_form

    by_type = {(t, p): s for t, p, s in spsfs}
    per_instance = [by_type[(t, p)] for _, t, p in model.instances]
    if not all(s.status == CertificateStatus.VERIFIED and s.matrix is not None for s in per_instance):
        return 1.0
    best = 1.0
    for p1 in (0.1, 0.3, 0.5, 0.7, 0.9):
        for p2 in (0.1, 1.0, 10.0):
            forms = [max_form(s.mu, s.varrho, s.c, p1, p2) if 0 < s.mu < 1 else None for s in per_instance]
            if any(f is None or f.decay >= 1 for f in forms):
                continue
            g = compose_paper_max_ssf([s.eps_phi for s in per_instance], [f.decay for f in forms],
                                      [f.gain for f in forms], [f.offset for f in forms], edges,
                                      model.certificate.epsilon ** 2, 0.0, model.horizon)
            if g.theta is not None:
                best = min(best, g.theta)
    return best
