"""The design job's text: the header of controller.toml and ``controller_report.md`` (published vs designed).

Every printed bound is rounded upward (SPEC 5); a witness is labelled statistical, never a
guarantee; a law whose certificate did not validate shows no number.
"""

from __future__ import annotations

from pathlib import Path

from ..enums import BoundSide
from ..math.rounding import format_bound

__all__ = ["bound_text", "controller_header", "design_figures", "design_markdown"]


def bound_text(law) -> str:
    """The validated bound of ``law`` (a :class:`~netbarrier.orchestration.design.LawReport`) in words,
    rounded up, with its truncation radius; "none (why)" when the certificate did not validate, and
    "1 (no useful bound)" when it validated only the trivial bound."""
    if not law.verified:
        return f"none ({law.score.reason})"
    radius = "" if law.score.radius is None else f", c = {law.score.radius:.4g}"
    useless = " (no useful bound)" if law.bound >= 1 else ""
    return f"{format_bound(law.bound, BoundSide.UPPER, 3)}{useless}{radius}"


def _gains(law) -> str:
    return "; ".join(f"{t}: " + ", ".join(f"{n} = {v:.6g}" for n, v in g.items()) for t, g in law.gains.items()) \
        or "(not affine)"


def controller_header(report) -> str:
    """The comment header of controller.toml for the design ``report`` (a
    :class:`~netbarrier.orchestration.design.DesignReport`): the bound, the theorem, the gains."""
    d, m = report.designed, report.model
    lines = [f"netbarrier designed controller (SPEC 6.4) for model {m.name!r} ({m.path}), "
             f"{len(m.instances)} instances, horizon T = {m.horizon}, {report.domain.value} mode",
             f"certified bound: P({d.event}) <= {bound_text(d)} for the whole network",
             "theorem: tube, SPEC 2.4 + sound union (SPEC 4.2), functional truncation; inputs certified in U",
             f"gains: {_gains(d)} (stage: " + ", ".join(f"{t.type_name} {t.best.stage}" for t in report.design.designs)
             + ")"]
    if report.published is not None:
        lines.append(f"published law {report.published.controller!r}: bound {bound_text(report.published)}")
    lines += _estimator_lines(report)
    lines.append("This header is a comment, never read back: `netbarrier verify --saved-controller DIR MODEL` "
                 "recomputes the certificate.")
    return "\n".join(lines)


def _gain_text(gain) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{float(v):.6g}" for v in row) + "]" for row in gain) + "]"


def _estimator_lines(report) -> list[str]:
    """The header's lines on the designed estimator gains (none when the estimator was not designed)."""
    d, p = report.designed, report.published
    if not report.design.estimators or d.estimators is None:
        return []
    out = []
    for type_name, (gain, contraction) in d.estimators.items():
        model_gain = next((t.model_gain for t in report.design.designs if t.type_name == type_name), None)
        out.append(f"estimator (type {type_name}): designed Luenberger gain K = {_gain_text(gain)}"
                   + ("" if model_gain is None else f" (the model's K = {_gain_text(model_gain)})"))
        out.append(f"  error dynamics A - K C {'certified' if contraction.verified else 'NOT certified'}: "
                   f"{contraction.reason}")
    if p is not None and p.estimators is not None:
        out.append("the published law is judged with the model's gain, the designed law with the designed gain")
    return out


def _estimator_cell(law) -> str:
    if law.estimators is None:
        return "-"
    return "; ".join(f"{t}: K = {_gain_text(g)}" for t, (g, _) in law.estimators.items()) or "(no Luenberger gain)"


def _contraction_cell(law) -> str:
    if law.estimators is None:
        return "-"
    return "; ".join(f"{t}: {c.reason}" for t, (_, c) in law.estimators.items()) or "-"


def _frequency(law) -> str:
    if law.monte_carlo is None:
        return "not simulated"
    ev = law.monte_carlo.events[law.event]
    return f"{ev.frequency:.4g} ({ev.count}/{ev.runs} runs; 95 % upper {ev.upper_bound:.3g})"


def _witness(law) -> str:
    return "not searched" if law.witness is None else law.witness.describe()


def design_figures(report, out) -> tuple[dict, list]:
    """The trajectories of the recorded runs of each law of the design ``report`` (``trajectories_<label>.png``
    and the state plane, in the directory ``out``): ``({title: path}, errors)``."""
    from .figures import trajectory_figures

    figures, errors = {}, []
    for law in (report.published, report.designed):
        if law is None or law.monte_carlo is None or law.monte_carlo.states is None:
            continue
        made, failed = trajectory_figures(law.monte_carlo, law.recorded, out, law.label)
        figures.update(made)
        errors += failed
    return figures, errors


def design_markdown(report, figures=None) -> str:
    """``controller_report.md`` of the design ``report``: published and designed law side by side
    (bound, witness, Monte Carlo frequency, gains, and with a designed estimator both estimator gains and
    their certified error contractions), every stage's best candidate per type, and the ``figures``
    (``{title: path}``, linked by file name)."""
    laws = [law for law in (report.published, report.designed) if law is not None]
    m = report.model
    out = [f"# Controller design: {m.name}", "",
           f"{len(m.instances)} instances, T = {m.horizon}, {report.domain.value} mode. Bounds are validated "
           "network tube certificates (SPEC 2.4, functional truncation, sound union), rounded up; witnesses are "
           "statistical, not guarantees.", "",
           "| | " + " | ".join(f"{law.label} (`{law.controller}`)" for law in laws) + " |",
           "|---|" + "---|" * len(laws)]
    rows = [("certified bound", bound_text), ("event", lambda law: f"`{law.event}`"),
            ("inputs certified in U", lambda law: "yes" if law.input_bounds else "no"),
            ("Monte Carlo frequency", _frequency), ("witness (lower side)", _witness), ("gains", _gains),
            ("laws", lambda law: "; ".join(f"{t}: u = {', '.join(v)}" for t, v in law.laws.items()))]
    if report.design.estimators:  # the estimator was designed too: both gains side by side
        rows[-1:-1] = [("estimator gain", _estimator_cell), ("error contraction (exact)", _contraction_cell)]
    for title, cell in rows:
        out.append(f"| {title} | " + " | ".join(cell(law).replace("|", "/") for law in laws) + " |")
    out += ["", "## Stages (best candidate of each, per type)", "",
            "| type | stage | bound | c | coefficients |", "|---|---|---|---|---|"]
    for t in report.design.designs:
        for c in t.candidates:
            bound = format_bound(c.score.bound, BoundSide.UPPER, 3) if c.score.verified else "none"
            radius = f"{c.score.radius:.4g}" if c.score.radius is not None else "-"
            coeffs = ", ".join(f"{n} = {v:.6g}" for n, v in zip(t.names, c.coefficients[0]))
            if c.estimator_gain is not None:
                coeffs += f"; K = {_gain_text(c.estimator_gain)}"
            out.append(f"| {t.type_name} | {c.stage}{' (chosen)' if c is t.best else ''} | {bound} | {radius} | "
                       f"{coeffs} |")
        out.append(f"| {t.type_name} | | {t.evaluations} evaluations, {t.seconds:.1f} s | | |")
    s = report.seconds
    out += ["", f"Design {s['design']:.1f} s, judgement (certificates, Monte Carlo, witnesses) {s['judge']:.1f} s."]
    if figures:
        out += ["", "## Trajectories (recorded Monte Carlo runs)", ""]
        out += [f"![{title}]({Path(path).name})" for title, path in figures.items()]
    return "\n".join(out) + "\n"
