"""The whole job on a model, as a library call: controllers, local certificates, compositions,
the Monte Carlo, the contradiction check, witnesses, figures and the summary.

:func:`run` is what ``netbarrier run`` calls; the CLI only translates flags into
:class:`RunOptions` and prints the :class:`RunResult`.  Progress is reported through a
callback ``progress(phase, message)`` (one call per phase, with the elapsed seconds in the
message), so a terminal, a log file and a notebook all see the same lines.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from .pipeline import (SYNTHESIZED, ApproachReport, certify_approach, check_contradictions,
    synthesize_controllers)


@dataclass(frozen=True)
class RunOptions:
    """Options of :func:`run`; every default is the model file's own setting.

    Attributes
    ----------
    approaches : tuple of str or None
        ``"A"`` and/or ``"B"`` (default None: ``certificate.approaches``).
    domain : {"strict", "assumed"} or None
        Domain mode (default None: ``certificate.domain``).
    runs, seed : int or None
        Monte Carlo runs and seed (default None: ``simulation.runs``, ``simulation.seed``).
    jobs : int
        Worker processes for the distinct local problems (default 1: serial).
    cluster : str or None
        Dask scheduler address (default None).
    cache : ResultCache or None
        Result cache (default None: no cache).
    synthesize : bool
        Synthesize controllers even when the model has some (default False; a model without
        controllers is always synthesized).
    refine_budget : int
        Certified evaluations of the controller refinement (default 20).
    witnesses : bool
        Search a witness (the lower side of the bracket, SPEC 7.1) for each certified event
        (default True).
    witness_seconds : float
        Time cap of each witness search (default 30 s; the final fresh runs always complete).
    out : Path or None
        Directory for figures (default None: no figures).
    """

    approaches: tuple | None = None
    domain: str | None = None
    runs: int | None = None
    seed: int | None = None
    jobs: int = 1
    cluster: str | None = None
    cache: object = None
    synthesize: bool = False
    refine_budget: int = 20
    witnesses: bool = True
    witness_seconds: float = 30.0
    out: Path | None = None


@dataclass(frozen=True, eq=False)
class RunResult:
    """What :func:`run` found.  ``summary`` is the JSON-able summary (``summary.json``).

    Attributes
    ----------
    model : Model
        The model as run (with the synthesized controller, if any).
    reports : tuple of ApproachReport
        One per approach.
    monte_carlo : dict
        ``{approach: MonteCarloResult}``.
    summary : dict
        The JSON-able summary (``summary.json``).
    figures : dict
        ``{title: PNG path}`` (empty without ``RunOptions.out``).
    failure : str or None
        Set when no controller could be synthesized (nothing else was run).
    """

    model: object
    reports: tuple
    monte_carlo: dict
    summary: dict
    figures: dict = field(default_factory=dict)
    failure: str | None = None  # set when no controller could be synthesized

    @property
    def contradicted(self) -> list:
        """``(approach, Guarantee)`` of every guarantee the Monte Carlo contradicted."""
        return [(rep.approach, g) for rep in self.reports for g in rep.guarantees if g.status == "contradicted"]

    @property
    def exit_status(self) -> int:
        """0 some certificate verified, 1 none, 3 a verified bound was contradicted (a bug)."""
        if self.contradicted:
            return 3
        return 0 if any(rep.any_verified() for rep in self.reports) else 1

    def __repr__(self) -> str:
        lines = [f"RunResult(model={self.summary.get('model')!r}, exit_status={self.exit_status})"]
        for g in self.summary.get("guarantees", []):
            lines.append(f"  [{g['approach']}] {g['semantics']} {g['status']}: {guarantee_text(g)}")
        return "\n".join(lines)

    def _repr_html_(self) -> str:
        from ..interfaces.report import summary_card

        return summary_card(self.summary)


def prepare_controllers(model, domain: str, synthesize: bool, refine_budget: int, progress=None):
    """``(model, controller name or None, synthesis records, failure or None)``: a controller is
    synthesized (SPEC 6) when asked or when the model has none.

    ``domain`` is the domain mode the design is posed in, ``synthesize`` forces a design for a
    model that has controllers, ``refine_budget`` is the refinement's number of certified
    evaluations and ``progress(phase, message)`` (or None) is told the result.
    """
    if not (synthesize or not model.controllers()):
        return model, None, [], None
    model, records = synthesize_controllers(model, domain, refine_budget)
    if SYNTHESIZED not in model.controllers():
        failed = [f"{r['type']} {r['parameters']}: " + "; ".join(a["reason"] for a in r["lmi"]) for r in records
                  if "refinement" not in r]
        return model, None, records, "no controller could be synthesized: " + " | ".join(failed)
    if progress is not None:
        for r in records:
            ref = r["refinement"]
            bound = (f"certified local bound {ref['best']['bound']:.4g}, from {ref['start']['bound']:.4g} at the "
                     f"LMI design" if ref["best"]["status"] == "verified" else "no certificate verified")
            progress("synthesis", f"{r['type']} {r['parameters'] or ''}: {ref['law']} ({bound}, "
                                  f"{len(ref['history'])} evaluations)")
    return model, SYNTHESIZED, records, None


def certify(model, approaches, domain, controller=None, jobs=1, cluster=None, cache=None, progress=None,
            bar=None) -> list[ApproachReport]:
    """One :class:`ApproachReport` per approach (local certificates and both compositions).

    ``model`` is certified for each of ``approaches`` in ``domain`` mode with the controller
    named ``controller`` (default: the approach's name), on ``jobs`` processes or the Dask
    ``cluster``, through ``cache`` (a ResultCache or None).  ``progress(phase, message)`` gets one
    line per approach and ``bar`` (tqdm-like, or None) one update per solved problem."""
    reports = []
    for approach in approaches:
        start = time.perf_counter()
        rep = certify_approach(model, approach, domain, bar, jobs, cluster, cache, controller)
        reports.append(rep)
        if progress is not None:
            st = rep.stats
            progress("local problems", f"[{approach}] {st.distinct}/{st.problems} distinct problems, "
                                       f"{st.cache_hits} from the cache, {st.solved} solved"
                                       + (f"; raised: {', '.join(st.raised)}" if st.raised else "")
                                       + f" ({time.perf_counter() - start:.1f} s)")
    return reports


def run(model, options: RunOptions = RunOptions(), progress=None, bar=None) -> RunResult:
    """The whole job on ``model`` (see module doc); ``progress(phase, message)`` is called per phase.

    ``options`` are the :class:`RunOptions` (default: the model's own settings) and ``bar`` a
    tqdm-like object updated once per solved local problem (or None)."""
    from ..interfaces.figures import report_figures, trajectory_figures
    from ..certificates.input_bounds import check_input_bounds
    from ..analysis.published import check_published, is_paper_case_study
    from ..interfaces.report import summary
    from ..analysis.simulate import sampling_obstacle, simulate

    started = time.perf_counter()
    say = progress or (lambda phase, message: None)
    domain = options.domain or model.certificate.domain
    timings = {}
    t = time.perf_counter()
    model, controller, synthesis, failure = prepare_controllers(model, domain, options.synthesize,
                                                                options.refine_budget, progress)
    timings["synthesis_s"] = time.perf_counter() - t
    if failure is not None:
        return RunResult(model, (), {}, {"model": model.name, "synthesis": synthesis, "failure": failure},
                         failure=failure)
    t = time.perf_counter()
    approaches = tuple(options.approaches or model.certificate.approaches)
    reports = certify(model, approaches, domain, controller, options.jobs, options.cluster, options.cache,
                      progress, bar)
    timings["certificates_s"] = time.perf_counter() - t
    say("composition", "; ".join(f"[{rep.approach}] sound-union {rep.guarantees[0].status}" for rep in reports))
    if options.out is not None:
        Path(options.out).mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    runs = options.runs or model.simulation.runs
    seed = model.simulation.seed if options.seed is None else options.seed
    monte_carlo, trajectories, figure_errors, input_warnings, contradictions = {}, {}, [], [], {}
    skipped = {}  # approach -> why its runs cannot be drawn (no sampler): no Monte Carlo, certificates kept
    for k, rep in enumerate(reports):
        network = model.network(rep.controller)
        if (skip := sampling_obstacle(network)) is not None:
            skipped[rep.approach], reports[k] = skip, _note_skipped(rep, skip)
            continue
        middle = network.instances[len(network) // 2].name
        monte_carlo[rep.approach] = simulate(network, runs, model.horizon, rng=seed, initial=model.simulation.initial,
                                             memory_budget_mb=model.simulation.memory_budget_mb, record=middle,
                                             progress=False)
        checked, contradictions[rep.approach] = check_contradictions(rep.guarantees, monte_carlo[rep.approach])
        reports[k] = dataclasses.replace(rep, guarantees=checked)
        if options.out is not None:
            inst = network.instances[network.index(middle)]
            drawn, errors = trajectory_figures(monte_carlo[rep.approach], inst.subsystem, Path(options.out),
                                               rep.approach)
            trajectories.update(drawn)
            figure_errors += errors
        input_warnings += _input_warnings(rep, network, check_input_bounds)
    timings["monte_carlo_s"] = time.perf_counter() - t
    say("Monte Carlo", f"{runs} runs x {len(reports) - len(skipped)} controllers ({timings['monte_carlo_s']:.1f} s)"
        + "".join(f"; [{a}] skipped: {why}" for a, why in skipped.items()))
    witnesses = {}
    if options.witnesses:
        t = time.perf_counter()
        witnesses = _witnesses(model, reports, runs, seed, options.witness_seconds, skipped, say)
        timings["witness_s"] = time.perf_counter() - t
        for k, rep in enumerate(reports):  # a witness above a verified bound contradicts it as well
            if rep.approach in skipped:
                continue
            checked, records = check_contradictions(rep.guarantees, witnesses[rep.approach].as_monte_carlo())
            contradictions[rep.approach] += [dict(r, source="witness") for r in records]
            reports[k] = dataclasses.replace(rep, guarantees=checked)
        say("witnesses", "; ".join(f"[{a}] {w.describe()}" for a, w in witnesses.items())
            + f" ({timings['witness_s']:.1f} s)")
    timings["total_s"] = time.perf_counter() - started
    published = check_published() if is_paper_case_study(model.network()) else None
    data = summary(model, reports, monte_carlo, published, timings, domain, contradictions)
    for g in data["guarantees"]:
        w = witnesses.get(g["approach"]) if g["semantics"] == "sound-union" else None
        g["witness"] = None if w is None else w.to_dict()
        g["bracket"] = None if w is None else [w.lower_bound, g["failure_probability_upper_bound"]
                                               if g["status"] == "verified" else 1.0]
    data["input_warnings"] = input_warnings
    data["monte_carlo_skipped"] = skipped
    data["local_problems"] = {rep.approach: dataclasses.asdict(rep.stats) for rep in reports}
    data["synthesis"] = synthesis
    figures = {}
    if options.out is not None:  # the summary figures first, then the runs
        figures, errors = report_figures(data, reports, model, Path(options.out))
        figures.update(trajectories)
        figure_errors += errors
    if figure_errors:
        data["figure_errors"] = figure_errors
    return RunResult(model, tuple(reports), monte_carlo, data, figures)


def _note_skipped(rep, why):
    """``rep`` with "Monte Carlo skipped: why" among the warnings of each guarantee (the summary and report show it)."""
    return dataclasses.replace(rep, guarantees=[dataclasses.replace(g, warnings=g.warnings + (
        f"Monte Carlo skipped: {why}",)) for g in rep.guarantees])


def _witnesses(model, reports, runs, seed, max_seconds, skipped=(), say=None) -> dict:
    """Per approach, a witness (SPEC 7.1) for the event its sound guarantee bounds (none for the
    approaches in ``skipped``, whose runs cannot be drawn); ``say(phase, message)`` hears the search."""
    from ..theory.events import Event
    from ..analysis.witness import find_witness

    out = {}
    for k, rep in enumerate(reports):
        if rep.approach in skipped:
            continue
        sound = rep.guarantees[0]
        out[rep.approach] = find_witness(model.network(rep.controller), model.horizon, Event(sound.event_id),
                                         runs=runs, rng=[seed, k], max_seconds=max_seconds,
                                         progress=None if say is None else
                                         (lambda message, a=rep.approach: say("witnesses", f"[{a}] {message}")))
    return out


def _input_warnings(rep, network, check_input_bounds) -> list[str]:
    inst = network.instances[0]
    if not inst.subsystem.inputs:
        return []
    return [f"controller {rep.approach}: {check.input} is not certified within its {check.side} bound "
            f"{check.bound:g} on X x W; worst value {check.worst_value:.4g} at {check.worst_point}"
            for check in check_input_bounds(inst.subsystem, inst.estimator, inst.controller) if not check.certified]


def write_outputs(result: RunResult, out) -> tuple[Path, Path]:
    """``report.md``, ``report.html`` and ``summary.json`` in ``out``; returns the report and summary paths.

    ``result`` is :func:`run`'s result; ``out`` is created if needed."""
    from ..interfaces.report import html_report, markdown

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.md").write_text(markdown(result.summary, result.figures))
    (out / "report.html").write_text(html_report(result.summary, result.figures), encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(result.summary, indent=2, default=str))
    return out / "report.html", out / "summary.json"


def guarantee_text(g: dict) -> str:
    """The number of one guarantee in words: a certified bound, the paper's formula, or why there is none.

    ``g`` is one guarantee of the summary (:meth:`~netbarrier.theory.composition.Guarantee.to_dict`)."""
    if g["status"] == "small-gain-violated" and g["constants"].get("cycle"):
        cycle = g["constants"]["cycle"]
        names = " -> ".join(cycle[:4] + (["..."] if len(cycle) > 4 else []) + cycle[:1])
        return f"cycle {names} ({len(cycle)} instances) has gain {g['constants']['max_cycle_gain']:.4g} >= 1"
    if g["semantics"] == "paper-max":
        value = g["paper_formula_safety"]
        return "-" if value is None else (f"paper's formula gives safety {value:.6g} (failure "
                                          f"{g['paper_formula_failure']:.6g}; NOT a guarantee: SPEC 4.1)")
    witness = g.get("witness")
    seen = "" if not witness else f"; witnessed failure >= {witness['lower_bound']:.3g} (statistical)"
    if g["status"] == "verified":
        return (f"safety >= {g['safety_probability_lower_bound']!r} (failure <= "
                f"{g['failure_probability_upper_bound']!r}, {g['theorem']}{seen})")
    return "no guarantee" + seen
