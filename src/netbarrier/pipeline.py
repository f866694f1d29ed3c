"""End-to-end certification of a model: local certificates per distinct subsystem, compositions,
published constants.  Orchestration only: the mathematics lives in the modules it calls.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from .certificates import BarrierOptions, synthesize_local_barrier
from .composition import Guarantee, compose_paper_max, compose_sound_union
from .convert import best_max_form
from .errors import ModelError
from .io.model_file import Model
from .spsf import SPSFResult, polynomial_spsf, quadratic_spsf

SOUND_EVENTS = {
    ("A", "strict"): "some vehicle enters its unsafe set, or some state or estimate leaves its state set, within T",
    ("A", "assumed"): "some subsystem enters its unsafe set within T, given that all states and estimates stay "
                      "in their state sets (not certified in assumed mode)",
    ("B", "strict"): "some subsystem enters its unsafe set, or some estimate leaves its state set, within T",
    ("B", "assumed"): "some subsystem enters its unsafe set within T, given that all estimates stay in their "
                      "state sets (not certified in assumed mode)",
}


@dataclass(frozen=True, eq=False)
class ApproachReport:
    approach: str
    controller: str
    locals: list = field(default_factory=list)      # (type, params, count, LocalBarrierResult)
    spsf: list = field(default_factory=list)        # (type, params, SPSFResult) for approach B
    guarantees: list = field(default_factory=list)  # Guarantee
    range_problems: list = field(default_factory=list)
    seconds: float = 0.0

    def any_verified(self) -> bool:
        return any(r.verified for *_, r in self.locals)


def kappa_grid(model: Model):
    """The model's kappa~ grid, or None when it gives a single value."""
    return model.certificate.kappa if isinstance(model.certificate.kappa, tuple) else None


def barrier_options(model: Model, domain: str | None = None, degree: int | None = None) -> BarrierOptions:
    c = model.certificate
    decay = c.kappa[0] if isinstance(c.kappa, tuple) else c.kappa
    return BarrierOptions(degree=degree or c.degree, multiplier_degree=c.multiplier_degree, decay=decay,
                          rho_bound=c.rho_bound, alpha=c.alpha, domain=domain or c.domain, horizon=model.horizon,
                          epsilon=c.epsilon, measurement_model=c.measurement_model, solver=c.solver)


def _local_job(inst, approach, opts, decays, horizon):
    """One distinct subsystem's certificates (a top-level function, so process pools can run it)."""
    result = synthesize_local_barrier(inst.subsystem, inst.estimator, inst.controller, approach, opts,
                                      decays=decays)
    spsf = None
    if approach == "B":
        candidates = [polynomial_spsf(inst.subsystem, inst.estimator, inst.controller, opts.epsilon, horizon,
                                      degree=2)]
        try:
            candidates.append(quadratic_spsf(inst.subsystem, inst.estimator, opts.epsilon, horizon))
        except ModelError as exc:  # not linear, or not Luenberger: the polynomial SPSF alone
            candidates.append(SPSFResult("unavailable", str(exc), opts.epsilon))
        verified = [c for c in candidates if c.status == "verified"]
        spsf = min(verified, key=lambda c: c.theta.value) if verified else candidates[0]
    return result, spsf


def certify_approach(model: Model, approach: str, domain: str | None = None, progress=None,
                     jobs: int = 1) -> ApproachReport:
    """Local certificates of every distinct subsystem, then the sound and the paper-max compositions.

    ``jobs > 1`` solves distinct subsystems in a process pool of that size.
    """
    if int(jobs) != jobs or jobs < 1:
        raise ModelError(f"jobs must be a positive integer, got {jobs!r}")
    start = time.perf_counter()
    controller = approach
    network = model.network(controller)
    opts = barrier_options(model, domain)
    problems = model.range_problems()
    first = {}
    for inst_name, type_name, params in model.instances:
        first.setdefault((type_name, params), network.instances[network.index(inst_name)])
    distinct = model.distinct_subsystems()
    args = [(first[(t, p)], approach, opts, kappa_grid(model), model.horizon) for t, p, _ in distinct]
    if jobs > 1 and len(args) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # "spawn": forking a process whose BLAS/solver threads are running can deadlock the children
        with ProcessPoolExecutor(max_workers=int(jobs), mp_context=multiprocessing.get_context("spawn")) as pool:
            outcomes = list(pool.map(_local_job, *zip(*args)))
    else:
        outcomes = [_local_job(*a) for a in args]
    locals_, spsfs = [], []
    for (type_name, params, count), (result, spsf) in zip(distinct, outcomes):
        locals_.append((type_name, params, count, result))
        if spsf is not None:
            spsfs.append((type_name, params, spsf))
        if progress is not None:
            progress.update(1)
    guarantees = [_sound(model, approach, opts, locals_, spsfs, problems), _paper_max(model, approach, locals_,
                                                                                      spsfs, network)]
    return ApproachReport(approach, controller, locals_, spsfs, guarantees, problems, time.perf_counter() - start)


def _sound(model, approach, opts, locals_, spsfs, problems) -> Guarantee:
    event = SOUND_EVENTS[(approach, opts.domain)]
    warnings = []
    if opts.domain == "assumed":
        warnings.append("assumed domain mode: leaving the state set is not certified; the bound holds only on "
                        "runs that stay in their domains")
    if problems:
        return Guarantee("sound-union", event, "refused", None, None, None, "union bound",
                         {"range_problems": problems},
                         tuple(warnings + [f"internal input set does not cover a neighbour: {p}" for p in problems]))
    failed = [(t, r) for t, _, _, r in locals_ if not r.verified]
    if failed:
        return Guarantee("sound-union", event, "unverified", None, None, None, "union bound",
                         {"unverified": [f"{t}: {r.status.value} ({r.reason})" for t, r in failed]},
                         tuple(warnings))
    thetas = None
    if approach == "B":
        thetas = []
        for (_, _, count, _), (_, _, spsf) in zip(locals_, spsfs):
            thetas.append((spsf.theta.value if spsf.status == "verified" else 1.0, count))
        if any(s.status != "verified" for *_, s in spsfs):
            warnings.append("an estimation-error certificate is missing: theta_i = 1 is used")
        warnings.append("theta assumes the estimator starts at the true state (|x(0) - xh(0)| = 0) and the "
                        "neighbours' estimation errors stay in their epsilon-boxes")
    g = compose_sound_union([(r.constants, count) for _, _, count, r in locals_], model.horizon, thetas, event)
    return Guarantee(g.semantics, g.event, g.status, g.delta, g.theta, g.safety_probability_lower_bound, g.theorem,
                     g.constants, tuple(warnings))


def _paper_max(model, approach, locals_, spsfs, network) -> Guarantee:
    by_type = {(t, p): r for t, p, _, r in locals_}
    if not all(r.verified for r in by_type.values()):
        return Guarantee("paper-max", "all subsystems unsafe at one time (product set)", "unverified", None, None,
                         None, "Theorems 5.2/5.3", {}, ())
    per_instance, forms = [], {}
    for key, r in by_type.items():
        c = r.constants
        if not 0 < c.decay_sum < 1:
            return Guarantee("paper-max", "all subsystems unsafe at one time (product set)", "not-applicable",
                             None, None, None, "Theorems 5.2/5.3", {"reason": "the max form needs kappa~ < 1"}, ())
        best = best_max_form(c.decay_sum, c.gain_sum, c.offset_sum, c.initial_level, c.unsafe_level,
                             model.horizon, max_gain=0.99 * c.alpha)
        forms[key] = best
    for name, type_name, params in model.instances:
        per_instance.append((by_type[(type_name, params)].constants, forms[(type_name, params)]))
    if any(f is None for _, f in per_instance):
        return Guarantee("paper-max", "all subsystems unsafe at one time (product set)", "small-gain-violated",
                         None, None, None, "Assumption 5.1", {"reason": "no p1, p2 keeps rho < alpha"}, ())
    index = {inst.name: k for k, inst in enumerate(network.instances)}
    edges = [(index[e.source], index[e.target]) for e in network.edges]
    g = compose_paper_max([c.initial_level for c, _ in per_instance], [c.unsafe_level for c, _ in per_instance],
                          [f[0].decay for _, f in per_instance], [f[0].offset for _, f in per_instance],
                          [f[0].gain for _, f in per_instance], [c.alpha for c, _ in per_instance], edges,
                          model.horizon)
    if approach == "B" and g.delta is not None:
        theta = _paper_max_theta(model, spsfs, edges)
        return Guarantee(g.semantics, g.event + " (+ theta: Theorem 3.8)", g.status, g.delta, theta,
                         max(0.0, 1 - g.delta - theta), g.theorem + " + Theorem 3.8", g.constants, g.warnings)
    return g


def _paper_max_theta(model, spsfs, edges) -> float:
    """theta of Proposition 5.5 from quadratic SPSFs (max form, best p1, p2 on a grid); 1 when unavailable."""
    from .composition import compose_paper_max_ssf
    from .convert import max_form

    by_type = {(t, p): s for t, p, s in spsfs}
    per_instance = [by_type[(t, p)] for _, t, p in model.instances]
    if not all(s.status == "verified" and s.matrix is not None for s in per_instance):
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
