"""The table-law (grid strategy, SPEC 6.5) side of ``synthesize``, ``run --controller`` and ``verify
--saved-controller``: :func:`synthesize_table`, :func:`run_table`, :func:`verify_table`.

``synthesize MODEL --strategy-inputs N`` (or ``[certificate] strategy_inputs = N``) synthesizes every
distinct subsystem's strategy, certifies the written table and writes ``controller.toml`` (the
header), ``strategy.json`` (the tables) and ``strategy_certificate.json`` (the report, never read
back); ``run MODEL --controller DIR`` recomputes the tables' certificates from the model and runs the
Monte Carlo of the tables; ``verify MODEL --saved-controller DIR`` recomputes the certificates only.
Exit 0 when the union bound is verified and below 1, else 1; a table that does not fit exits 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..enums import BoundSide
from ..math.rounding import format_bound

__all__ = ["synthesize_table", "run_table", "verify_table", "report_lines"]


def _bound_text(value) -> str:
    return "none" if value is None else format_bound(value, BoundSide.UPPER, 4)


def report_lines(report) -> list[str]:
    """The lines printed for ``report``, a :class:`~netbarrier.orchestration.strategies.StrategyReport`: one per distinct
    subsystem (status, bound rounded up, cells, inputs, seconds), the union and the Monte Carlo."""
    lines = []
    for (type_name, _), r in report.results.items():
        if r.law is None:
            lines.append(f"  {type_name}: strategy {r.status.value}: {r.reason}")
            continue
        seconds = r.build_s + r.solve_s + r.verify_s
        lines.append(f"  {type_name}: strategy {r.status.value}, bound {_bound_text(r.bound if r.verified else None)}"
                     f" ({r.cells} cells, {len(r.inputs)} inputs, sees {', '.join(r.observed) or '-'}, "
                     f"{seconds:.1f} s)" + ("" if r.verified else f": {r.reason}"))
    if report.bound is None:
        lines.append(f"no guarantee: {report.reason}")
    else:
        lines.append(f"strategy bound {_bound_text(report.bound)} on {report.event} (sound union over "
                     f"{sum(report.counts.values())} instances, {report.results[next(iter(report.results))].domain} "
                     f"mode)")
    f = report.frequency
    if f is not None:
        lines.append(f"Monte Carlo of the written tables: {f.count}/{f.runs} runs (frequency {f.frequency:.4g}, 95 % "
                     f"upper {f.upper_bound:.4g})" + (" CONTRADICTS the bound" if report.contradicted else ""))
    return lines


def _finish(report, args, out=None) -> int:
    if getattr(args, "json", False):
        print(json.dumps(report.to_dict(), default=str))
    elif not getattr(args, "quiet", False):
        print("\n".join(report_lines(report)))
    if report.contradicted:
        print("netbarrier: internal error: the Monte Carlo contradicts the strategy's verified bound", file=sys.stderr)
        return 1
    return 0 if report.bound is not None and report.bound < 1 else 1


def _affine_design(model, args):
    """The designed affine law's :class:`~netbarrier.orchestration.design.DesignReport` (SPEC 6.4), or None when
    the tube design does not apply to ``model`` (or ``--no-design``); ``args`` are the parsed flags."""
    from ..analysis.design import design_obstacle
    from ..orchestration.design import design_controllers

    if getattr(args, "no_design", False) or design_obstacle(model) is not None:
        return None
    return design_controllers(model, args.domain, runs=args.runs, seed=args.seed, budget=args.budget,
                              seconds_per_type=args.seconds_per_type, estimator=args.estimator)


def _write_design(design, out) -> Path:
    """Write the designed affine law as ``synthesize`` does without a strategy; its ``controller.toml`` path."""
    from .controller_file import write_controller_file
    from .design_report import controller_header, design_figures, design_markdown

    path = write_controller_file(out, design.model, design.design.controllers, design.designed.controller,
                                 controller_header(design), design.design.estimators)
    (out / "controller_certificate.json").write_text(json.dumps(design.to_dict(), indent=1, default=str))
    figures, errors = design_figures(design, out)
    for error in errors:
        print(f"netbarrier: warning: {error}", file=sys.stderr)
    (out / "controller_report.md").write_text(design_markdown(design, figures))
    return path


def synthesize_table(model, args) -> int:
    """``synthesize`` with a strategy for ``model`` (the parsed ``args``): the tables written under ``args.out``.

    For an affine-Gaussian model the tube design (SPEC 6.4) runs too and the two are judged side by side, each by
    its own validated bound: the smaller is written as the controller, the other stays in
    ``strategy_certificate.json`` (``affine`` entry) and on the printed lines."""
    from ..orchestration.strategies import judge_strategies, synthesize_strategies
    from .strategy_file import write_strategy_files

    count = model.certificate.strategy_inputs
    results = synthesize_strategies(model, count, args.domain, jobs=getattr(args, "jobs", 1) or 1)
    runs = model.simulation.runs if args.runs is None else args.runs
    report = judge_strategies(model, results, runs, args.seed, args.domain)
    design = _affine_design(model, args)
    affine = None
    if design is not None:
        d = design.designed
        affine = {"bound": d.bound if d.verified else None, "event": d.event, "controller": d.controller,
                  "laws": d.laws}
    affine_wins = affine is not None and affine["bound"] is not None and \
        (report.bound is None or affine["bound"] < report.bound)
    from dataclasses import replace

    report = replace(report, extra={"affine": affine, "written": "affine" if affine_wins else "strategy"})
    out = Path(args.out or ".")
    lines = report_lines(report)
    if affine is not None:
        lines.append(f"designed affine law: bound {_bound_text(affine['bound'])} on {affine['event']}; written: "
                     f"{report.extra['written']} (the smaller validated bound)")
    header = "netbarrier grid strategy (SPEC 6.5): a table law; the bounds below are information only, " \
             "recomputed by `netbarrier verify MODEL --saved-controller DIR`\n" + "\n".join(lines)
    written = all(r.law is not None for r in results.values())
    out.mkdir(parents=True, exist_ok=True)
    (out / "strategy_certificate.json").write_text(json.dumps(report.to_dict(), indent=1, default=str))
    if affine_wins:
        path = _write_design(design, out)
        where = f"controller: {path} (the designed affine law)"
    elif written:
        path = write_strategy_files(out, model, results, "strategy", header)
        where = f"controller: {out / 'controller.toml'} (table {path})"
    else:
        where = None
        if not args.quiet:
            print("netbarrier: no strategy was written (some subsystem has none)", file=sys.stderr)
    if getattr(args, "json", False):
        print(json.dumps(report.to_dict(), default=str))
    elif not args.quiet:
        print("\n".join(lines + ([where] if where else [])))
    if report.contradicted:
        print("netbarrier: internal error: the Monte Carlo contradicts the strategy's verified bound", file=sys.stderr)
        return 1
    best = affine["bound"] if affine_wins else report.bound
    return 0 if best is not None and best < 1 else 1


def run_table(model, args) -> int:
    """``run --controller DIR`` for a table law on ``model`` (the parsed ``args``): certificates recomputed, Monte
    Carlo of the tables, optional ``summary.json`` under ``args.out``."""
    from ..orchestration.strategies import certify_strategies, judge_strategies
    from .strategy_file import read_strategy_file

    saved = read_strategy_file(args.controller, model)
    results = certify_strategies(model, saved, args.domain)
    runs = model.simulation.runs if args.runs is None else args.runs
    report = judge_strategies(model, results, runs, args.seed, args.domain)
    if args.out:
        Path(args.out).mkdir(parents=True, exist_ok=True)
        (Path(args.out) / "summary.json").write_text(json.dumps(report.to_dict(), indent=1, default=str))
    if not args.quiet and not args.json:
        print(f"{saved.path}: table law {saved.name!r}, certificates recomputed from the model")
    return _finish(report, args)


def verify_table(model, args, saved_dir) -> int:
    """``verify --saved-controller DIR`` for a table law (``saved_dir``) on ``model`` with the parsed ``args``: every
    table's certificate recomputed (nothing read from disk believed but the table itself, checked against the model)."""
    from ..orchestration.strategies import certify_strategies, judge_strategies
    from .strategy_file import read_strategy_file

    saved = read_strategy_file(saved_dir, model)
    results = certify_strategies(model, saved, args.domain)
    report = judge_strategies(model, results, 0, None, args.domain)
    claimed = _claimed(Path(saved.path).parent / "strategy_certificate.json")
    if not args.json:
        print(f"{saved.path}: table law {saved.name!r} (recomputed from the model, nothing on disk believed)"
              + ("" if claimed is None else f"; the saved certificate claimed {_bound_text(claimed)}"))
    return _finish(report, args)


def _claimed(path):
    """The union bound a saved ``strategy_certificate.json`` at ``path`` claims (shown, never used), or None."""
    import math

    try:
        value = json.loads(path.read_text())["bound"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None
