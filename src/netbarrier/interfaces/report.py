"""The Markdown/HTML reports and the terminal words of a run (edge layer: formatting only).

Everything here reads a :class:`~netbarrier.orchestration.result.RunResult` (its typed records;
``summary.json`` is the result's own :meth:`~netbarrier.orchestration.result.RunResult.to_json`).
``report.html`` is the template ``templates/report.html`` (:class:`string.Template`) filled by
:func:`html_report`: the summary card (:func:`summary_card`, also what a notebook shows:
``IPython.display.HTML(summary_card(result))``), the tables, the figures embedded as base64 PNG
and the warnings last.  Every string that comes from the model is escaped; the page needs no
network.

Every bound that becomes text is rounded in its safe direction (SPEC 5,
:func:`~netbarrier.math.rounding.format_bound`): failure bounds up, safety bounds down (the
safety from the exact complement of the failure bound, :func:`~netbarrier.math.rounding.format_safety`),
a witnessed lower bound down; the paper's formula's numbers, not guarantees, print the same way.
Digits: the terminal line 10 (failure; the safety 10, or its leading nines plus 10); the card and
the tables 6 (failure; the safety 6, or its nines plus 4), 4 for the constants and the Monte Carlo
bounds, 3 for a witnessed bound.
``summary.json`` keeps full precision.
"""

from __future__ import annotations

import base64
import html
from decimal import Decimal, localcontext
import math
import re
import string
from importlib import resources
from pathlib import Path

from ..enums import (Approach, BoundSide, CertificateKind, CertificateStatus, CompositionSemantics, DomainMode,
                     GuaranteeStatus)
from ..math.rounding import format_bound, format_safety
from ..theory.events import Event
from ..orchestration.result import MEANING, EstimationErrorBound, LocalCertificate

__all__ = ["MEANING", "guarantee_text", "html_report", "markdown", "md_escape", "ordered_figures", "report_warnings",
           "summary_card", "tube_certificates", "verdict_line", "what_to_try", "why_trivial", "excluded_exits"]

UP, DOWN = BoundSide.UPPER, BoundSide.LOWER
REACH_EVENTS = frozenset(e.value for e in Event if e.reach)
TERMINAL_DIGITS = 10  # the terminal line: the failure bound's digits (and those after the safety's nines)


def _up(value, digits=6) -> str:
    """An upper bound (a failure probability, a constant that only makes a bound larger) rounded up."""
    return "-" if value is None else format_bound(value, UP, digits)


def _down(value, digits=6) -> str:
    """A lower bound (a witnessed failure probability, a safety, an unsafe level) rounded down."""
    return "-" if value is None else format_bound(value, DOWN, digits)


def _safety(failure, safety=None, digits=6, failure_digits=4) -> str:
    """The safety ``1 - failure`` rounded down from the exact complement (and at most ``safety``):
    ``digits`` significant digits, or the leading nines plus ``failure_digits``
    (:func:`~netbarrier.math.rounding.format_safety`)."""
    if failure is None:
        return "-" if safety is None else _down(safety, digits)
    return format_safety(failure, digits, safety, failure_digits)


def _percent_down(failure, safety, digits=4) -> str:
    """``100 (1 - failure)`` in percent, rounded down from the exact complement (and at most ``100 safety``)."""
    with localcontext() as exactly:
        exactly.prec = 2000
        exact = min(Decimal(1) - Decimal(float(failure)), Decimal(float(safety))) * 100
    return format_bound(exact, DOWN, digits)


def _certified_safety(g, digits=6, failure_digits=4) -> str:
    """The certified safety lower bound of a verified sound guarantee ``g``, as text."""
    return _safety(g.failure_probability_upper_bound, g.safety_probability_lower_bound, digits, failure_digits)


def _paper_safety(g, digits=6, failure_digits=4) -> str:
    """The paper's formula's safety number of a paper-max guarantee ``g`` (NOT a guarantee), as text."""
    return _safety(g.paper_formula_failure, g.paper_formula_safety, digits, failure_digits)


def guarantee_text(g) -> str:
    """The number of one guarantee in words: a certified bound, the paper's formula, or why there is none.

    ``g`` is one guarantee of the run (:class:`~netbarrier.orchestration.result.RunGuarantee`)."""
    if g.status is GuaranteeStatus.SMALL_GAIN_VIOLATED and g.constants.get("cycle"):
        cycle = g.constants["cycle"]
        names = " -> ".join(cycle[:4] + (["..."] if len(cycle) > 4 else []) + cycle[:1])
        return f"cycle {names} ({len(cycle)} instances) has gain {_down(g.constants['max_cycle_gain'], 4)} >= 1"
    if g.semantics is CompositionSemantics.PAPER_MAX:
        value = g.paper_formula_safety
        return "-" if value is None else (f"paper's formula gives safety {_paper_safety(g, 6)} (failure "
                                          f"{_up(g.paper_formula_failure)}; NOT a guarantee: SPEC 4.1)")
    witness = g.witness
    seen = "" if witness is None else f"; witnessed failure >= {_down(witness.lower_bound, 3)} (statistical)"
    if g.verified:
        return (f"{_success(g)} >= {_certified_safety(g, TERMINAL_DIGITS, TERMINAL_DIGITS)} (failure <= "
                f"{_up(g.failure_probability_upper_bound, TERMINAL_DIGITS)}, {g.theorem}{seen})")
    return "no guarantee" + seen


def _success(g) -> str:
    """What the complement of ``g``'s event is called: "reach-avoid" for a target (SPEC 2.7), else "safety"."""
    return "reach-avoid" if g.event_id in REACH_EVENTS else "safety"


def verdict_line(g, strong=str, text=str) -> str:
    """The one-line verdict of a sound guarantee ``g``: guarantee or not, the bound, the event, the theorem.

    It opens ``report.md`` and the summary card of ``report.html`` (the same words); ``strong``
    marks a number (bold in either) and ``text`` escapes the words around it (plain by default)."""
    words = BADGES.get(g.status, (str(g.status),))[0]
    if g.verified:
        return (text(f"Approach {g.approach}: Certified: the {_success(g)} probability is at least ")
                + strong(_certified_safety(g)) + text(", the failure probability at most ")
                + strong(_up(g.failure_probability_upper_bound)) + text(f', for the event "{g.event}" ({g.theorem}).'))
    return text(f'Approach {g.approach}: No guarantee ({words}): nothing below 1 is certified for the event '
                f'"{g.event}" ({g.theorem}).')


def excluded_exits(g, result) -> str | None:
    """What the Monte Carlo saw outside an assumed-mode bound (issue 33): one sentence with the frequency of
    the exits the bound does not count and what it means, or None.

    Parameters
    ----------
    g : RunGuarantee
        A guarantee of ``result``; only a verified sound one in assumed mode has such a sentence.
    result : RunResult
        The run, whose Monte Carlo of ``g``'s approach may have left ``X``.
    """
    if result.domain is not DomainMode.ASSUMED or not (g.sound and g.verified):
        return None
    mc = result.monte_carlo.get(g.approach)
    exits = None if mc is None else mc.events.get(Event.DOMAIN_EXIT.value)
    if exits is None or exits.count == 0:
        return None
    return (f"Approach {g.approach}: the Monte Carlo left the state set X in {exits.count} of {exits.runs} runs "
            f"({exits.frequency:.3g}): assumed mode does not count leaving X as a failure, so the bound above says "
            f"nothing about those runs (where X's boundary is a physical failure, such as a gap of 0, run with "
            f"--domain strict or make it part of the unsafe set).")


def _verdict_lines(result, strong=str, text=str) -> list[str]:
    """The verdict of each approach's best sound guarantee (:func:`verdict_line`), each followed by what the
    Monte Carlo saw outside an assumed-mode bound (:func:`excluded_exits`), or why there is none."""
    if result.failure:
        return [text(f"No guarantee: {result.failure}")]
    lines = []
    for g in _best_sound(result):
        lines.append(verdict_line(g, strong, text))
        note = excluded_exits(g, result)
        if note is not None:
            lines.append(text(note))
    return lines or [text("No guarantee: no sound guarantee was computed.")]


def tube_certificates(result) -> list[tuple]:
    """``(guarantee, tube)`` per sound guarantee of ``result`` that a network tube certificate
    (SPEC 2.4) gives: ``tube`` is that certificate's dictionary (``constants["tube"]``)."""
    return [(g, g.constants["tube"]) for g in result.guarantees
            if g.sound and g.verified and (g.constants or {}).get("kind") == CertificateKind.TUBE and g.constants.get("tube")]


def _certificate_status(value):
    """``value`` (a status as the tube's dictionary writes it) as a :class:`CertificateStatus`, else as it is."""
    try:
        return CertificateStatus.parse(value, "tube status")
    except ValueError:
        return value


def _tube_instances(tube) -> int | None:
    members = tube.get("members") or []
    return sum(len(m) for m in members) or None


def _tube_radius(tube) -> str:
    radius = tube.get("radius")
    if isinstance(radius, dict):
        return ", ".join(f"{k} = {_fmt(v, 4)}" for k, v in radius.items())
    return _fmt(radius, 4)


def _point(witness) -> str:
    """``(x0, xh0)`` of a witness's first point, as text (the coordinates of a point, not bounds)."""
    p = witness.points[0]
    names = list(p.states) + p.estimates
    return "(" + ", ".join(f"{n} = {v:.4g}" for n, v in zip(names, list(p.x0) + list(p.xh0))) + ")"


def _fmt(value, digits=6):
    """A number that is not a bound (a parameter, a coordinate, seconds), to ``digits`` digits."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


_MD_SPECIAL = re.compile(r"[\\`*\[\]|~]|(?<![^\W_])_|_(?![^\W_])")


def md_escape(value) -> str:
    """``value`` (text from the model: names, reasons) as Markdown that renders literally: ``&`` and ``<`` as
    entities (no tag can open, so ``>`` stays readable, as in ``car1 -> car2``, but at the start, where it
    would open a quote), the Markdown punctuation (and a table's ``|``) backslash-escaped; an underscore
    inside a word cannot start emphasis and is left as it is."""
    out = ("" if value is None else str(value)).replace("&", "&amp;").replace("<", "&lt;")
    out = _MD_SPECIAL.sub(lambda m: "\\" + m.group(0), out).replace("\n", " ")
    return "&gt;" + out[1:] if out.startswith(">") else out


def _md_code(value) -> str:
    """``value`` as a Markdown code span (fenced by more backticks than it holds; a table's ``|`` escaped)."""
    value = "" if value is None else str(value)
    ticks = "`" * (max((len(r) for r in re.findall(r"`+", value)), default=0) + 1)
    pad = " " if value.startswith("`") or value.endswith("`") else ""
    return f"{ticks}{pad}{value}{pad}{ticks}"


def _md_fence(value) -> str:
    """A fenced code block that holds ``value`` literally (the fence longer than any backtick run in it)."""
    value = "" if value is None else str(value)
    fence = "`" * max(3, max((len(r) for r in re.findall(r"`+", value)), default=0) + 1)
    return f"{fence}\n{value}\n{fence}"


def report_warnings(result) -> list[str]:
    """Every warning of a run: the guarantees', unverified certificates, inputs, failed figures.

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`."""
    warnings = sorted({w for g in result.guarantees for w in g.warnings})
    for s in result.local_certificates:
        if s.status is CertificateStatus.NO_USEFUL_BOUND:
            warnings.append(f"no certificate: {s.type_name} approach {s.approach}: {s.reason}")
        elif s.status is CertificateStatus.UNAVAILABLE:  # not searched (skipped, or the kind does not apply)
            warnings.append(f"not searched: {s.type_name} approach {s.approach} ({s.kind}): {s.reason}")
        elif not s.verified:
            warnings.append(f"unverified certificate: {s.type_name} approach {s.approach}: {s.reason}")
    return warnings + list(result.input_warnings) + list(result.figure_errors)


def markdown(result) -> str:
    """``report.md``: the verdict, the model, the guarantees table, the local certificates, the Monte
    Carlo and the warnings.

    It opens with the one-line verdict of each approach (:func:`verdict_line`, the words of the
    HTML summary card).  Every string from the model is escaped so that it renders literally
    (:func:`md_escape`).  ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`;
    its ``figures`` (``{title: PNG path}``) are linked in the report's order (:func:`ordered_figures`).
    """
    verdicts = _verdict_lines(result, strong=lambda n: f"**{n}**", text=md_escape)
    lines = [f"# netbarrier report: {md_escape(result.model_name)}", ""] + [f"* {v}" for v in verdicts] + [
             "", f"Model file {_md_code(result.model_file)}, approaches {md_escape(', '.join(result.approaches))}, "
             f"domain mode {_md_code(result.domain)}.", "", "## The model", "", _md_fence(result.model_text), "",
             "## Guarantees", "",
             "| approach | semantics | status | event | delta (certificate part) | theta (estimation part) | "
             "failure bound delta + theta | safety | witnessed failure (statistical) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for g in result.guarantees:
        if g.sound:
            failure = g.failure_probability_upper_bound
            safety = "-" if failure is None else f">= {_certified_safety(g)} (certified)"
        else:
            failure = g.paper_formula_failure
            safety = "-" if failure is None else f"{_paper_safety(g)} (paper's formula, NOT a guarantee)"
        seen = "-" if g.witness is None else f">= {_down(g.witness.lower_bound, 3)} from {md_escape(_point(g.witness))}"
        lines.append(f"| {g.approach} | {g.semantics} | {g.status} | {md_escape(g.event)} | {_up(g.delta)} | "
                     f"{_up(g.theta)} | {_up(failure)} | {safety} | {seen} |")
    lines += ["", "What each semantics means:", ""]
    lines += [f"* **{k}**: {md_escape(v)}." for k, v in MEANING.items()]
    lines += ["", "## Local certificates", "",
              "Approach B's SPSF bounds the estimation error (eps_phi, c, theta_i); a network tube certificate "
              "(SPEC 2.4) covers every instance at once (its delta in the delta_i column is the whole network's).",
              "", "| " + " | ".join(MD_CERTIFICATE_COLUMNS) + " |", "|" + "---|" * len(MD_CERTIFICATE_COLUMNS)]
    lines += ["| " + " | ".join(row) + " |" for row in _md_certificate_rows(result)]
    rungs = rung_lines(result)
    lines += ["", "Each rung of the local searches (degree, κ̃, size and seconds; a ladder stops at the first rung "
              "whose validated bound is no better than the last):", ""] + [f"* {md_escape(t)}" for t in rungs] \
        if rungs else []
    tried = kinds_tried_lines(result)
    lines += ["", "Every kind searched per subsystem (the smallest verified bound is used, SPEC 2.6):", ""] + \
        [f"* {md_escape(t)}" for t in tried] if tried else []
    pub = result.published
    lines += [] if pub is None else ["", "## The paper's printed numbers", "",
              f"* Theorem 3.3 with the printed constants gives delta = {_up(pub.delta.value, 5)}, i.e. "
              f"{_percent_down(pub.delta.value, pub.implied_safety_A)} % (printed {100 * pub.printed_safety_A:.2f} %); "
              f"this number rests on the paper-max composition.",
              f"* Theorem 3.6 with the printed SSF constants gives theta = {_up(pub.theta.value, 4)}, not the "
              f"printed {pub.printed_theta}; the printed {100 * pub.printed_safety_B:.2f} % equals "
              f"1 - delta - {pub.printed_theta}.",
              f"* The printed M fails its LMI: lambda_min = {pub.ssf_lmi_min_eigenvalue:.3g}; the smallest "
              f"feasible mu is {pub.smallest_feasible_mu:.3f}; lambda_min(M) = {pub.M_min_eigenvalue:.3g} "
              f"supports eps(s) = {pub.supported_eps_coefficient:.3g} s^2, not 0.3 s^2."]
    lines += [] if pub is None else [f"* {line}" for line in ours_versus_printed(result)]
    lines += ["", "## Monte Carlo versus bounds", ""]
    for approach, mc in result.monte_carlo.items():
        lines += [f"Controller {approach}: {mc.runs} runs of T = {mc.horizon}.", "",
                  "| event | frequency | Clopper-Pearson upper (95 %) |", "|---|---|---|"]
        for name, ev in mc.events.items():
            lines.append(f"| {md_escape(name)} | {ev.frequency:.4g} | {_up(ev.upper_bound, 4)} |")
        checks = []
        for c in mc.contradictions:
            verdict = "CONTRADICTED (a bug): no guarantee is given" if c.contradicted else "consistent"
            source = "the witness's fresh runs" if c.source == "witness" else "the Monte Carlo"
            checks.append(f"\n{c.semantics} bound {_up(c.bound, 4)} vs {_md_code(c.event)} frequency "
                          f"{c.frequency:.4g} in {source}: {verdict}.")
        lines += checks
        lines.append("")
    if result.figures:
        lines += ["## Figures", ""]
        lines += [f"![{md_escape(name)}]({Path(path).name})" for name, path in ordered_figures(result.figures)]
    warnings = report_warnings(result)
    if warnings:
        lines += ["", "## Warnings", ""] + [f"* {md_escape(w)}" for w in warnings]
    return "\n".join(lines) + "\n"


def rung_lines(result) -> list[str]:
    """One line per local barrier certificate whose search kept its rungs (``solver["rungs"]``): each rung's degree,
    κ̃, status or ``delta_i``, variables, largest Gram block solved (``/`` the full one when smaller) and
    seconds.  ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`."""
    out = []
    for s in result.local_certificates:
        rungs = (s.solver or {}).get("rungs") or []
        parts = []
        for r in rungs:
            bound = f"δ_i = {_up(r['delta_i'], 4)}" if r.get("delta_i") is not None else r.get("status", "")
            block = r.get("largest_block")
            full = r.get("full_block")
            size = "-" if block is None else (f"{block}" if full in (None, block) else f"{block}/{full}")
            parts.append(f"degree {r.get('degree')}, κ̃ {r.get('kappa'):g}: {bound}, {r.get('variables') or '-'} "
                         f"variables, block {size}, {r.get('solves', 0)} solves, {r.get('total_s') or 0:.2f} s")
        if parts:
            out.append(f"{_label(s)}, approach {s.approach}: " + "; ".join(parts))
    return out


def kinds_tried_lines(result) -> list[str]:
    """One line per distinct subsystem that had several kinds searched: each kind's status, ``delta_i`` and
    seconds, and why a kind failed or was skipped.  ``result`` is the run's
    :class:`~netbarrier.orchestration.result.RunResult`."""
    out = []
    for s in result.local_certificates:
        if len(s.kinds_tried) < 2:
            continue
        parts = []
        for k in s.kinds_tried:
            bound = f"δ_i = {_up(k['delta_i'], 4)}" if k.get("delta_i") is not None else k["status"]
            why = "" if k.get("delta_i") is not None else f" ({k.get('reason', '')})"
            parts.append(f"{k['kind']}: {bound}, {k.get('seconds') or 0:.2f} s{why}")
        out.append(f"{_label(s)}, approach {s.approach} (used: {s.kind}): " + "; ".join(parts))
    return out


MD_CERTIFICATE_COLUMNS = ("type", "approach", "kind", "instances", "status", "degree", "gamma", "psi_eff", "delta_i",
                          "eps_phi", "c", "theta_i", "solve s")


def _md_certificate_rows(result) -> list[list[str]]:
    """The rows of report.md's local-certificates table, one cell per column of
    :data:`MD_CERTIFICATE_COLUMNS`: the barriers, approach B's SPSF and the network tube."""
    rows = []
    for s in result.subsystems:
        if isinstance(s, LocalCertificate):
            rows.append([md_escape(s.type_name), str(s.approach), str(s.kind), str(s.instances), str(s.status),
                         str(s.degree), _up(s.gamma, 4), _up(s.psi_effective, 4), _up(s.delta_i), "-", "-", "-",
                         f"{s.solve_s:.2f}"])
        else:
            twin = next((c for c in result.local_certificates if c.approach is s.approach
                         and c.type_name == s.type_name and (c.parameters or {}) == (s.parameters or {})), None)
            theta = None if s.theta is None else s.theta.value
            rows.append([md_escape(_label(s)), str(s.approach), "SPSF", "-" if twin is None else str(twin.instances),
                         str(s.status), "2", "-", "-", "-", _down(s.eps_phi, 4), _up(s.c, 4),
                         _up(theta) if theta is not None else ("-" if s.verified else "1 (no bound)"), "-"])
    for g, tube in tube_certificates(result):
        seconds = (tube.get("timings") or {}).get("total")
        rows.append(["network (every type)", str(g.approach), f"tube ({md_escape(tube.get('truncation', ''))})",
                     _fmt(_tube_instances(tube)), md_escape(tube.get("status", "")), "-", "-", "-",
                     f"{_up(tube.get('delta'))} (network)", "-", "-", "-",
                     "-" if seconds is None else f"{seconds:.2f}"])
    return rows


# ------------------------------------------------------------------ HTML
def _e(value) -> str:
    """Escaped text of anything (model names and every other model string are user input)."""
    return html.escape("" if value is None else str(value), quote=True)


def _num(value, digits=4) -> str:
    if value is None:
        return "&ndash;"
    if isinstance(value, bool):
        return _e(value)
    if isinstance(value, int):
        return f"{value:,}".replace(",", "&#8239;")
    if isinstance(value, float):
        return _e(f"{value:.{digits}g}")
    return _e(value)


def _hup(value, digits=6) -> str:
    """HTML of an upper bound rounded up (:func:`_up`); a dash for None."""
    return "&ndash;" if value is None else _e(_up(value, digits))


def _hdown(value, digits=6) -> str:
    """HTML of a lower bound rounded down (:func:`_down`); a dash for None."""
    return "&ndash;" if value is None else _e(_down(value, digits))


def _table(headers, rows, classes=None, compact=False) -> str:
    """``<table>`` from escaped cells; a cell given as ``(css class, text)`` gets that class (``num``:
    right-aligned; ``text``/``wide``: a minimum width) and ``classes`` gives each row's class."""
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = []
    for k, row in enumerate(rows):
        cells = []
        for cell in row:
            if isinstance(cell, tuple):
                cells.append(f'<td class="{cell[0]}">{cell[1]}</td>')
            else:
                cells.append(f"<td>{cell}</td>")
        cls = classes[k] if classes and classes[k] else None
        body.append((f'<tr class="{cls}">' if cls else "<tr>") + "".join(cells) + "</tr>")
    table = '<table class="compact">' if compact else "<table>"
    return f'<div class="tablewrap">{table}<thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


# keyed by the guarantee statuses; a certificate status of the same value finds the same badge
BADGES = {GuaranteeStatus.VERIFIED: ("certified", "ok"),
          GuaranteeStatus.NO_USEFUL_BOUND: ("no useful bound", "warn"),
          GuaranteeStatus.UNVERIFIED: ("unverified", "bad"), GuaranteeStatus.CONTRADICTED: ("CONTRADICTED", "bad"),
          GuaranteeStatus.REFUSED: ("refused", "bad"), GuaranteeStatus.COMPUTED_UNSOUND: ("paper's formula", "muted"),
          GuaranteeStatus.SMALL_GAIN_VIOLATED: ("small-gain violated", "muted"),
          GuaranteeStatus.NOT_APPLICABLE: ("not applicable", "muted")}


def _badge(status, inline=False) -> str:
    text, kind = BADGES.get(status, (status, "muted"))
    if inline:
        colors = {"ok": ("#1e7b34", "#e3f4e7"), "warn": ("#8a5a00", "#fff3d6"), "bad": ("#a11d1d", "#fbe5e5"),
                  "muted": ("#5b6472", "#eef1f5")}[kind]
        return (f'<span style="display:inline-block;padding:1px 8px;border-radius:10px;font-size:12px;'
                f'font-weight:600;color:{colors[0]};background:{colors[1]}">{_e(text)}</span>')
    return f'<span class="badge {kind}">{_e(text)}</span>'




def _instances(result) -> int | None:
    if result.instances is not None:
        return result.instances
    first = result.approaches[0] if result.approaches else None
    counts = [s.instances or 0 for s in result.local_certificates if s.approach is first]
    return sum(counts) or None


def _horizon(result):
    if result.horizon is not None:
        return result.horizon
    for block in result.monte_carlo.values():
        return block.horizon
    return None


def _locals_of(result, approach) -> list:
    return [s for s in result.local_certificates if s.approach is approach]


def _spsf_of(result, approach) -> list:
    return [s for s in result.estimation_errors if s.approach is approach]


def _label(entry) -> str:
    params = entry.parameters or {}
    extra = ", ".join(f"{k} = {_fmt(v, 4)}" for k, v in params.items())
    return entry.type_name + (f" ({extra})" if extra else "")


def why_trivial(g, result) -> list[str]:
    """Why a sound guarantee hands out no useful number, one plain sentence per cause (text).

    ``g`` is one guarantee (:class:`~netbarrier.orchestration.result.RunGuarantee`) of the run
    ``result`` (:class:`~netbarrier.orchestration.result.RunResult`)."""
    status, constants = g.status, g.constants or {}
    if status is GuaranteeStatus.REFUSED:
        return [f"refused: {p}" for p in constants.get("range_problems", [])]
    if status is GuaranteeStatus.UNVERIFIED:
        return [u if u.startswith("tube: ") else f"unverified local certificate {u}"
                for u in constants.get("unverified", [])]
    if status is GuaranteeStatus.CONTRADICTED:
        return [w for w in g.warnings if w.startswith("CONTRADICTED")]
    if status is not GuaranteeStatus.NO_USEFUL_BOUND:
        return []
    out = [u if u.startswith("tube: ") else f"local search {u}" for u in constants.get("no_useful_bound", [])]
    strict = result.domain is DomainMode.STRICT
    locs = _locals_of(result, g.approach)
    thetas = {}
    for s in _spsf_of(result, g.approach):
        value = None if not s.verified or s.theta is None else s.theta.value
        thetas[_label(s)] = 1.0 if value is None else value
        if not s.verified:
            out.append(f"{_label(s)}: no estimation-error bound, θ_i = 1 ({s.reason})")
    total, barrier, local_useful, pair_useful = 0.0, 0.0, True, True
    for c in constants.get("per_certificate", []):
        entry = locs[c["index"]] if c["index"] < len(locs) else None
        name, degree = ("?", "?") if entry is None else (_label(entry), entry.degree)
        gamma, lam = c.get("gamma"), c.get("lambda")
        if gamma is not None and lam is not None and gamma >= lam:
            out.append(f"{name}: γ = {gamma:.6g} ≥ λ = {lam:.6g}, so the barrier cannot separate X_a from X_b"
                       + (" and the exits" if strict else "") + f" at degree {degree}")
        elif c["delta_i"] >= 1:
            out.append(f"{name}: δ_i = (γ + T·ψ_eff)/λ ≥ 1 (γ = {gamma:.4g}, "
                       f"ψ_eff = {c.get('psi_effective'):.4g})")
        theta = thetas.get(name, 0.0)
        local_useful = local_useful and c["delta_i"] < 1
        pair_useful = pair_useful and c["delta_i"] + theta < 1
        barrier += c["count"] * c["delta_i"]
        total += c["count"] * (c["delta_i"] + theta)
    n = sum(c["count"] for c in constants.get("per_certificate", []))

    def union(part, amount, note=""):
        mean = amount / n
        useful = math.ceil(1 / mean) - 1 if mean > 0 else 0
        tail = f"; useful up to N = {useful}" if useful >= 1 else "; no N gives a bound < 1"
        out.append(f"union bound{note}: {part} = {n} × {_up(mean, 4)} = {_up(amount, 4)} ≥ 1{tail}")

    if n and local_useful and barrier >= 1:  # every local bound is useful, their sum is not
        union("N·δ_i", barrier, " (even with θ_i = 0)" if thetas else "")
    elif n and thetas and pair_useful and total >= 1:
        union("N·(δ_i + θ_i)", total)
    return out


def what_to_try(g, result) -> list[str]:
    """Short suggestions for a trivial or unverified sound guarantee ``g`` (a
    :class:`~netbarrier.orchestration.result.RunGuarantee`) of the run ``result`` (text)."""
    reasons = " ".join(why_trivial(g, result))
    tips = []
    if "cannot separate" in reasons:
        tips.append('a higher certificate.degree' + (', or domain = "assumed" (exits not certified)'
                                                     if result.domain is DomainMode.STRICT else ""))
    if "θ_i = 1" in reasons and "initial" in reasons:
        tips.append("bound the initial estimation error with sets.initial_error")
    if "union bound" in reasons and "useful up to" in reasons:
        tips.append("fewer instances, or a smaller local δ_i")
    if g.status is GuaranteeStatus.UNVERIFIED:
        tips.append("see the local certificates table for the failing condition")
    return tips


def _best_sound(result) -> list:
    """Per (approach, event) the sound guarantee with the smallest verified failure bound."""
    best: dict = {}
    for g in result.guarantees:
        if not g.sound:
            continue
        key = (g.approach, g.event_id)
        old = best.get(key)
        value = g.failure_probability_upper_bound if g.verified else None
        old_value = None if old is None or not old.verified else old.failure_probability_upper_bound
        if old is None or (value is not None and (old_value is None or value < old_value)):
            best[key] = g
    return list(best.values())


def _bracket_bar(lo: float, hi: float, certified: bool) -> str:
    """A small inline bar on [0, 1]: the bracket of a failure probability."""
    lo, hi = max(0.0, min(1.0, lo)), max(0.0, min(1.0, hi))
    color = "#4a86c8" if certified else "#b8bec7"
    return ('<div style="position:relative;height:12px;background:#eef1f5;border-radius:6px;margin:6px 0 2px;'
            'max-width:520px" title="failure probability bracket on [0, 1]">'
            f'<div style="position:absolute;left:{100 * lo:.2f}%;width:{max(0.6, 100 * (hi - lo)):.2f}%;top:0;'
            f'bottom:0;background:{color};border-radius:6px"></div></div>'
            '<div style="display:flex;justify-content:space-between;max-width:520px;font-size:11px;color:#5b6472">'
            '<span>0</span><span>failure probability</span><span>1</span></div>')


def _verdict(g, result) -> str:
    """One approach's block of the summary card (inline styles: it also shows in notebooks)."""
    muted = "color:#5b6472;font-size:13px"
    parts = [f'<div style="font-weight:600;font-size:15px">Approach {_e(g.approach)} {_badge(g.status, True)}'
             f'</div><div style="{muted}">Event: {_e(g.event)}</div>']
    bracket, witness = g.bracket, g.witness
    if bracket:
        lo, hi = bracket
        if witness is None:
            seen = f"at least <b>{_hdown(lo, 3)}</b>"
        elif witness.count == 0:
            seen = (f"at least <b>0</b> (no failure in {witness.runs} runs from the worst initial pair the "
                    f"witness search found, {_e(_point(witness))})")
        else:
            seen = (f"at least <b>{_hdown(lo, 3)}</b>, witnessed (a statistical {100 * witness.confidence:.1f} % "
                    f"Clopper-Pearson lower bound: {witness.count}/{witness.runs} runs from "
                    f"{_e(_point(witness))} failed; not a guarantee)")
        upper = (f"at most <b>{_hup(hi, 6)}</b>, certified" if g.verified
                 else "at most 1 (nothing certified)")
        parts.append(f'<div style="margin-top:4px">Bracket: the failure probability is {seen}, and {upper}.</div>')
        parts.append(_bracket_bar(lo, hi, g.verified))
    for reason in why_trivial(g, result):
        parts.append(f'<div style="{muted}">Why: {_e(reason)}</div>')
    tips = what_to_try(g, result)
    if tips:
        parts.append(f'<div style="{muted}">Try: {_e("; ".join(tips))}.</div>')
    paper = [p for p in result.guarantees if p.semantics is CompositionSemantics.PAPER_MAX and p.approach is g.approach]
    for p in paper:
        if p.paper_formula_safety is not None:
            parts.append(f'<div style="{muted}">Paper-max, for comparison only (NOT a guarantee; bounds the '
                         f'product event "all unsafe at once"): the paper\'s formula gives failure '
                         f'{_hup(p.paper_formula_failure)}, safety {_e(_paper_safety(p))}.</div>')
        else:
            status = BADGES.get(p.status, (p.status,))[0]
            parts.append(f'<div style="{muted}">Paper-max (not a guarantee): {_e(status)}'
                         f'{_e(": " + p.constants["reason"]) if p.constants.get("reason") else ""}.'
                         '</div>')
    return ('<div style="border-top:1px solid #d9dee5;padding:10px 0 4px;margin-top:8px">' + "".join(parts)
            + "</div>")


def _card_verdicts(result) -> str:
    """The card's headline: one verdict line per approach (:func:`verdict_line`, as report.md opens)."""
    lines = _verdict_lines(result, strong=lambda n: f"<b>{_e(n)}</b>", text=_e)
    return "".join(f'<div class="nb-verdict" style="margin-top:6px;font-size:15px">{line}</div>' for line in lines)


DOMAIN_MEANING = {DomainMode.STRICT: "strict (leaving the state set X counts as a failure)",
                  DomainMode.ASSUMED: "assumed (exits from X are not certified; the bound is on failing before any "
                                      "exit)"}


def summary_card(result) -> str:
    """The summary card of a run (HTML with inline styles, so a notebook shows it as the report
    does, ``IPython.display.HTML(summary_card(result))``): model, N, T, domain mode and, per
    approach, its best sound guarantee per event with its bracket in words, why a bound is
    trivial, and the paper-max number labelled as such.

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`.
    """
    box = ('font-family:system-ui,-apple-system,\'Segoe UI\',Roboto,\'DejaVu Sans\',Arial,sans-serif;'
           'border:1px solid #c9d1dc;border-radius:8px;padding:14px 18px;background:#fbfcfe;color:#1d2430;'
           'max-width:1100px;line-height:1.45')
    title = f'<div style="font-size:18px;font-weight:700">netbarrier: {_e(result.model_name)}</div>'
    if result.failure:
        return (f'<div class="nb-card" style="{box}">{title}<div class="nb-verdict" style="color:#a11d1d;'
                f'margin-top:6px">{_verdict_lines(result, text=_e)[0]}</div></div>')
    n, horizon = _instances(result), _horizon(result)
    types = {s.type_name for s in result.local_certificates}
    first = result.approaches[0] if result.approaches else None
    distinct = len({(s.type_name, tuple(sorted((s.parameters or {}).items()))) for s in _locals_of(result, first)})
    facts = [("Model", f'{_e(result.model_name)} <span style="color:#5b6472">({_e(result.model_file)})</span>'),
             ("Instances N", f"{_num(n)} ({distinct} distinct subsystem{'s' if distinct != 1 else ''} of "
                             f"{len(types)} type{'s' if len(types) != 1 else ''})" if n is not None else "&ndash;"),
             ("Horizon T", f"{_num(horizon)} steps"),
             ("Domain mode", _e(DOMAIN_MEANING.get(result.domain, result.domain))),
             ("Approaches", _e(", ".join(result.approaches)))]
    grid = "".join(f'<div style="color:#5b6472;font-size:13px">{k}</div><div>{v}</div>' for k, v in facts)
    blocks = "".join(_verdict(g, result) for g in _best_sound(result))
    return (f'<div class="nb-card" style="{box}">{title}{_card_verdicts(result)}'
            f'<div style="display:grid;grid-template-columns:max-content 1fr;gap:2px 16px;margin-top:8px">{grid}</div>'
            f'{blocks}</div>')


def _delta_kind(g) -> str:
    """Which certificate gave the guarantee's ``delta``, as a small second line of its cell."""
    if g.delta is None:
        return ""
    if (g.constants or {}).get("kind") == CertificateKind.TUBE:
        kind = "tube"
    elif "grid bounds" in (g.theorem or "") and "c-martingale" not in g.theorem:
        kind = "grid"
    elif "grid bounds" in (g.theorem or ""):
        kind = "barrier and grid"
    else:
        kind = "barrier"
    return f"<br><small>{kind}</small>"


def _guarantees_table(result) -> str:
    rows, classes = [], []
    for g in result.guarantees:
        if g.sound:
            failure = _hup(g.failure_probability_upper_bound, 6)
            safety = "&ndash;" if g.failure_probability_upper_bound is None else \
                f"&ge; {_e(_certified_safety(g))}<br><small>certified</small>"
        else:
            failure = _hup(g.paper_formula_failure, 6)
            safety = "&ndash;" if g.paper_formula_failure is None else \
                f"{_e(_paper_safety(g))}<br><small>paper's formula, NOT a guarantee</small>"
        witness = g.witness
        seen = "&ndash;" if witness is None else (f"&ge; {_hdown(witness.lower_bound, 3)} ({witness.count}/"
                                                   f"{witness.runs} runs)<br><small>from {_e(_point(witness))}</small>")
        bracket = "&ndash;" if not g.bracket else f"[{_hdown(g.bracket[0], 3)}, {_hup(g.bracket[1], 6)}]"
        rows.append([_e(g.approach), _e(g.semantics), ("text", f"{_e(g.event)}<br><small><code>"
                                                                 f"{_e(g.event_id)}</code></small>"),
                     _badge(g.status), ("num", _hup(g.delta, 4) + _delta_kind(g)), ("num", _hup(g.theta, 4)),
                     ("num", failure),
                     safety, seen, ("num", bracket)])
        classes.append("certified" if g.sound and g.verified else None)
    meaning = "".join(f"<li><b>{_e(k)}</b>: {_e(v)}.</li>" for k, v in MEANING.items())
    success = "reach-avoid" if any(g.event_id in REACH_EVENTS for g in result.guarantees) else "safety"
    return (_table(["approach", "semantics", "event", "status", "&delta; (certificate)", "&theta; estimation",
                    "failure &le; &delta; + &theta;", success, "witnessed failure (statistical)",
                    "bracket"], rows, classes)
            + '<p class="note">The bracket is [witnessed lower bound, certified upper bound] on the failure '
              "probability of the sound guarantee's event (1 when nothing is certified).</p>"
            + f'<p class="note">What each semantics means:</p><ul class="note">{meaning}</ul>')


KINDS = {Approach.A: "B(x, x&#770;)", Approach.B: "B(x&#770;) + SPSF"}
KINDS_NOTE = ("Certificate kinds: approach A certifies a barrier B(x, x&#770;) on state&ndash;estimate pairs; "
              "approach B a barrier B(x&#770;) on the estimate plus an SPSF that bounds x &minus; x&#770; "
              "(&theta;<sub>i</sub>). &delta;<sub>i</sub> = (&gamma; + T &psi;<sub>eff</sub>)/&lambda; is the local "
              "bound; the binding condition says what keeps a trivial bound at 1.")
MAX_ROWS_PER_TYPE = 25


def _binding(entry, result) -> str:
    """Which condition binds: the validator's reason when trivial or unverified, the union bound
    when the local bound is useful but ``N delta_i`` is not."""
    reason = entry.reason or ""
    if not entry.verified:
        cond = entry.infeasible_condition
        return _e(reason + (f" (condition: {cond})" if cond else ""))
    if entry.useful is False:
        return _e(reason.split("but ", 1)[-1] if "but " in reason else reason)
    g = next((g for g in result.guarantees if g.sound and g.approach is entry.approach), None)
    if g is not None and g.status is GuaranteeStatus.NO_USEFUL_BOUND:
        reasons = why_trivial(g, result)
        parts = []
        if any(w.startswith(_label(entry) + ": no estimation-error") for w in reasons):
            parts.append("&theta;<sub>i</sub> = 1 (no estimation-error bound, below)")
        parts += [_e(w) for w in reasons if w.startswith("union bound")]
        return "local &delta;<sub>i</sub> &lt; 1, but " + "; ".join(parts or ["the network's bound is not"])
    return "none: &delta;<sub>i</sub> &lt; 1"


def _certificates_section(result) -> str:
    by_type: dict = {}
    for s in result.subsystems:
        by_type.setdefault(s.type_name, []).append(s)
    out = []
    for type_name, entries in by_type.items():
        locs = [s for s in entries if isinstance(s, LocalCertificate)]
        spsf = [s for s in entries if isinstance(s, EstimationErrorBound)]
        count = sum(s.instances or 0 for s in locs if s.approach is locs[0].approach) if locs else 0
        out.append(f"<h3>Type {_e(type_name)} <span class=\"note\">({_num(count)} instances)</span></h3>")
        shown = sorted(locs, key=lambda s: (s.approach, -(s.delta_i if s.delta_i is not None else 2.0)))
        per_approach: dict = {}
        for s in shown:
            per_approach.setdefault(s.approach, []).append(s)
        rows, hidden = [], []
        for approach, group in per_approach.items():
            rows += group[:MAX_ROWS_PER_TYPE]
            if len(group) > MAX_ROWS_PER_TYPE:
                deltas = [s.delta_i for s in group if s.delta_i is not None]
                hidden.append(f"approach {approach}: {len(group) - MAX_ROWS_PER_TYPE} more distinct parameter sets "
                              f"not shown (worst first; all are in summary.json)"
                              + (f"; δ_i from {_up(min(deltas), 4)} to {_up(max(deltas), 4)}" if deltas else ""))
        has_params = any(s.parameters for s in rows)
        table = []
        for s in rows:
            kind = KINDS.get(s.approach, _e(s.approach))
            if s.kind is CertificateKind.GRID:  # no barrier: its delta_i is the value iteration's (gamma here)
                kind = "interval Markov chain<br><small>grid, SPEC 2.5</small>"
            elif s.kind is not CertificateKind.BARRIER:
                kind += f"<br><small>{_e(s.kind)}" + (" B<sub>0</sub>..B<sub>T</sub>"
                                                       if s.kind is CertificateKind.TIME_VARYING else "") + "</small>"
            row = [_e(s.approach), ("nowrap", kind)]
            if has_params:
                row.append(_e(", ".join(f"{k} = {_fmt(v, 4)}" for k, v in (s.parameters or {}).items())))
            row += [("num", _num(s.instances)),
                    (_badge(s.status if s.useful else CertificateStatus.NO_USEFUL_BOUND) if s.verified
                     else _badge(s.status)),
                    ("num", _num(s.degree)), ("num", _num(s.kappa)), ("num", _hup(s.gamma, 6)),
                    ("num", _hdown(s.lam, 4)), ("num", _hup(s.psi, 4)), ("num", _hup(s.psi_effective, 4)),
                    ("num", _hup(s.delta_i, 4)), ("text", _binding(s, result)),
                    ("num", f"{s.build_s:.2f} / {s.solve_s:.2f} / {s.verify_s:.2f}"
                            f"<br><small>{_e((s.solver or {}).get('solver', ''))}</small>")]
            table.append(row)
        headers = ["approach", "certificate"] + (["parameters"] if has_params else []) + [
            "instances", "status", "deg", "&kappa;", "&gamma; initial", "&lambda; unsafe",
            "&psi;", "&psi;<sub>eff</sub>", "&delta;<sub>i</sub>", "binding condition",
            "build / solve / verify s"]
        out.append(f'<p class="note">{KINDS_NOTE}</p>' + _table(headers, table))
        out += [f'<p class="note">{_e(h)}</p>' for h in hidden]
        tried = [line for line in kinds_tried_lines(result) if line.startswith(type_name)]
        if tried:
            out.append('<p class="note">Every kind searched (the smallest verified bound is used, SPEC 2.6):</p><ul>'
                       + "".join(f"<li>{_e(t)}</li>" for t in tried) + "</ul>")
        if spsf:
            rows = []
            for s in spsf[:MAX_ROWS_PER_TYPE]:
                theta = None if s.theta is None else s.theta.value
                rows.append([_e(_label(s)), _badge(s.status), ("num", _num(s.epsilon)),
                             ("num", _hdown(s.eps_phi, 4)), ("num", _num(s.mu)),
                             ("num", _hup(s.varrho, 4)), ("num", _hup(s.c, 4)),
                             ("num", _hup(theta, 4) if theta is not None else "1 (no bound)"),
                             ("wide", _e(s.reason))])
            out.append("<p class=\"note\">Approach B's estimation-error bound (SPSF, Theorem 3.6): "
                       "&theta;<sub>i</sub> bounds P(|x &minus; x&#770;| reaches &epsilon; within T).</p>")
            out.append(_table(["subsystem", "status", "&epsilon;", "&epsilon;<sub>&phi;</sub>", "&mu;", "&varrho;",
                               "c", "&theta;<sub>i</sub>", "reason"], rows))
    tubes = tube_certificates(result)
    if tubes:
        rows = [[_e(g.approach), ("nowrap", f"tube<br><small>{_e(t.get('truncation', ''))} truncation</small>"),
                 ("num", _num(_tube_instances(t))), _badge(_certificate_status(t.get("status"))),
                 ("text", _e(_tube_radius(t))), ("num", _hup(t.get("delta"), 6)), ("wide", _e(t.get("reason", ""))),
                 ("num", _fmt((t.get("timings") or {}).get("total"), 3))] for g, t in tubes]
        out.append('<h3>Network tube certificate</h3><p class="note">The tube (SPEC 2.4) covers every instance at '
                   "once: while every noise sample stays within its truncation radius, every state stays in its "
                   "tube, so &delta; is the union bound of the noise-tail events. It is the sound guarantee where "
                   "it beats the union of the local barriers.</p>")
        out.append(_table(["approach", "certificate", "instances", "status", "radius", "&delta; (network)", "reason",
                           "seconds"], rows))
    return "".join(out) or '<p class="note">No local certificates.</p>'


def _monte_carlo_section(result) -> str:
    mc = result.monte_carlo
    if not mc:
        return '<p class="note">No Monte Carlo.</p>'
    approaches = list(mc)
    certified = {(g.approach, g.event_id): g for g in result.guarantees if g.sound}
    first = mc[approaches[0]]
    intro = (f'<p class="note">{_num(first.runs)} runs of T = {_num(first.horizon)} per controller, '
             f"initial pairs drawn from I0. Highlighted: the event each approach certifies, with its bound. "
             f"Each frequency comes with its count and one-sided 95 % Clopper-Pearson upper bound.</p>")
    events = list(first.events)
    rows, classes = [], []
    for name in events:
        row = [("wide", f'{_e(first.events[name].description)}<br><small><code>{_e(name)}</code></small>')]
        hot = False
        for a in approaches:
            ev = mc[a].events.get(name)
            if ev is None:
                row += ["&ndash;", "&ndash;"]
                continue
            g = certified.get((a, name))
            hot = hot or g is not None
            bound = "" if g is None else (f"<b>{_hup(g.failure_probability_upper_bound, 4)}</b>"
                                          if g.verified else "none (1)")
            row += [("num", f"{_num(ev.frequency)} <small>({ev.count}/{ev.runs}; &le; "
                            f"{_hup(ev.upper_bound, 4)})</small>"), ("num", bound)]
        rows.append(row)
        classes.append("certified" if hot else None)
    headers = ["event"]
    for a in approaches:
        headers += [f"controller {_e(a)}: frequency <small>(count; 95 % upper)</small>",
                    f"{_e(a)}: certified bound"]
    out = [intro, _table(headers, rows, classes)]
    checks = []
    for a in approaches:
        for c in mc[a].contradictions:
            verdict = _badge(GuaranteeStatus.CONTRADICTED) + " a bug or a violated assumption: no guarantee is given" \
                if c.contradicted else _badge(GuaranteeStatus.VERIFIED).replace("certified", "consistent")
            checks.append([_e(a), _e(c.source or "Monte Carlo"), f"<code>{_e(c.event)}</code>",
                           ("num", _hup(c.bound, 4)), ("num", _num(c.frequency)),
                           ("num", _hdown(c.clopper_pearson_lower_99_9, 4)), verdict])
    out.append("<h3>Contradiction check</h3>")
    if checks:
        out.append('<p class="note">Each verified bound against the 99.9 % Clopper-Pearson lower bound of its own '
                   "event's frequency (Monte Carlo and the witness runs).</p>")
        out.append(_table(["approach", "source", "event", "certified bound", "frequency", "99.9 % CP lower",
                           "verdict"], checks))
    else:
        out.append('<p class="note">No verified bound to check: a contradiction needs a certified number.</p>')
    return "".join(out)


def _timings_section(result) -> str:
    names = {"synthesis_s": "controller synthesis", "certificates_s": "local certificates and composition",
             "monte_carlo_s": "Monte Carlo", "witness_s": "witness search", "total_s": "total (the run)",
             "figures_s": "this report's figures (after the run)"}
    items = [] if result.timings is None else result.timings.items()
    rows = [[_e(names.get(k, k)), ("num", f"{v:.2f}")] for k, v in items if isinstance(v, (int, float))]
    out = _table(["phase", "seconds"], rows, compact=True)
    lp = result.local_problems
    if lp:
        out += _table(["approach", "problems", "distinct", "from the cache", "solved", "raised", "seconds"],
                      [[_e(a), ("num", _num(s.problems)), ("num", _num(s.distinct)),
                        ("num", _num(s.cache_hits)), ("num", _num(s.solved)),
                        _e(", ".join(s.raised or []) or "none"), ("num", f"{s.seconds:.2f}")]
                       for a, s in lp.items()], compact=True)
    return out


def _synthesis_section(result) -> str:
    records = result.synthesis
    if not records:
        return ""
    rows = []
    for r in records:
        ref = r.refinement or {}
        best = ref.get("best") or {}
        rows.append([_e(r.type_name), _e(r.parameters or ""), _e(ref.get("law", "none")),
                     _e(best.get("status", "failed")), ("num", _hup(best.get("bound"), 4)),
                     ("num", _num(len(ref.get("history", []))))])
    return ('<section id="synthesis"><h2>Controller synthesis</h2>'
            + _table(["type", "parameters", "law", "status", "certified local bound", "evaluations"], rows)
            + "</section>")


CAPTIONS = {
    "brackets": "Per event, where its failure probability lies: at least the witnessed lower bound (a "
                "statistical 99.9 % Clopper-Pearson bound from the worst initial pair found; not a guarantee) "
                "and at most the certified bound (1 when nothing is certified). The diamond is the Monte Carlo "
                "frequency from random initial pairs.",
    "bound_vs_n": "The union of the local barrier bounds, N·(δ_i + θ_i), against the number of instances N, for "
                  "the same mix of subsystems (a network tube certificate, when it is the better one, is not "
                  "drawn). Above 1 (grey) the bound says nothing; the dotted line marks the largest N whose "
                  "bound is below 1, the square this model's N.",
    "state_plane": "Ten recorded runs of one instance (the middle one) in its state plane: X (dashed outline), "
                   "X_a (green) and the boxes of X_b (red, hatched). Each run is solid until its first exit from X "
                   "(cross) and dotted after it; states in X_b are red dots, the first collision of a run (gap "
                   "below 0) a red triangle, an estimate leaving X a hollow square. The Monte Carlo counts an "
                   "event when any instance of the network has it.",
    "trajectories": "The same runs against time: the dashed lines are the bounds of X (grey outside: an exit, "
                    "whatever the other states do) and the dash-dotted lines the bounds of U. X_b is a box in the "
                    "full state, so its projection is not shaded; the samples inside X_b are marked instead.",
    "barrier": "Level sets of the verified barrier over X: it must be at most γ on the initial set (green "
               "contour) and at least λ on X_b (red contour); the gap between them is what the bound pays for.",
}


def _caption(path) -> str:
    stem = Path(path).stem
    for key, text in CAPTIONS.items():
        if stem.startswith(key):
            return text
    return ""


FIGURE_ORDER = ("brackets", "bound_vs_n", "state_plane", "trajectories", "barrier")


def ordered_figures(figures: dict) -> list:
    """``(title, path)`` in the report's order: brackets, bound against N, runs, barriers, others.

    ``figures`` maps a title to a PNG path; the order is decided by the file name."""
    def rank(item):
        stem = Path(item[1]).stem
        return next((k for k, key in enumerate(FIGURE_ORDER) if stem.startswith(key)), len(FIGURE_ORDER))
    return sorted(figures.items(), key=rank)


def _figures_section(figures: dict) -> str:
    out = []
    for name, path in ordered_figures(figures):
        data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
        out.append(f'<figure><img alt="{_e(name)}" src="data:image/png;base64,{data}">'
                   f"<figcaption><b>{_e(name)}.</b> {_e(_caption(path))}</figcaption></figure>")
    return "".join(out) or '<p class="note">No figures (pass an output directory).</p>'




def ours_versus_printed(result) -> list[str]:
    """Plain-text lines that put this run's sound guarantees beside the paper's printed numbers and say
    why they differ (the paper's case study only: ``result.published`` is set).

    ``result`` is the run's :class:`~netbarrier.orchestration.result.RunResult`.
    """
    pub = result.published
    if pub is None:
        return []
    printed = {"A": pub.printed_safety_A, "B": pub.printed_safety_B}
    out = []
    for g in result.guarantees:
        if not g.sound:
            continue
        ours = (f"safety >= {_certified_safety(g, 6, 6)} ({g.theorem})" if g.verified
                else f"no guarantee ({g.status})")
        out.append(f"Ours, approach {g.approach}: {ours}, for the event: {g.event}; the paper prints "
                   f"{100 * printed.get(str(g.approach), float('nan')):.2f} %.")
    out.append("They differ because the paper's numbers bound another event with an unsound composition: all "
               "vehicles unsafe at one time, by the max-type small-gain composition that does not hold under "
               "noise (SPEC 4.1), from printed constants that do not all check (above); ours bound that some "
               "vehicle fails within T (the events above), by the sound union (SPEC 4.2) of validated "
               "certificates" + (", with this model's initial estimate error E0 instead of the paper's estimate "
                                 "anywhere in X_a (SPEC 8)" if _has_initial_error(result) else "") + ".")
    return out


def _has_initial_error(result) -> bool:
    model = result.model
    if model is None:
        return False
    return any(model.subsystem(t, p)[0].initial_pairs.error is not None for t, p in model.distinct_keys())


def _published_section(pub, result=None) -> str:
    if pub is None:
        return ""
    items = [f"Theorem 3.3 with the printed constants gives &delta; = {_up(pub.delta.value, 5)}, i.e. "
             f"{_percent_down(pub.delta.value, pub.implied_safety_A)} % (printed {100 * pub.printed_safety_A:.2f} %); "
             f"this number rests on the paper-max composition.",
             f"Theorem 3.6 with the printed SSF constants gives &theta; = {_up(pub.theta.value, 4)}, not the "
             f"printed {_e(pub.printed_theta)}; the printed {100 * pub.printed_safety_B:.2f} % equals "
             f"1 &minus; &delta; &minus; {_e(pub.printed_theta)}.",
             f"The printed M fails its LMI: &lambda;<sub>min</sub> = {pub.ssf_lmi_min_eigenvalue:.3g}; the "
             f"smallest feasible &mu; is {pub.smallest_feasible_mu:.3f}; &lambda;<sub>min</sub>(M) = "
             f"{pub.M_min_eigenvalue:.3g} supports &epsilon;(s) = {pub.supported_eps_coefficient:.3g} s&sup2;, "
             f"not 0.3 s&sup2;."]
    items += [_e(line) for line in ([] if result is None else ours_versus_printed(result))]
    return ('<section id="published"><h2>The paper\'s printed numbers</h2><p class="note">This model is the '
            "paper's case study; its printed constants, checked.</p><ul>"
            + "".join(f"<li>{i}</li>" for i in items) + "</ul></section>")


def _template(name: str) -> string.Template:
    return string.Template((resources.files("netbarrier.interfaces") / "templates" / name).read_text(encoding="utf-8"))


def html_report(result) -> str:
    """The self-contained ``report.html`` of the run ``result`` (a
    :class:`~netbarrier.orchestration.result.RunResult`; its ``figures``, ``{title: PNG path}``, are
    embedded as base64): summary card, tables, figures, warnings last."""
    from .. import __version__

    warnings = report_warnings(result)
    sections = [("summary", "Summary"), ("guarantees", "Guarantees"), ("certificates", "Local certificates"),
                ("monte-carlo", "Monte Carlo"), ("timings", "Timings")]
    sections += [("synthesis", "Synthesis")] if result.synthesis else []
    sections += [("figures", "Figures")]
    sections += [("published", "Paper's numbers")] if result.published is not None else []
    sections += [("model", "Model")] + ([("warnings", f"Warnings ({len(warnings)})")] if warnings else [])
    toc = "".join(f'<a href="#{key}">{_e(text)}</a>' for key, text in sections)
    subtitle = (f"Model file <code>{_e(result.model_file)}</code> &middot; approaches "
                f"{_e(', '.join(result.approaches))} &middot; domain mode {_e(result.domain)}")
    warning_html = "" if not warnings else (
        '<section id="warnings" class="warnings"><h2>Warnings</h2><ul class="warnings">'
        + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul></section>")
    return _template("report.html").substitute(
        version=_e(__version__), model=_e(result.model_name), subtitle=subtitle, toc=toc, card=summary_card(result),
        guarantees=_guarantees_table(result) if result.guarantees else '<p class="note">No guarantees.</p>',
        certificates=_certificates_section(result), monte_carlo=_monte_carlo_section(result),
        timings=_timings_section(result), synthesis=_synthesis_section(result),
        figures=_figures_section(result.figures), published=_published_section(result.published, result),
        model_section=f'<pre class="model">{_e(result.model_text)}</pre>', warnings=warning_html)
