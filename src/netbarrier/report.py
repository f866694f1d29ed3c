"""Summary JSON and the Markdown/HTML reports of ``netbarrier run`` (edge layer: formatting only)."""

from __future__ import annotations

import base64
import html
from pathlib import Path

MEANING = {
    "sound-union": "a lower bound on the probability that no subsystem becomes unsafe (and, in strict mode, "
                   "none leaves its state set) within the horizon; it follows from local certificates that "
                   "passed the independent validation, combined by a union bound (SPEC 4.2)",
    "paper-max": "the paper's own composition (Thms 5.2/5.3); NOT a guarantee for noisy subsystems and it "
                 "bounds the event that all subsystems are unsafe at once (SPEC 4.1); shown for comparison",
}


def summary(model, reports, monte_carlo, published, timings, domain, contradictions=None) -> dict:
    """The summary JSON of a run; ``contradictions`` maps an approach to the records of
    :func:`netbarrier.pipeline.check_contradictions` (``published`` is None for other models)."""
    contradictions = contradictions or {}
    guarantees, subsystems, mc = [], [], {}
    for rep in reports:
        for g in rep.guarantees:
            d = g.to_dict()
            d["approach"] = rep.approach
            d["meaning"] = MEANING[g.semantics]
            guarantees.append(d)
        for type_name, params, count, r in rep.locals:
            entry = r.to_dict()
            entry.update(type=type_name, parameters=dict(params), instances=count)
            subsystems.append(entry)
        for type_name, params, spsf in rep.spsf:
            subsystems.append({"type": type_name, "parameters": dict(params), "approach": "B",
                               "estimation_error": spsf.to_dict()})
    for approach, result in monte_carlo.items():
        block = result.to_dict()
        block["contradictions"] = contradictions.get(approach, [])
        mc[approach] = block
    return {"model": model.name, "model_file": model.path, "model_text": model.summary(),
            "approach": [r.approach for r in reports],
            "domain": domain, "guarantees": guarantees, "subsystems": subsystems, "monte_carlo": mc,
            "published": published, "timings": timings}


def _point(witness: dict) -> str:
    """``(x0, xh0)`` of a witness's first point, as text."""
    p = witness["points"][0]
    names = p["states"] + p["estimates"]
    return "(" + ", ".join(f"{n} = {v:.4g}" for n, v in zip(names, p["x0"] + p["xh0"])) + ")"


def _fmt(value, digits=6):
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def markdown(data: dict, figures: dict) -> str:
    lines = [f"# netbarrier report: {data['model']}", "",
             f"Model file `{data['model_file']}`, approaches {', '.join(data['approach'])}, domain mode "
             f"`{data['domain']}`.", "", "## The model", "", "```", data.get("model_text", ""), "```", "",
             "## Guarantees", "",
             "| approach | semantics | status | event | delta (barrier part) | theta (estimation part) | "
             "failure bound delta + theta | safety | witnessed failure (statistical) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for g in data["guarantees"]:
        if g["semantics"] == "sound-union":
            failure, safety = g["failure_probability_upper_bound"], g["safety_probability_lower_bound"]
            safety = "-" if safety is None else f">= {_fmt(safety)} (certified)"
        else:
            failure, safety = g["paper_formula_failure"], g["paper_formula_safety"]
            safety = "-" if safety is None else f"{_fmt(safety)} (paper's formula, NOT a guarantee)"
        witness = g.get("witness")
        seen = "-" if not witness else f">= {witness['lower_bound']:.3g} from {_point(witness)}"
        lines.append(f"| {g['approach']} | {g['semantics']} | {g['status']} | {g['event']} | {_fmt(g['delta'])} | "
                     f"{_fmt(g['theta'])} | {_fmt(failure)} | {safety} | {seen} |")
    lines += ["", "What each semantics means:", ""]
    lines += [f"* **{k}**: {v}." for k, v in MEANING.items()]
    lines += ["", "## Local certificates", "",
              "| type | approach | instances | status | degree | gamma | psi_eff | delta_i | solve s |",
              "|---|---|---|---|---|---|---|---|---|"]
    for s in data["subsystems"]:
        if "status" in s:
            lines.append(f"| {s['type']} | {s['approach']} | {s['instances']} | {s['status']} | {s['degree']} | "
                         f"{_fmt(s.get('gamma'))} | {_fmt(s.get('psi_effective'))} | {_fmt(s.get('delta_i'))} | "
                         f"{s['solve_s']:.2f} |")
        else:
            e = s["estimation_error"]
            lines.append(f"| {s['type']} | B (SPSF) | | {e['status']} | 2 | eps_phi {_fmt(e['eps_phi'])} | "
                         f"c {_fmt(e['c'])} | theta_i {_fmt((e['theta'] or {}).get('value'))} | |")
    pub = data["published"]
    lines += [] if pub is None else ["", "## The paper's printed numbers", "",
              f"* Theorem 3.3 with the printed constants gives delta = {pub['delta']['value']:.5f}, i.e. "
              f"{100 * pub['implied_safety_A']:.2f} % (printed {100 * pub['printed_safety_A']:.2f} %); this number "
              f"rests on the paper-max composition.",
              f"* Theorem 3.6 with the printed SSF constants gives theta = {pub['theta']['value']:.4f}, not the "
              f"printed {pub['printed_theta']}; the printed {100 * pub['printed_safety_B']:.2f} % equals "
              f"1 - delta - {pub['printed_theta']}.",
              f"* The printed M fails its LMI: lambda_min = {pub['ssf_lmi_min_eigenvalue']:.3g}; the smallest "
              f"feasible mu is {pub['smallest_feasible_mu']:.3f}; lambda_min(M) = {pub['M_min_eigenvalue']:.3g} "
              f"supports eps(s) = {pub['supported_eps_coefficient']:.3g} s^2, not 0.3 s^2."]
    lines += ["", "## Monte Carlo versus bounds", ""]
    for approach, mc in data["monte_carlo"].items():
        lines += [f"Controller {approach}: {mc['runs']} runs of T = {mc['horizon']}.", "",
                  "| event | frequency | Clopper-Pearson upper (95 %) |", "|---|---|---|"]
        for name, ev in mc["events"].items():
            lines.append(f"| {name} | {ev['frequency']:.4g} | {ev['clopper_pearson_upper']:.4g} |")
        for c in mc["contradictions"]:
            verdict = "CONTRADICTED (a bug): no guarantee is given" if c["contradicted"] else "consistent"
            lines.append(f"\n{c['semantics']} bound {c['bound']:.4g} vs `{c['event']}` frequency "
                         f"{c['frequency']:.4g}: {verdict}.")
        lines.append("")
    if figures:
        lines += ["## Trajectories (paper Figs. 1-2)", ""]
        lines += [f"![{name}]({Path(path).name})" for name, path in figures.items()]
    warnings = sorted({w for g in data["guarantees"] for w in g["warnings"]})
    for s in data["subsystems"]:
        if s.get("status") not in (None, "verified"):
            warnings.append(f"unverified certificate: {s['type']} approach {s['approach']}: {s['reason']}")
    warnings += data.get("input_warnings", [])
    if warnings:
        lines += ["", "## Warnings", ""] + [f"* {w}" for w in warnings]
    return "\n".join(lines) + "\n"


def html_report(markdown_text: str, figures: dict) -> str:
    """A self-contained HTML page: the Markdown shown as preformatted text plus the figures embedded."""
    images = []
    for name, path in figures.items():
        data = base64.b64encode(Path(path).read_bytes()).decode()
        images.append(f'<h3>{html.escape(name)}</h3><img alt="{html.escape(name)}" src="data:image/png;base64,{data}">')
    return ("<!doctype html><html><head><meta charset='utf-8'><title>netbarrier report</title>"
            "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}pre{white-space:pre-wrap}"
            "img{max-width:100%}</style></head><body>"
            f"<pre>{html.escape(markdown_text)}</pre>{''.join(images)}</body></html>")


def summary_card(data: dict) -> str:
    """A small HTML card of a run (model, horizon, mode and each guarantee), for notebooks."""
    rows = []
    for g in data.get("guarantees", []):
        if g["semantics"] == "sound-union":
            value = g["safety_probability_lower_bound"]
            text = "no guarantee" if value is None else f"safety &ge; {value:.6g} (certified)"
        else:
            value = g["paper_formula_safety"]
            text = "-" if value is None else f"{value:.6g} (paper's formula, not a guarantee)"
        rows.append(f"<tr><td>{html.escape(g['approach'])}</td><td>{html.escape(g['semantics'])}</td>"
                    f"<td>{html.escape(g['status'])}</td><td>{text}</td><td>{html.escape(g['event'])}</td></tr>")
    return (f"<div><b>netbarrier: {html.escape(str(data.get('model')))}</b> (domain "
            f"{html.escape(str(data.get('domain')))})<table><tr><th>approach</th><th>semantics</th><th>status</th>"
            f"<th>bound</th><th>event</th></tr>{''.join(rows)}</table></div>")
