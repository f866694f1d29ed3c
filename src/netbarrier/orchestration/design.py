"""The controller design job (SPEC 6.4): design, certify, simulate and compare with the published law.

:func:`design_controllers` designs one affine law per subsystem type against the validated network
tube (:func:`netbarrier.analysis.design.design_network`), then judges the published law and the
designed one the same way a user sees them: the validated tube bound (the number ``run`` prints),
the Monte Carlo frequency of the certified event and a witness (the lower side of the bracket,
SPEC 7.1).  :func:`certify_saved_law` recomputes the certificate of a law read from disk (nothing
on disk is believed).  Nothing here draws or writes files.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..enums import DomainMode
from ..theory.events import certified_event

__all__ = ["LawReport", "DesignReport", "judge_law", "design_controllers", "certify_saved_law"]


@dataclass(frozen=True, eq=False)
class LawReport:
    """One law of a network judged as a user sees it.

    Attributes
    ----------
    label : str
        ``"published"`` or ``"designed"`` (or the saved law's name).
    controller : str
        The controller's name in the model.
    laws : dict
        ``{type: (law text, ...)}``.
    gains : dict
        ``{type: {coefficient name: value}}`` for affine laws (first input first).
    score : TubeScore
        The validated network tube (functional truncation; inputs checked in ``U`` when
        ``input_bounds``).
    input_bounds : bool
        Whether the certificate includes ``u`` in ``U``.
    event : str
        The certified event's name.
    monte_carlo : MonteCarloResult or None
        The closed-loop runs (None when ``runs`` was 0).
    witness : Witness or None
        The witness of the certified event (None when not searched).
    recorded : Subsystem or None
        The subsystem of the instance whose first runs the Monte Carlo kept (for the figures).
    estimators : dict or None
        ``{type: (gain K as nested lists, ErrorContraction)}`` of the Luenberger estimator the law was
        judged with, each contraction recomputed exactly (None unless asked: the estimator was designed).
    """

    label: str
    controller: str
    laws: dict
    gains: dict
    score: object
    input_bounds: bool
    event: str
    monte_carlo: object = None
    witness: object = None
    recorded: object = None
    estimators: dict | None = None

    @property
    def verified(self) -> bool:
        """Whether the tube certificate validated (a bound exists)."""
        return self.score.verified

    @property
    def bound(self) -> float | None:
        """The validated failure bound of the network (None when not verified)."""
        return self.score.bound

    @property
    def frequency(self) -> float | None:
        """The Monte Carlo frequency of the certified event (None without runs)."""
        return None if self.monte_carlo is None else self.monte_carlo.events[self.event].frequency

    def to_dict(self) -> dict:
        """JSON-ready: label, laws, gains, the certificate (status, bound, theorem, c), the Monte Carlo
        frequency of the certified event and the witness (and, when reported, the estimator gains with
        their contraction certificates)."""
        ev = None if self.monte_carlo is None else self.monte_carlo.events[self.event].to_dict()
        out = {"label": self.label, "controller": self.controller, "laws": {k: list(v) for k, v in self.laws.items()},
               "gains": self.gains, "verified": self.verified, "bound": self.bound,
               "theorem": "tube, SPEC 2.4 + sound union (SPEC 4.2), "
                          f"{getattr(self.score.result, 'truncation', 'functional')} truncation",
               "radius": self.score.radius, "reason": self.score.reason, "input_bounds": self.input_bounds,
               "event": self.event, "monte_carlo": ev,
               "witness": None if self.witness is None else self.witness.to_dict()}
        if self.estimators is not None:
            out["estimators"] = {t: {"gain": gain, "contraction": c.to_dict()} for t, (gain, c) in self.estimators.items()}
        return out


@dataclass(frozen=True, eq=False)
class DesignReport:
    """The design job's result: the design record, the published and the designed law judged alike.

    Attributes
    ----------
    model : Model
        The model with the designed law added under ``designed.controller`` (and, when the estimator was
        designed, the designed estimator gains in place of the model's).
    domain : str
        The domain mode.
    design : NetworkDesign
        Per-type stages and the chosen laws.
    published : LawReport or None
        The model's law (None when the model has none).
    designed : LawReport
        The designed law.
    seconds : dict
        ``design``, ``judge`` and ``total``.
    """

    model: object
    domain: str
    design: object
    published: LawReport | None
    designed: LawReport
    seconds: dict

    def to_dict(self) -> dict:
        """JSON-ready: model, domain, both laws' reports, the design stages and the timings."""
        return {"model": self.model.name, "model_file": self.model.path, "domain": str(self.domain),
                "horizon": self.model.horizon, "instances": len(self.model.instances),
                "published": None if self.published is None else self.published.to_dict(),
                "designed": self.designed.to_dict(), "design": self.design.to_dict(), "seconds": dict(self.seconds)}


def _laws_and_gains(model, controller: str):
    from ..analysis.design import law_coefficients
    from ..models.systems import hat

    laws, gains = {}, {}
    for key in model.distinct_keys():
        if key[0] in laws:
            continue
        sub, _ = model.subsystem(*key)
        ctrl = model.controller_of(key[0], key[1], controller)
        laws[key[0]] = tuple(str(p) for p in ctrl.law)
        coeffs = law_coefficients(sub, ctrl)
        if coeffs is not None and len(coeffs):
            names = [hat(s) for s in sub.states] + [hat(w) for w in sub.internal_inputs] + ["1"]
            gains[key[0]] = {n: float(v) for n, v in zip(names, coeffs[0])}
    return laws, gains


def judge_law(model, controller: str, label: str, domain, input_bounds: bool = True, runs: int = 0,
              seed: int = 0, witness_seconds: float = 10.0, score=None, estimators: bool = False) -> LawReport:
    """The law ``controller`` of ``model`` judged as a user sees it (see :class:`LawReport`).

    Parameters
    ----------
    model : Model
        The model holding the law.
    controller : str
        Its name.
    label : str
        The report's label.
    domain : {"strict", "assumed"}
        The domain mode.
    input_bounds : bool
        Certify ``u`` in ``U`` too (always for a designed law).
    runs : int
        Monte Carlo runs and the witness's fresh runs (0: neither).
    seed : int
        Their seed.
    witness_seconds : float
        The witness search's time cap.
    score : TubeScore, optional
        A score computed already with the same options (default: computed here).
    estimators : bool
        Also report each type's estimator gain with its exact error-contraction certificate, recomputed
        here (default False: the report of a law whose estimator was not designed).
    """
    from ..analysis.design import score_network
    from ..analysis.simulate import simulate
    from ..analysis.witness import find_witness

    network = model.network(controller)
    if score is None:
        score = score_network(network, model.horizon, domain, samples=400, rng=1, input_bounds=input_bounds)
    score = _as_run_prints(score, network, model.horizon, domain, input_bounds)
    event = certified_event("A", domain, input_bounds)
    laws, gains = _laws_and_gains(model, controller)
    mc = witness = None
    middle = network.instances[len(network) // 2]
    if runs:
        mc = simulate(network, runs, model.horizon, rng=seed, initial=model.simulation.initial, progress=False,
                      record=middle.name)
        settings = _witness_settings(score, runs)
        witness = find_witness(network, model.horizon, event, runs=runs, rng=[seed, 7], max_seconds=witness_seconds,
                               **settings)
    return LawReport(label, controller, laws, gains, score, input_bounds, event.value, mc, witness, middle.subsystem,
                     _estimator_gains(model) if estimators else None)


def _estimator_gains(model) -> dict:
    """``{type: (K as nested lists, ErrorContraction)}`` of the first distinct subsystem of each type with a
    Luenberger estimator, the contraction recomputed exactly (:func:`~netbarrier.analysis.observer.observer_contraction`)."""
    from ..analysis.observer import observer_contraction

    out = {}
    for key in model.distinct_keys():
        sub, est = model.subsystem(*key)
        if key[0] not in out and est.gain is not None and not est.exact:
            out[key[0]] = (est.gain.tolist(), observer_contraction(sub, est.gain))
    return out


def _as_run_prints(score, network, horizon: int, domain, input_bounds: bool):
    """``score`` with the bound ``run`` prints for this law: the search judges with the local tube (fast), and
    ``run`` takes the smaller validated bound of the local and the network tube
    (:func:`~netbarrier.certificates.tube.best_network_tube`); so does the report of a law."""
    from dataclasses import replace

    from ..certificates.tube import best_network_tube
    from ..errors import ModelError

    try:
        best = best_network_tube(network, horizon, domain, input_bounds)
    except ModelError:
        return score
    if best.verified and (not score.verified or best.delta < score.bound):
        return replace(score, verified=True, bound=best.delta, reason=best.reason)
    return score


def _witness_settings(score, runs) -> dict:
    """One candidate only when the validated bound allows almost no failure in ``runs`` runs (the
    runner's rule, :func:`~netbarrier.orchestration.runner.witness_search_settings`)."""
    from .runner import HOPELESS_SEARCH

    if score.verified and runs * score.bound < HOPELESS_SEARCH:
        return {"budget": 0, "max_vertices": 1}
    return {}


def design_controllers(model, domain=None, published: str | None = None, runs: int | None = None,
                       seed: int | None = None, budget: int = 80, seconds_per_type: float = 55.0,
                       witness_seconds: float = 10.0, progress=None, lmi: bool = True,
                       estimator: bool = False) -> DesignReport:
    """Design one law per type of ``model`` against the validated tube and judge it beside the published law.

    Parameters
    ----------
    model : Model
        An affine-Gaussian model (ModelError otherwise: the tube's refusal).
    domain : {"strict", "assumed"}, optional
        Default: the model's.
    published : str, optional
        The model's law to compare with and seed from (default: the first of ``model.controllers()``,
        none when the model has no controller).
    runs, seed : int, optional
        Monte Carlo runs and seed of both judgements (default: the model's ``[simulation]``).
    budget : int
        Nelder-Mead evaluations per type.
    seconds_per_type : float
        Time cap of each type's design (the local stage gets what the convex stage left).
    witness_seconds : float
        Time cap of each witness search.
    progress : callable, optional
        ``progress(phase, message)``.
    lmi : bool
        Also judge the LMI design's law (SPEC 6.2; default True).
    estimator : bool
        Also design each type's Luenberger gain, certified stable (default False: the model's gain); the
        designed law is then judged with the designed gains and the published one with the model's.
    """
    from ..analysis.design import DESIGNED, design_network

    start = time.perf_counter()
    domain = DomainMode(domain or model.certificate.domain)
    if published is None and model.controllers():
        published = model.controllers()[0]
    runs = model.simulation.runs if runs is None else runs
    seed = model.simulation.seed if seed is None else seed
    design = design_network(model, published, domain, budget, seconds_per_type, progress=progress, lmi=lmi,
                            estimator=estimator)
    t = time.perf_counter()
    designed_model = model.with_controllers(DESIGNED, design.controllers)
    pub = None
    if published is not None:  # with the model's estimator
        pub = judge_law(designed_model, published, "published", domain, model.certificate.input_bounds, runs, seed,
                        witness_seconds, design.published, estimator)
    if estimator:  # the designed law with the designed estimator gains
        designed_model = designed_model.with_estimators(design.estimators)
    des = judge_law(designed_model, DESIGNED, "designed", domain, True, runs, seed, witness_seconds, design.final,
                    estimator)
    now = time.perf_counter()
    return DesignReport(designed_model, domain, design, pub, des,
                        {"design": t - start, "judge": now - t, "total": now - start})


def certify_saved_law(model, saved, domain=None, runs: int = 0, seed: int | None = None) -> LawReport:
    """Recompute from scratch the certificate of a law read from disk (``saved``, a
    :class:`~netbarrier.interfaces.controller_file.SavedController`-like object with ``name``,
    ``controllers`` and ``estimators``, the designed estimators, possibly empty) on ``model`` in
    ``domain`` (default: the model's), with ``u`` in ``U`` certified and each designed estimator's
    error contraction re-certified; ``runs`` Monte Carlo runs with ``seed`` (default: the model's)
    when asked."""
    domain = DomainMode(domain or model.certificate.domain)
    estimators = getattr(saved, "estimators", None) or {}
    with_law = model.with_estimators(estimators).with_controllers(saved.name, saved.controllers)
    seed = with_law.simulation.seed if seed is None else seed
    return judge_law(with_law, saved.name, saved.name, domain, True, runs, seed, estimators=bool(estimators))
