"""What a run found, as typed frozen records: :class:`RunResult` and the records it is made of.

:func:`netbarrier.orchestration.runner.run` returns a :class:`RunResult`; the interfaces render
``report.md``, ``report.html``, ``summary.json`` and the figures from it
(:func:`netbarrier.interfaces.outputs.write_outputs`).  There is one serialisation:
:meth:`RunResult.to_dict` / :meth:`RunResult.to_json` (``summary.json`` is ``to_json()``,
``netbarrier run --json`` prints ``to_json(indent=None)``) and its inverse
:meth:`RunResult.from_dict` / :meth:`RunResult.from_json`, with ``from_json(r.to_json()) == r``.

==============================  ==============================================================
record                          what it holds (its ``summary.json`` entry)
==============================  ==============================================================
:class:`RunGuarantee`           a composed :class:`~netbarrier.theory.composition.Guarantee`
                                with its approach, witness and bracket (``guarantees``)
:class:`LocalCertificate`       the local certificate of one distinct subsystem (``subsystems``)
:class:`EstimationErrorBound`   approach B's SPSF of one distinct subsystem (``subsystems``)
:class:`MonteCarloSummary`      per controller: the runs, each event's
                                :class:`~netbarrier.analysis.simulate.EventFrequency` and the
                                :class:`ContradictionCheck` records (``monte_carlo``)
:class:`WitnessRecord`          the lower side of a bracket, with :class:`WitnessPointRecord`
                                and :class:`WitnessSearch` (``guarantees[].witness``)
:class:`PublishedCheck`         the paper's printed numbers, with two
                                :class:`~netbarrier.theory.bounds.Bound` (``published``)
:class:`PhaseTimings`           seconds per phase (``timings``)
:class:`SynthesisRecord`        one synthesized controller (``synthesis``)
==============================  ==============================================================

The per-approach statistics of the local problems (``local_problems``) are the jobs layer's
:class:`~netbarrier.orchestration.jobs.RunStats`.  Statuses, approaches, semantics, kinds and
domain modes are members of the enums of :mod:`netbarrier.enums` (they serialise as their
strings).  A :class:`RunResult` also carries what the run computed but does not serialise (the
model, the approach reports with the barrier polynomials, the Monte Carlo trajectories, the
networks, the figures drawn): these runtime fields are empty after :meth:`RunResult.from_json`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace

from ..enums import Approach, CertificateKind, CertificateStatus, CompositionSemantics, DomainMode, GuaranteeStatus
from ..errors import ModelError
from ..theory.bounds import Bound
from ..theory.composition import Guarantee
from ..theory.events import Event
from ..analysis.simulate import EventFrequency
from .jobs import RunStats

MEANING = {
    CompositionSemantics.SOUND_UNION:
        "a lower bound on the probability that its event does not happen within the horizon: for safety, no "
        "subsystem becomes unsafe (and, in strict mode, none leaves its state set); for a reach-avoid target, "
        "the target is reached without failing (SPEC 2.7); it follows from local certificates that passed the "
        "independent validation, combined by a union bound (SPEC 4.2)",
    CompositionSemantics.PAPER_MAX:
        "the paper's own composition (Thms 5.2/5.3); NOT a guarantee for noisy subsystems and it bounds the "
        "event that all subsystems are unsafe at once (SPEC 4.1); shown for comparison",
}


def _plain(data):
    """``data`` as JSON gives it back (lists for tuples, string keys, floats and ints as written).

    A record made from the pipeline's objects is normalised so, so that it equals the record read
    back from its own JSON."""
    return json.loads(json.dumps(data, default=str))


def _keys(data: dict, allowed, what: str) -> dict:
    unknown = [k for k in data if k not in allowed]
    if unknown:
        raise ModelError(f"{what}: unknown keys {unknown} (expected some of {sorted(allowed)})")
    return data


def _tuple(values):
    return None if values is None else tuple(values)


# ------------------------------------------------------------------ local certificates
_VERIFIED_KEYS = ("gamma", "psi", "rho", "psi_effective", "delta_i", "useful", "min_gram_margin", "lambda")
_LOCAL_KEYS = ("approach", "subsystem", "status", "kind", "reason", "degree", "domain", "kappa", "build_s",
               "solve_s", "verify_s", "solver", "infeasible_condition") + _VERIFIED_KEYS + (
               "type", "parameters", "instances", "kinds_tried")


@dataclass(frozen=True)
class LocalCertificate:
    """The local certificate of one distinct subsystem and approach (a ``subsystems`` entry).

    The numbers below ``infeasible_condition`` are set only for a verified certificate (they are
    absent from the JSON otherwise).

    Attributes
    ----------
    approach : Approach
        The approach searched.
    subsystem : str
        The subsystem's name.
    status : CertificateStatus
        The validator's verdict.
    kind : CertificateKind
        The kind of barrier (static or time-varying) that was kept.
    reason : str
        One line on why the status is what it is.
    degree : int
        The barrier's degree.
    domain : DomainMode
        The domain mode certified.
    kappa : float or None
        The κ̃ of the search (the one that won, for a grid).
    build_s, solve_s, verify_s : float
        Seconds spent building, solving and validating.
    solver : dict
        The solver's report (:meth:`~netbarrier.conic.contract.SolverOutput.to_dict`, JSON-ready).
    infeasible_condition : str or None
        The condition named responsible for an infeasible program.
    gamma, lam, psi, rho, psi_effective : float or None
        γ (the initial level), λ (the unsafe level, JSON ``lambda``), ψ̃, ρ̃ and ψ_eff.
    delta_i : float or None
        The local bound ``(γ + T ψ_eff) / λ``.
    useful : bool or None
        Whether ``delta_i < 1``.
    min_gram_margin : float or None
        The smallest main Gram margin the validator found.
    type_name : str
        The subsystem type (JSON ``type``).
    parameters : dict
        The type's parameters of this distinct subsystem.
    instances : int
        How many instances it stands for.
    kinds_tried : tuple of dict
        Every local kind searched for this subsystem (SPEC 2.6): ``kind``, ``status``, ``delta_i``
        (verified only, else None), ``seconds`` and ``reason`` (why it failed or was skipped).
    """

    approach: Approach
    subsystem: str
    status: CertificateStatus
    kind: CertificateKind
    reason: str
    degree: int
    domain: DomainMode
    kappa: float | None
    build_s: float
    solve_s: float
    verify_s: float
    solver: dict
    infeasible_condition: str | None
    type_name: str
    parameters: dict
    instances: int
    gamma: float | None = None
    lam: float | None = None
    psi: float | None = None
    rho: float | None = None
    psi_effective: float | None = None
    delta_i: float | None = None
    useful: bool | None = None
    min_gram_margin: float | None = None
    kinds_tried: tuple = ()

    @property
    def verified(self) -> bool:
        """Whether the certificate passed the independent validation."""
        return self.status is CertificateStatus.VERIFIED

    @classmethod
    def of(cls, type_name: str, parameters, instances: int, result, kinds_tried=()) -> "LocalCertificate":
        """The record of a local search's ``result`` (a
        :class:`~netbarrier.certificates.barrier.LocalBarrierResult` or a grid result) for the distinct
        subsystem ``type_name`` with ``parameters`` (pairs or a mapping) standing for ``instances``
        instances; ``kinds_tried`` lists every kind searched (the pipeline's alternatives)."""
        entry = result.to_dict()
        tried = [{k: a[k] for k in ("kind", "status", "delta_i", "seconds", "reason")} for a in kinds_tried]
        entry.update(type=type_name, parameters=dict(parameters), instances=instances, kinds_tried=tried)
        return cls.from_dict(_plain(entry))

    def to_dict(self) -> dict:
        """JSON-ready dictionary: the keys of ``LocalBarrierResult.to_dict``, then ``type``, ``parameters``
        and ``instances``."""
        out = {"approach": self.approach, "subsystem": self.subsystem, "status": self.status, "kind": self.kind,
               "reason": self.reason, "degree": self.degree, "domain": self.domain, "kappa": self.kappa,
               "build_s": self.build_s, "solve_s": self.solve_s, "verify_s": self.verify_s, "solver": self.solver,
               "infeasible_condition": self.infeasible_condition}
        if self.verified:
            out.update(gamma=self.gamma, psi=self.psi, rho=self.rho, psi_effective=self.psi_effective,
                       delta_i=self.delta_i, useful=self.useful, min_gram_margin=self.min_gram_margin)
            out["lambda"] = self.lam
        out.update(type=self.type_name, parameters=dict(self.parameters), instances=self.instances,
                   kinds_tried=[dict(k) for k in self.kinds_tried])
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "LocalCertificate":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary (unknown keys are an error)."""
        d = _keys(data, _LOCAL_KEYS, "summary: a local certificate")
        return cls(Approach.parse(d["approach"], "approach"), d["subsystem"],
                   CertificateStatus.parse(d["status"], "status"), CertificateKind.parse(d["kind"], "kind"),
                   d["reason"], d["degree"], DomainMode.parse(d["domain"], "domain"), d["kappa"], d["build_s"],
                   d["solve_s"], d["verify_s"], dict(d["solver"]), d["infeasible_condition"], d["type"],
                   dict(d["parameters"]), d["instances"], d.get("gamma"), d.get("lambda"), d.get("psi"),
                   d.get("rho"), d.get("psi_effective"), d.get("delta_i"), d.get("useful"),
                   d.get("min_gram_margin"), tuple(dict(k) for k in d.get("kinds_tried", ())))


_SPSF_KEYS = ("status", "reason", "epsilon", "M", "eps_phi", "mu", "varrho", "c", "pi", "phi0", "theta")


@dataclass(frozen=True)
class EstimationErrorBound:
    """Approach B's estimation-error certificate (SPSF, Theorem 3.6) of one distinct subsystem (a
    ``subsystems`` entry with an ``estimation_error``).

    Attributes
    ----------
    type_name : str
        The subsystem type (JSON ``type``).
    parameters : dict
        The type's parameters of this distinct subsystem.
    approach : Approach
        Always ``Approach.B``.
    status : CertificateStatus
        The SPSF's verdict (``UNAVAILABLE`` when no SPSF of that kind applies).
    reason : str
        One line on why.
    epsilon : float
        ε, the estimation-error radius.
    matrix : tuple of tuple of float, or None
        ``M`` of a quadratic SPSF ``e^T M e`` (JSON ``M``).
    eps_phi, mu, varrho, c : float or None
        ``eps_phi`` in ``phi >= eps_phi |e|^2``, the decay μ, the gain ϱ and the constant c.
    pi : float or None
        π of Young's inequality (quadratic SPSF).
    phi0 : float or None
        φ0, the maximum of φ over the initial errors.
    theta : Bound or None
        θ_i, the validated bound.
    """

    type_name: str
    parameters: dict
    approach: Approach
    status: CertificateStatus
    reason: str
    epsilon: float
    matrix: tuple | None = None
    eps_phi: float | None = None
    mu: float | None = None
    varrho: float | None = None
    c: float | None = None
    pi: float | None = None
    phi0: float | None = None
    theta: Bound | None = None

    @property
    def verified(self) -> bool:
        """Whether the SPSF passed the validation."""
        return self.status is CertificateStatus.VERIFIED

    @classmethod
    def of(cls, type_name: str, parameters, spsf) -> "EstimationErrorBound":
        """The record of ``spsf`` (a :class:`~netbarrier.certificates.spsf.SPSFResult`) for the
        distinct subsystem ``type_name`` with ``parameters`` (pairs or a mapping)."""
        return cls.from_dict(_plain({"type": type_name, "parameters": dict(parameters), "approach": Approach.B,
                                     "estimation_error": spsf.to_dict()}))

    def to_dict(self) -> dict:
        """JSON-ready dictionary: ``type``, ``parameters``, ``approach`` and ``estimation_error`` (the SPSF's keys)."""
        return {"type": self.type_name, "parameters": dict(self.parameters), "approach": self.approach,
                "estimation_error": {
                    "status": self.status, "reason": self.reason, "epsilon": self.epsilon,
                    "M": None if self.matrix is None else [list(row) for row in self.matrix],
                    "eps_phi": self.eps_phi, "mu": self.mu, "varrho": self.varrho, "c": self.c, "pi": self.pi,
                    "phi0": self.phi0, "theta": None if self.theta is None else self.theta.to_dict()}}

    @classmethod
    def from_dict(cls, data: dict) -> "EstimationErrorBound":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary (unknown keys are an error)."""
        _keys(data, ("type", "parameters", "approach", "estimation_error"), "summary: an estimation-error entry")
        e = _keys(data["estimation_error"], _SPSF_KEYS, "summary: estimation_error")
        return cls(data["type"], dict(data["parameters"]), Approach.parse(data["approach"], "approach"),
                   CertificateStatus.parse(e["status"], "estimation_error.status"), e["reason"], e["epsilon"],
                   None if e["M"] is None else tuple(tuple(row) for row in e["M"]), e["eps_phi"], e["mu"],
                   e["varrho"], e["c"], e["pi"], e["phi0"], None if e["theta"] is None else Bound.from_dict(e["theta"]))


def _subsystem_from_dict(data: dict):
    return EstimationErrorBound.from_dict(data) if "estimation_error" in data else LocalCertificate.from_dict(data)


# ------------------------------------------------------------------ witnesses
@dataclass(frozen=True)
class WitnessPointRecord:
    """The initial pair of one class of instances of a witness.

    Attributes
    ----------
    label : str
        The type name, or ``type[k]`` when a type has several ``I0``.
    type : str
        The subsystem's name.
    instances : int
        How many instances start here.
    states : tuple of str
        The state names (the estimates are ``NAME_hat``, :attr:`estimates`).
    x0, xh0 : tuple of float
        The initial state and estimate.
    """

    label: str
    type: str
    instances: int
    states: tuple
    x0: tuple
    xh0: tuple

    @property
    def estimates(self) -> list[str]:
        """The estimate names, ``NAME_hat`` per state."""
        return [f"{s}_hat" for s in self.states]

    def to_dict(self) -> dict:
        """JSON-ready dictionary, as :meth:`netbarrier.analysis.witness.WitnessPoint.to_dict` writes it."""
        return {"label": self.label, "type": self.type, "instances": self.instances, "states": list(self.states),
                "estimates": self.estimates, "x0": list(self.x0), "xh0": list(self.xh0)}

    @classmethod
    def from_dict(cls, data: dict) -> "WitnessPointRecord":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary."""
        return cls(data["label"], data["type"], data["instances"], tuple(data["states"]), tuple(data["x0"]),
                   tuple(data["xh0"]))


@dataclass(frozen=True)
class WitnessSearch:
    """What a witness search cost and found.

    Attributes
    ----------
    evaluations : int
        Monte Carlo evaluations (vertices included).
    vertices : int
        Of which vertices of ``I0``.
    runs : int
        Runs per evaluation.
    best_count : int
        The best count of the search (biased upwards by the selection).
    """

    evaluations: int
    vertices: int
    runs: int
    best_count: int

    @property
    def best_frequency(self) -> float:
        """``best_count / runs``."""
        return self.best_count / self.runs

    def to_dict(self) -> dict:
        """JSON-ready dictionary (the ``search`` entry of a witness)."""
        return {"evaluations": self.evaluations, "vertices": self.vertices, "runs": self.runs,
                "best_count": self.best_count, "best_frequency": self.best_frequency}


@dataclass(frozen=True)
class WitnessRecord:
    """A witness (SPEC 7.1): a statistical lower bound on ``sup_{I0} P(event)``, never a guarantee.

    Attributes
    ----------
    event : Event
        The event witnessed.
    points : tuple of WitnessPointRecord
        The initial pairs found, one per class of instances.
    frequency : float
        ``count / runs`` of the fresh runs.
    count, runs : int
        Fresh runs with the event, of how many.
    lower_bound : float
        The one-sided Clopper-Pearson lower bound at ``confidence``.
    confidence : float
        Its level.
    horizon : int
        T.
    search : WitnessSearch
        The search's figures.
    seconds : float
        Wall time of the search.
    statement : str
        The witness in words (:meth:`netbarrier.analysis.witness.Witness.describe`).
    """

    KIND = "witness"
    GUARANTEE = "statistical, not a guarantee"

    event: Event
    points: tuple
    frequency: float
    count: int
    runs: int
    lower_bound: float
    confidence: float
    horizon: int
    search: WitnessSearch
    seconds: float
    statement: str

    @classmethod
    def of(cls, witness) -> "WitnessRecord":
        """The record of ``witness`` (a :class:`~netbarrier.analysis.witness.Witness`)."""
        return cls.from_dict(_plain(witness.to_dict()))

    def to_dict(self) -> dict:
        """JSON-ready dictionary, as :meth:`netbarrier.analysis.witness.Witness.to_dict` writes it."""
        return {"event": self.event.value, "description": self.event.description, "kind": self.KIND,
                "guarantee": self.GUARANTEE, "points": [p.to_dict() for p in self.points],
                "frequency": self.frequency, "count": self.count, "runs": self.runs, "lower_bound": self.lower_bound,
                "confidence": self.confidence, "horizon": self.horizon, "search": self.search.to_dict(),
                "seconds": self.seconds, "statement": self.statement}

    @classmethod
    def from_dict(cls, data: dict) -> "WitnessRecord":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary."""
        s = data["search"]
        return cls(Event(data["event"]), tuple(WitnessPointRecord.from_dict(p) for p in data["points"]),
                   data["frequency"], data["count"], data["runs"], data["lower_bound"], data["confidence"],
                   data["horizon"], WitnessSearch(s["evaluations"], s["vertices"], s["runs"], s["best_count"]),
                   data["seconds"], data["statement"])


# ------------------------------------------------------------------ guarantees
_GUARANTEE_KEYS = ("semantics", "event", "event_id", "status", "delta", "theta", "theorem", "constants", "warnings",
                   "failure_probability_upper_bound", "safety_probability_lower_bound", "paper_formula_failure",
                   "paper_formula_safety", "approach", "meaning", "witness", "bracket")


@dataclass(frozen=True)
class RunGuarantee:
    """One composed guarantee of a run (a ``guarantees`` entry).

    Attributes
    ----------
    approach : Approach
        The approach whose certificates it composes.
    guarantee : Guarantee
        The composition (semantics and status as enum members).
    witness : WitnessRecord or None
        The witness of its event (sound-union guarantees, when witnesses were searched).
    bracket : tuple of float or None
        ``(witnessed lower bound, certified upper bound)`` on the failure probability (the upper
        end is 1 when nothing is certified); None without a witness.
    """

    approach: Approach
    guarantee: Guarantee
    witness: WitnessRecord | None = None
    bracket: tuple | None = None

    @classmethod
    def of(cls, approach, guarantee: Guarantee, witness=None) -> "RunGuarantee":
        """The guarantee ``guarantee`` of ``approach``, with the bracket that ``witness`` (a
        :class:`~netbarrier.analysis.witness.Witness` of its event, or None) gives it: a witness
        belongs to the sound union only, and is left out of a paper-max guarantee."""
        g = Guarantee.from_dict(_plain(guarantee.to_dict()))
        sound = g.semantics is CompositionSemantics.SOUND_UNION
        record = None if witness is None or not sound else WitnessRecord.of(witness)
        bracket = None if record is None else (record.lower_bound, g.failure_bound
                                               if g.status is GuaranteeStatus.VERIFIED else 1.0)
        return cls(Approach.parse(approach, "approach"), g, record, bracket)

    @property
    def semantics(self) -> CompositionSemantics:
        """The composition's semantics."""
        return self.guarantee.semantics

    @property
    def status(self) -> GuaranteeStatus:
        """The guarantee's status."""
        return self.guarantee.status

    @property
    def sound(self) -> bool:
        """Whether it is the sound union (the only semantics that is a guarantee)."""
        return self.guarantee.semantics is CompositionSemantics.SOUND_UNION

    @property
    def verified(self) -> bool:
        """Whether its status is verified."""
        return self.guarantee.status is GuaranteeStatus.VERIFIED

    @property
    def event(self) -> str:
        """The event bounded, in words."""
        return self.guarantee.event

    @property
    def event_id(self) -> str | None:
        """The :class:`~netbarrier.theory.events.Event` value of the event."""
        return self.guarantee.event_id

    @property
    def delta(self) -> float | None:
        """The barrier part δ of the bound."""
        return self.guarantee.delta

    @property
    def theta(self) -> float | None:
        """The estimation-error part θ of the bound."""
        return self.guarantee.theta

    @property
    def theorem(self) -> str:
        """The theorem(s) the number comes from."""
        return self.guarantee.theorem

    @property
    def constants(self) -> dict:
        """The composed constants."""
        return self.guarantee.constants

    @property
    def warnings(self) -> tuple:
        """The caveats of the number."""
        return self.guarantee.warnings

    @property
    def meaning(self) -> str:
        """What the semantics means, in words (:data:`MEANING`)."""
        return MEANING[self.guarantee.semantics]

    @property
    def failure_probability_upper_bound(self) -> float | None:
        """The certified failure bound ``delta + theta``: a verified sound union only (else None)."""
        return self.guarantee.failure_bound if self.sound and self.verified else None

    @property
    def safety_probability_lower_bound(self) -> float | None:
        """The certified safety ``1 - delta - theta``: a verified sound union only (else None)."""
        return self.guarantee.safety_probability_lower_bound if self.sound and self.verified else None

    @property
    def paper_formula_failure(self) -> float | None:
        """The paper's formula's failure number (paper-max only; NOT a guarantee)."""
        return None if self.sound else self.guarantee.failure_bound

    @property
    def paper_formula_safety(self) -> float | None:
        """The paper's formula's safety number (paper-max only; NOT a guarantee)."""
        return None if self.sound else self.guarantee.safety_probability_lower_bound

    def to_dict(self) -> dict:
        """JSON-ready dictionary: :meth:`Guarantee.to_dict` plus ``approach``, ``meaning``, ``witness`` and
        ``bracket``."""
        out = self.guarantee.to_dict()
        out.update(approach=self.approach, meaning=self.meaning,
                   witness=None if self.witness is None else self.witness.to_dict(),
                   bracket=None if self.bracket is None else list(self.bracket))
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "RunGuarantee":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary (unknown keys are an error)."""
        _keys(data, _GUARANTEE_KEYS, "summary: a guarantee")
        witness = data.get("witness")
        return cls(Approach.parse(data["approach"], "approach"), Guarantee.from_dict(data),
                   None if witness is None else WitnessRecord.from_dict(witness), _tuple(data.get("bracket")))


# ------------------------------------------------------------------ Monte Carlo
@dataclass(frozen=True)
class ContradictionCheck:
    """A verified bound against the frequency of its own event (the contradiction check).

    Attributes
    ----------
    semantics : CompositionSemantics
        The semantics of the bound checked.
    event : str
        The :class:`~netbarrier.theory.events.Event` value.
    bound : float
        The certified failure bound.
    frequency : float
        The event's frequency.
    clopper_pearson_lower_99_9 : float
        Its one-sided 99.9 % Clopper-Pearson lower bound.
    contradicted : bool
        Whether that lower bound exceeds the bound (a bug or a violated assumption).
    source : str or None
        ``"witness"`` for the witness's fresh runs; None for the Monte Carlo.
    """

    semantics: CompositionSemantics
    event: str
    bound: float
    frequency: float
    clopper_pearson_lower_99_9: float
    contradicted: bool
    source: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready dictionary (``source`` only when set)."""
        out = {"semantics": self.semantics, "event": self.event, "bound": self.bound, "frequency": self.frequency,
               "clopper_pearson_lower_99_9": self.clopper_pearson_lower_99_9, "contradicted": self.contradicted}
        if self.source is not None:
            out["source"] = self.source
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "ContradictionCheck":
        """The record :meth:`to_dict` wrote, or a record of
        :func:`netbarrier.orchestration.pipeline.check_contradictions`; ``data`` is that dictionary."""
        return cls(CompositionSemantics.parse(data["semantics"], "semantics"), data["event"], data["bound"],
                   data["frequency"], data["clopper_pearson_lower_99_9"], data["contradicted"], data.get("source"))


@dataclass(frozen=True)
class MonteCarloSummary:
    """The Monte Carlo of one controller (a ``monte_carlo`` entry; the trajectories are not kept).

    Attributes
    ----------
    runs, horizon : int
        M runs of T steps.
    chunks : int
        Into how many chunks the runs were split.
    events : dict
        ``{event value: EventFrequency}``.
    contradictions : tuple of ContradictionCheck
        Each verified bound against its event's frequency (Monte Carlo, then the witness).
    """

    runs: int
    horizon: int
    chunks: int
    events: dict
    contradictions: tuple = ()

    @classmethod
    def of(cls, result, contradictions=()) -> "MonteCarloSummary":
        """The summary of ``result`` (a :class:`~netbarrier.analysis.simulate.MonteCarloResult`) with the
        ``contradictions`` records (:func:`~netbarrier.orchestration.pipeline.check_contradictions`)."""
        return cls.from_dict(_plain(dict(result.to_dict(), contradictions=list(contradictions))))

    def to_dict(self) -> dict:
        """JSON-ready dictionary: runs, horizon, chunks, events and contradictions."""
        return {"runs": self.runs, "horizon": self.horizon, "chunks": self.chunks,
                "events": {k: v.to_dict() for k, v in self.events.items()},
                "contradictions": [c.to_dict() for c in self.contradictions]}

    @classmethod
    def from_dict(cls, data: dict) -> "MonteCarloSummary":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary."""
        return cls(data["runs"], data["horizon"], data["chunks"],
                   {k: EventFrequency.from_dict(v) for k, v in data["events"].items()},
                   tuple(ContradictionCheck.from_dict(c) for c in data["contradictions"]))


# ------------------------------------------------------------------ the rest
@dataclass(frozen=True)
class PublishedCheck:
    """The paper's printed constants, recomputed (:func:`netbarrier.analysis.published.check_published`).

    Attributes
    ----------
    constants : dict
        The printed constants used.
    delta : Bound
        Theorem 3.3 with them.
    implied_safety_A, printed_safety_A : float
        ``1 - delta`` and the printed safety of approach A.
    theta : Bound
        Theorem 3.6 with the printed SSF constants.
    printed_theta, theta_discrepancy : float
        The printed θ and ``theta - printed theta``.
    printed_safety_B : float
        The printed safety of approach B.
    printed_safety_B_equals_1_minus_delta_minus_printed_theta : bool
        Whether the printed number is ``1 - delta - printed theta``.
    implied_safety_B : float
        ``max(0, 1 - delta - theta)``.
    ssf_lmi_min_eigenvalue : float
        λ_min of the printed M's LMI.
    ssf_lmi_holds : bool
        Whether that LMI holds.
    smallest_feasible_mu : float
        The smallest μ for which it would.
    M_min_eigenvalue, supported_eps_coefficient : float
        λ_min(M), and the coefficient of ``eps(s) = c s^2`` it supports.
    warnings : tuple of str
        The paper-max warnings.
    """

    constants: dict
    delta: Bound
    implied_safety_A: float
    printed_safety_A: float
    theta: Bound
    printed_theta: float
    theta_discrepancy: float
    printed_safety_B: float
    printed_safety_B_equals_1_minus_delta_minus_printed_theta: bool
    implied_safety_B: float
    ssf_lmi_min_eigenvalue: float
    ssf_lmi_holds: bool
    smallest_feasible_mu: float
    M_min_eigenvalue: float
    supported_eps_coefficient: float
    warnings: tuple

    def to_dict(self) -> dict:
        """JSON-ready dictionary, keyed as :func:`~netbarrier.analysis.published.check_published` returns it."""
        out = {}
        for f in self.__dataclass_fields__:
            value = getattr(self, f)
            out[f] = value.to_dict() if isinstance(value, Bound) else list(value) if isinstance(value, tuple) \
                else dict(value) if isinstance(value, dict) else value
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "PublishedCheck":
        """The record of ``data``, :func:`~netbarrier.analysis.published.check_published`'s dictionary or its JSON."""
        d = _plain(_keys(data, cls.__dataclass_fields__, "summary: published"))
        return cls(**dict(d, delta=Bound.from_dict(d["delta"]), theta=Bound.from_dict(d["theta"]),
                          warnings=tuple(d["warnings"])))


@dataclass(frozen=True)
class PhaseTimings:
    """Seconds per phase of a run.

    Attributes
    ----------
    synthesis_s : float
        Controller synthesis (0 when the model's controllers were used).
    certificates_s : float
        Local certificates and compositions.
    monte_carlo_s : float
        The Monte Carlo.
    total_s : float
        The whole run.
    witness_s : float or None
        The witness search (None when not searched).
    figures_s : float or None
        Drawing the report's figures, after the run (None when no report was written).
    """

    synthesis_s: float
    certificates_s: float
    monte_carlo_s: float
    total_s: float
    witness_s: float | None = None
    figures_s: float | None = None

    def items(self) -> list[tuple[str, float]]:
        """``(key, seconds)`` in the order of ``summary.json`` (the witness search only when searched, the
        figures only when drawn)."""
        out = [("synthesis_s", self.synthesis_s), ("certificates_s", self.certificates_s),
               ("monte_carlo_s", self.monte_carlo_s)]
        if self.witness_s is not None:
            out.append(("witness_s", self.witness_s))
        out.append(("total_s", self.total_s))
        if self.figures_s is not None:
            out.append(("figures_s", self.figures_s))
        return out

    def to_dict(self) -> dict:
        """JSON-ready dictionary (the ``timings`` entry)."""
        return dict(self.items())

    @classmethod
    def from_dict(cls, data: dict) -> "PhaseTimings":
        """The record :meth:`to_dict` wrote; ``data`` is that dictionary."""
        _keys(data, ("synthesis_s", "certificates_s", "monte_carlo_s", "witness_s", "total_s", "figures_s"),
              "summary: timings")
        return cls(data["synthesis_s"], data["certificates_s"], data["monte_carlo_s"], data["total_s"],
                   data.get("witness_s"), data.get("figures_s"))


@dataclass(frozen=True)
class SynthesisRecord:
    """One synthesized controller (SPEC 6): the LMI attempts and the certified refinement.

    Attributes
    ----------
    type_name : str
        The subsystem type (JSON ``type``).
    parameters : dict
        The type's parameters of this distinct subsystem.
    lmi : tuple of dict
        Each LMI attempt (:meth:`~netbarrier.analysis.synthesis.SynthesisResult.to_dict` with its
        ``domain``).
    refinement : dict or None
        The refinement (:meth:`~netbarrier.analysis.refinement.RefinementResult.to_dict`); None
        when no LMI design verified.
    """

    type_name: str
    parameters: dict
    lmi: tuple = ()
    refinement: dict | None = None

    def to_dict(self) -> dict:
        """JSON-ready dictionary (``refinement`` only when there is one)."""
        out = {"type": self.type_name, "parameters": dict(self.parameters), "lmi": [dict(a) for a in self.lmi]}
        if self.refinement is not None:
            out["refinement"] = dict(self.refinement)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "SynthesisRecord":
        """The record of ``data`` (a record of :func:`~netbarrier.orchestration.pipeline.synthesize_controllers`
        or its JSON)."""
        d = _plain(_keys(data, ("type", "parameters", "lmi", "refinement"), "summary: a synthesis record"))
        return cls(d["type"], d["parameters"], tuple(d["lmi"]), d.get("refinement"))


# ------------------------------------------------------------------ the run
_RUN_KEYS = ("model", "model_file", "model_text", "instances", "horizon", "approach", "domain", "guarantees",
             "subsystems", "monte_carlo", "published", "timings", "input_warnings", "local_problems", "synthesis",
             "figure_errors", "failure")


@dataclass(frozen=True)
class RunResult:
    """What :func:`~netbarrier.orchestration.runner.run` found.

    The serialised fields come first; :meth:`to_dict` / :meth:`to_json` write them
    (``summary.json``) and :meth:`from_dict` / :meth:`from_json` read them back.  The runtime
    fields (``model`` to ``figures``) are not serialised: they are empty after :meth:`from_json`
    and take no part in ``==``.

    Attributes
    ----------
    model_name : str
        The model's name (JSON ``model``).
    model_file : str or None
        The model file.
    model_text : str
        The model's summary in words.
    instances : int or None
        N, the number of instances.
    horizon : int or None
        T.
    approaches : tuple of Approach
        The approaches run (JSON ``approach``).
    domain : DomainMode or None
        The domain mode certified.
    guarantees : tuple of RunGuarantee
        Per approach its sound-union and paper-max guarantees.
    subsystems : tuple of LocalCertificate and EstimationErrorBound
        Per approach the local certificate of each distinct subsystem, then (approach B) their SPSFs.
    monte_carlo : dict
        ``{approach: MonteCarloSummary}``.
    published : PublishedCheck or None
        The paper's printed numbers (the paper's case study only).
    timings : PhaseTimings or None
        Seconds per phase.
    input_warnings : tuple of str
        Inputs not certified within their bounds.
    local_problems : dict
        ``{approach: RunStats}``.
    synthesis : tuple of SynthesisRecord
        The synthesized controllers (empty when the model's own were used).
    figure_errors : tuple of str
        The figures that failed (set by :func:`netbarrier.interfaces.outputs.write_outputs`).
    failure : str or None
        Set when no controller could be synthesized (nothing else was run).
    model : Model or None
        Runtime: the model as run (with the synthesized controller, if any).
    reports : tuple of ApproachReport
        Runtime: one :class:`~netbarrier.orchestration.pipeline.ApproachReport` per approach (the
        barrier polynomials, for the figures).
    simulations : dict
        Runtime: ``{approach: MonteCarloResult}`` with the recorded trajectories.
    networks : dict
        Runtime: ``{approach: Network}``, each built once by the run.
    figures : dict
        Runtime: ``{title: PNG path}`` of the figures drawn (empty until
        :func:`~netbarrier.interfaces.outputs.write_outputs`).
    """

    model_name: str
    model_file: str | None = None
    model_text: str = ""
    instances: int | None = None
    horizon: int | None = None
    approaches: tuple = ()
    domain: DomainMode | None = None
    guarantees: tuple = ()
    subsystems: tuple = ()
    monte_carlo: dict = field(default_factory=dict)
    published: PublishedCheck | None = None
    timings: PhaseTimings | None = None
    input_warnings: tuple = ()
    local_problems: dict = field(default_factory=dict)
    synthesis: tuple = ()
    figure_errors: tuple = ()
    failure: str | None = None
    model: object = field(default=None, compare=False, repr=False)
    reports: tuple = field(default=(), compare=False, repr=False)
    simulations: dict = field(default_factory=dict, compare=False, repr=False)
    networks: dict = field(default_factory=dict, compare=False, repr=False)
    figures: dict = field(default_factory=dict, compare=False, repr=False)

    # ------------------------------------------------------------ views
    @property
    def local_certificates(self) -> list[LocalCertificate]:
        """The local certificates of :attr:`subsystems` (every approach, in order)."""
        return [s for s in self.subsystems if isinstance(s, LocalCertificate)]

    @property
    def estimation_errors(self) -> list[EstimationErrorBound]:
        """The SPSFs of :attr:`subsystems` (approach B, in order)."""
        return [s for s in self.subsystems if isinstance(s, EstimationErrorBound)]

    @property
    def contradicted(self) -> list:
        """``(approach, Guarantee)`` of every guarantee the Monte Carlo or a witness contradicted."""
        return [(g.approach, g.guarantee) for g in self.guarantees if g.status is GuaranteeStatus.CONTRADICTED]

    @property
    def exit_status(self) -> int:
        """Whether there is a guarantee for every approach run: 0 when each approach's sound-union guarantee is
        verified with a non-trivial bound (failure < 1) on the reported event; 1 when some approach has none
        (unverified, infeasible, trivial: a law that fails under one approach is not certified by the
        other); 3 when a verified bound was contradicted (a bug)."""
        if self.contradicted:
            return 3
        return 0 if self.has_guarantee else 1

    @property
    def has_guarantee(self) -> bool:
        """Whether every approach's sound-union guarantee is verified (its failure bound below 1)."""
        sound = [g for g in self.guarantees if g.sound]
        return bool(sound) and all(g.verified for g in sound)

    @property
    def approaches_without_guarantee(self) -> tuple:
        """The approaches whose sound-union guarantee is not verified (in order)."""
        return tuple(g.approach for g in self.guarantees if g.sound and not g.verified)

    def __repr__(self) -> str:
        lines = [f"RunResult(model={self.model_name!r}, exit_status={self.exit_status})"]
        for g in self.guarantees:
            bound = "" if g.failure_probability_upper_bound is None else \
                f": failure <= {g.failure_probability_upper_bound!r}"
            lines.append(f"  [{g.approach}] {g.semantics} {g.status}{bound} ({g.event_id})")
        return "\n".join(lines)

    # ------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """The JSON-ready summary of the run (``summary.json``; see the README's "Summary JSON").

        A failed synthesis gives ``model``, ``synthesis`` and ``failure`` only; ``figure_errors``
        is written only when some figure failed."""
        synthesis = [r.to_dict() for r in self.synthesis]
        if self.failure is not None:
            return {"model": self.model_name, "synthesis": synthesis, "failure": self.failure}
        out = {"model": self.model_name, "model_file": self.model_file, "model_text": self.model_text,
               "instances": self.instances, "horizon": self.horizon, "approach": list(self.approaches),
               "domain": self.domain, "guarantees": [g.to_dict() for g in self.guarantees],
               "subsystems": [s.to_dict() for s in self.subsystems],
               "monte_carlo": {a: m.to_dict() for a, m in self.monte_carlo.items()},
               "published": None if self.published is None else self.published.to_dict(),
               "timings": {} if self.timings is None else self.timings.to_dict(),
               "input_warnings": list(self.input_warnings),
               "local_problems": {a: s.to_dict() for a, s in self.local_problems.items()},
               "synthesis": synthesis}
        if self.figure_errors:
            out["figure_errors"] = list(self.figure_errors)
        return out

    def to_json(self, indent: int | None = 2) -> str:
        """:meth:`to_dict` as JSON text: ``summary.json`` with ``indent`` 2 (the default), one line with None."""
        return json.dumps(self.to_dict(), indent=indent, default=str)

    @classmethod
    def from_dict(cls, data: dict) -> "RunResult":
        """The result :meth:`to_dict` wrote (without the runtime fields); ``data`` is that dictionary.

        Raises
        ------
        ModelError
            A key that :meth:`to_dict` does not write, or a status, approach, semantics, kind or
            domain that is not one of the enum's values.
        """
        _keys(data, _RUN_KEYS, "summary")
        synthesis = tuple(SynthesisRecord.from_dict(r) for r in data.get("synthesis", []))
        if data.get("failure") is not None:
            return cls(data["model"], synthesis=synthesis, failure=data["failure"])
        timings = data.get("timings")
        return cls(
            data["model"], data["model_file"], data["model_text"], data["instances"], data["horizon"],
            tuple(Approach.parse(a, "approach") for a in data["approach"]), DomainMode.parse(data["domain"], "domain"),
            tuple(RunGuarantee.from_dict(g) for g in data["guarantees"]),
            tuple(_subsystem_from_dict(s) for s in data["subsystems"]),
            {Approach.parse(a, "monte_carlo"): MonteCarloSummary.from_dict(m) for a, m in data["monte_carlo"].items()},
            None if data.get("published") is None else PublishedCheck.from_dict(data["published"]),
            PhaseTimings.from_dict(timings) if timings else None, tuple(data.get("input_warnings", ())),
            {Approach.parse(a, "local_problems"): RunStats.from_dict(s) for a, s in data["local_problems"].items()},
            synthesis, tuple(data.get("figure_errors", ())))

    @classmethod
    def from_json(cls, text: str) -> "RunResult":
        """The result of :meth:`to_json`'s ``text`` (``summary.json``), without the runtime fields."""
        return cls.from_dict(json.loads(text))

    # ------------------------------------------------------------ building
    @classmethod
    def failed(cls, model, synthesis, failure: str) -> "RunResult":
        """The result of a run that stopped because no controller of ``model`` could be synthesized:
        the ``synthesis`` records (pipeline dictionaries) and the ``failure`` message."""
        return cls(model.name, synthesis=tuple(SynthesisRecord.from_dict(r) for r in synthesis), failure=failure,
                   model=model)

    @classmethod
    def assemble(cls, model, reports, simulations, contradictions, witnesses, published, timings, domain,
                 input_warnings, synthesis, networks) -> "RunResult":
        """The result of a finished run, from what the pipeline computed.

        Parameters
        ----------
        model : Model
            The model as run.
        reports : sequence of ApproachReport
            One per approach, with the checked guarantees.
        simulations : dict
            ``{approach: MonteCarloResult}``.
        contradictions : dict
            ``{approach: records}`` of :func:`~netbarrier.orchestration.pipeline.check_contradictions`.
        witnesses : dict
            ``{approach: Witness}`` (empty when not searched).
        published : dict or None
            :func:`~netbarrier.analysis.published.check_published`'s dictionary, None for other models.
        timings : dict
            Seconds per phase (``synthesis_s``, ``certificates_s``, ...).
        domain : str or DomainMode
            The domain mode certified.
        input_warnings : sequence of str
            The input-bound warnings.
        synthesis : sequence of dict
            The synthesis records (empty when the model's controllers were used).
        networks : dict
            ``{approach: Network}`` the run used.
        """
        guarantees, subsystems = [], []
        for rep in reports:
            guarantees += [RunGuarantee.of(rep.approach, g, witnesses.get(rep.approach)) for g in rep.guarantees]
            for type_name, params, count, r in rep.locals:
                tried = [a for a in rep.alternatives if a["type"] == type_name and a["parameters"] == dict(params)]
                subsystems.append(LocalCertificate.of(type_name, params, count, r, tried))
            for type_name, params, spsf in rep.spsf:
                subsystems.append(EstimationErrorBound.of(type_name, params, spsf))
        monte_carlo = {Approach.parse(a, "approach"): MonteCarloSummary.of(m, contradictions.get(a, []))
                       for a, m in simulations.items()}
        return cls(model.name, model.path, model.summary(), len(model.instances), model.horizon,
                   tuple(Approach.parse(r.approach, "approach") for r in reports), DomainMode.parse(domain, "domain"),
                   tuple(guarantees), tuple(subsystems), monte_carlo,
                   None if published is None else PublishedCheck.from_dict(published),
                   PhaseTimings.from_dict(timings), tuple(input_warnings),
                   {Approach.parse(rep.approach, "approach"): RunStats.from_dict(_plain(rep.stats.to_dict()))
                    for rep in reports},
                   tuple(SynthesisRecord.from_dict(r) for r in synthesis), model=model, reports=tuple(reports),
                   simulations={Approach.parse(a, "approach"): m for a, m in simulations.items()},
                   networks={Approach.parse(a, "approach"): n for a, n in networks.items()})

    def with_figures(self, figures: dict, errors) -> "RunResult":
        """A copy with the ``figures`` drawn (``{title: PNG path}``) and the figure ``errors``."""
        return replace(self, figures=dict(figures), figure_errors=tuple(errors))
