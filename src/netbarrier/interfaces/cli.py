"""Command-line entry point.

Exit codes (:data:`EXIT_CODES`): 0 a guarantee for every approach run (a verified certificate of some kind
gives a failure bound below 1 on the reported event), 1 none for some approach (unverified, infeasible or
trivial), 2 bad input, 3 internal error, 4 environment failure (a solver missing, out of memory, the cache
not writable, Dask missing or unreachable); 141 quietly when the reader of stdout closed the pipe.  The CLI
only translates: every computation lives in the library.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from .. import __version__

EXIT_CODES = ("exit status: 0 a guarantee for every approach run (a verified certificate of some kind gives a "
              "failure bound below 1 on the reported event), 1 no guarantee for some approach (unverified, "
              "infeasible or trivial), 2 bad input, 3 internal error, 4 environment failure (solver missing, out "
              "of memory, cache not writable, Dask unreachable)")


def _smoke(args) -> int:
    """Certify the smallest core case: a lower bound of a quartic, and validate it."""
    from ..math import variables
    from ..sos import SOSProgram, solve_program
    from ..validate.verify import verify_certificate

    x, y = variables(("x", "y"))
    prog = SOSProgram(("x", "y"))
    gamma = prog.new_scalar("gamma")
    prog.add_sos(x**4 + y**4 - 3 * x**2 * y + x + 5 - gamma, "lower-bound")
    prog.maximize(gamma)
    result = solve_program(prog, solver=args.solver)
    check = verify_certificate(result)
    summary = {"problem": "x^4 + y^4 - 3 x^2 y + x + 5 >= gamma", "status": check.status.value,
               "reason": check.reason, "solver": result.output.to_dict()}
    if check.verified:
        summary["certified_lower_bound"] = result.value(gamma)
    print(json.dumps(summary) if args.json else
          f"{summary['problem']}: {check.status.value}" +
          (f", certified gamma = {summary['certified_lower_bound']!r}" if check.verified else f" ({check.reason})"))
    return 0 if check.verified else 1


def _check(args) -> int:
    """Validate a model file and print what decides its result, with its warnings (a model whose
    initial set meets the unsafe set, where the failure probability is 1, is refused on reading)."""
    from .model_file import load_model
    from ..models.network import UNCOVERED_EDGE_RULE

    model = load_model(args.model)
    warnings = model.warnings()
    problems = model.range_problems()
    grids = _grid_lines(model, None if args.verbose else 5)
    if args.json:
        print(json.dumps({"model": model.name, "file": model.path, "instances": len(model.instances),
                          "edges": len(model.edges), "horizon": model.horizon,
                          "distinct_subsystems": len(model.distinct_subsystems()),
                          "summary": model.summary(None if args.verbose else 5), "warnings": warnings,
                          "uncovered_edges": problems, "grid": grids}))
        return 0
    print(model.summary(None if args.verbose else 5))
    for line in grids:
        print(line)
    for message in warnings:
        print(f"warning: {message}")
    for problem in problems if args.verbose else problems[:5]:
        print(f"warning: {problem} ({UNCOVERED_EDGE_RULE})")
    if len(problems) > 5 and not args.verbose:
        print(f"warning: ... and {len(problems) - 5} more uncovered edges (--verbose lists all)")
    return 0


def _export_grid(args) -> int:
    """Write each distinct subsystem's grid abstraction (the partition its certificate chose) as Storm DRN
    with interval probabilities, and grid_export.json (exit 1 when some grid is not verified or not written)."""
    from .grid_export import SIDECAR, export_grids, grid_export_obstacles
    from .model_file import load_model
    from ..errors import ModelError

    model = load_model(args.model)
    obstacles = grid_export_obstacles(model)
    if obstacles:  # bad input before anything is written
        raise ModelError(obstacles[0] + (f" (and {len(obstacles) - 1} more)" if len(obstacles) > 1 else ""))
    _check_out(args.out)
    sidecar = export_grids(model, args.out)
    verified = all(s["status"] == "verified" and s["file"] for s in sidecar["subsystems"])
    if args.json:
        print(json.dumps({"out": str(args.out), "sidecar": SIDECAR, **sidecar}))
    elif not args.quiet:
        for s in sidecar["subsystems"]:
            bound = "no bound" if s["bound"] is None else f"bound {s['bound']:.6g}"
            print(f"{s['type']}: {s['file'] or 'nothing written'} ({s['cells']} cells, {s['entries']} entries, "
                  f"T = {s['horizon']}, {s['status']}, {bound})")
        print(f"wrote {os.path.join(str(args.out), SIDECAR)}")
    return 0 if verified else 1


def _grid_lines(model, limit) -> list[str]:
    """Per distinct subsystem (the first ``limit``; None: all), the grid kind's size or why it does not apply."""
    from ..certificates.grid import describe_grid
    from ..enums import CertificateKind

    if CertificateKind.GRID not in model.certificate.kinds:
        return []
    out = []
    for type_name, params, _ in model.distinct_subsystems()[:limit]:
        sub, est = model.subsystem(type_name, params)
        ctrl = model.controller_of(type_name, params, "A")
        tag = type_name + (f" {dict(params)}" if params else "")
        out.append(f"{tag}: " + describe_grid(sub, est, ctrl, model.certificate))
    return out


def _reporter(quiet: bool):
    """The progress callback of :func:`netbarrier.orchestration.runner.run` (None when ``quiet``):
    one line per phase on stderr and, off a terminal, a heartbeat line at least every 10 s
    (:class:`~netbarrier.interfaces.progress.PhaseReporter`)."""
    from .progress import PhaseReporter

    return None if quiet else PhaseReporter(quiet=False)


def _cache(args):
    from ..orchestration.jobs import ResultCache, default_cache_dir

    return None if args.no_cache else ResultCache(args.cache or default_cache_dir())


# command-line flag -> CertificationOptions field (each validated by the options, like its model key)
_OPTION_FLAGS = {"solver_tolerance": "--solver-tolerance", "solver_max_iterations": "--solver-max-iterations",
                 "degree": "--degree", "kinds": "--kinds", "solver": "--solver", "time_budget_s": "--time-budget",
                 "strategy_inputs": "--strategy-inputs"}


def _load(args):
    """The model file with the certificate flags applied (each checked like its model key)."""
    from dataclasses import replace

    from ..errors import ModelError
    from ..options import OptionError
    from .model_file import load_model

    model = load_model(args.model)
    changes = {name: getattr(args, name) for name in _OPTION_FLAGS if getattr(args, name, None) is not None}
    if "kinds" in changes:
        changes["kinds"] = tuple(k.strip() for k in changes["kinds"].split(",") if k.strip())
        changes["automatic_kinds"] = False  # requested kinds: one that does not apply is refused
    try:
        certificate = replace(model.certificate, **changes)
    except OptionError as exc:  # validated by the options themselves; the message names the flag
        raise ModelError(f"{_OPTION_FLAGS.get(exc.field, exc.field)} {exc.shown}; expected {exc.expected}") from None
    return replace(model, certificate=certificate) if changes else model


def _check_out(out) -> None:
    """Refuse ``--out`` before any work: naming something that is not a directory (exit 2), or a directory that
    cannot be created or written (exit 4, the machine: a read-only file system, ``/proc``)."""
    import tempfile
    from pathlib import Path

    from ..errors import EnvironmentFailure, ModelError

    if out is None:
        return
    if Path(out).exists() and not Path(out).is_dir():
        raise ModelError(f"--out {out}: is a file; expected a directory (created when missing)")
    try:
        Path(out).mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise EnvironmentFailure(f"--out {out}: cannot be written ({exc.strerror or exc}); nothing was run") from None


def _apply_memory_budget(args) -> None:
    """``--memory-budget`` becomes the process's budget (``NETBARRIER_MEMORY_BUDGET``, inherited by
    the worker processes), checked now (exit 2 for a bad value)."""
    from ..conic.memory import ENV_BUDGET, memory_budget
    from ..errors import ModelError

    if getattr(args, "memory_budget", None) is not None:
        os.environ[ENV_BUDGET] = args.memory_budget
        try:
            memory_budget()
        except ModelError as exc:  # the message names the variable: name the flag the user typed
            raise ModelError(str(exc).replace(f"{ENV_BUDGET}=", "argument --memory-budget: ", 1)) from None


def _with_saved_controller(model, args):
    """``(model, controller name or None)``: with ``--controller DIR`` the law read from the controller
    file (checked against the model, exit 2 naming the file and the key) is added to the model."""
    from ..errors import ModelError
    from .controller_file import read_controller_file

    if getattr(args, "controller", None) is None:
        return model, None
    if args.synthesize:
        raise ModelError("--controller and --synthesize exclude each other (the law is given)")
    saved = read_controller_file(args.controller, model)  # a designed estimator gain re-certified on reading
    return model.with_estimators(saved.estimators).with_controllers(saved.name, saved.controllers), saved.name


def _is_table(path) -> bool:
    """Whether the controller at ``path`` is a table law (a grid strategy, ``controller.kind = "table"``)."""
    from .strategy_file import is_table_controller

    return is_table_controller(path)


def _run(args) -> int:
    """validate -> local certificates -> compositions -> bounds -> Monte Carlo -> report."""
    _check_out(args.out)
    _apply_memory_budget(args)
    model = _load(args)
    if getattr(args, "controller", None) is not None and _is_table(args.controller):
        if args.synthesize:
            from ..errors import ModelError

            raise ModelError("--controller and --synthesize exclude each other (the law is given)")
        from .strategy_commands import run_table

        return run_table(model, args)  # a table law (SPEC 6.5): its own certificate and Monte Carlo
    model, args.given_controller = _with_saved_controller(model, args)  # checked before any work (exit 2)
    progress = _reporter(args.quiet)
    try:
        return _run_model(model, args, progress)
    finally:
        if progress is not None:
            progress.close()


def _run_model(model, args, progress) -> int:
    """:func:`_run` on the loaded ``model``, reporting to ``progress`` (None when quiet)."""
    from ..orchestration.runner import RunOptions, approach_lanes, run
    from .outputs import write_outputs

    if progress:
        progress("model", f"{model.name}: {len(model.instances)} instances, {len(model.distinct_subsystems())} "
                          f"distinct subsystems, horizon {model.horizon}")
        from ..models.model import NONPOLYNOMIAL_LINE

        for where in model.nonpolynomial_maps()[:1]:  # SPEC 2.5.3: one line
            progress("model", NONPOLYNOMIAL_LINE.format(where))
    given = getattr(args, "given_controller", None)
    options = RunOptions(approaches=tuple(args.approach) if args.approach else None, domain=args.domain,
                         runs=args.runs, seed=args.seed, jobs=args.jobs, cluster=args.cluster, cache=_cache(args),
                         synthesize=args.synthesize, refine_budget=args.refine_budget, controller=given)
    from ..orchestration.kinds import local_searches

    approaches = options.approaches or model.certificate.approaches
    total = sum(local_searches(model, a) for a in approaches) * len(model.distinct_subsystems())
    bar = progress.bar(total, "local problems") if progress else None
    with approach_lanes(model, approaches, options.jobs, options.cluster) as lanes:  # kept for the figures
        result = run(model, options, progress, bar, lanes)
        if bar is not None and bar is not progress:
            bar.close()  # a terminal's tqdm bar (off a terminal the reporter counts, and closes last)
        if result.failure is not None:
            print(f"netbarrier: {result.failure}", file=sys.stderr)
            return 1
        try:
            written = write_outputs(result, args.out, lanes) if args.out else None
        except OSError as exc:  # the directory was writable at the start: the verdict comes first
            if not args.quiet:
                _print_verdict(result)
            from ..errors import EnvironmentFailure

            raise EnvironmentFailure(f"--out {args.out}: writing the report failed ({exc}); the verdict is "
                                     f"above") from None
    if written is not None:
        result = written.result  # with its figures (and the errors of those that failed)
    if progress and written:
        progress("report", f"{written.report} and {written.summary} written")
    if not args.quiet:
        _print_verdict(result)
        if written:
            print(f"report: {written.report}\nsummary: {written.summary}")
        missing = result.approaches_without_guarantee
        if missing and len(missing) < len([g for g in result.guarantees if g.sound]):
            print(f"no guarantee for approach{'es' if len(missing) > 1 else ''} {', '.join(missing)}: exit 1 "
                  f"(exit 0 needs a verified bound for every approach run)")
    if args.json:
        print(result.to_json(indent=None))
    if result.contradicted:
        approach, g = result.contradicted[0]
        print(f"netbarrier: internal error: the Monte Carlo contradicts the verified bound of approach {approach} "
              f"({g.warnings[-1]}); no guarantee is given (please report this model)", file=sys.stderr)
    return result.exit_status


def _print_verdict(result) -> None:
    """One line per guarantee of ``result`` (with why a bound is trivial and what to try)."""
    from .report import excluded_exits, guarantee_text, what_to_try, why_trivial

    for g in result.guarantees:
        print(f"[{g.approach}] {g.semantics:<11} {g.status:<18} {guarantee_text(g)}  ({g.event})")
        note = excluded_exits(g, result)
        if note is not None:
            print(f"      note: {note.split(': ', 1)[1]}")
        if g.sound:
            for reason in why_trivial(g, result)[:3]:
                print(f"      why: {reason}")
            for tip in what_to_try(g, result)[:2]:
                print(f"      try: {tip}")


def _bound(args) -> int:
    from ..theory.bounds import c_martingale, theorem_3_3, theorem_3_6, theorem_3_8
    from ..enums import BoundSide
    from ..math.rounding import format_bound, format_safety

    if args.kappa is not None and args.kappa < 1:
        delta = theorem_3_3(args.gamma, args.lam, args.kappa, args.psi, args.horizon)
    else:
        delta = c_martingale(args.gamma, args.lam, args.psi, args.horizon)
    result = delta
    if args.theta_from is not None:
        phi0, level, mu, c = args.theta_from
        for label, value, ok, what in (("PHI0", phi0, phi0 >= 0, ">= 0"), ("E_EPS", level, level > 0, "> 0"),
                                       ("MU", mu, 0 < mu < 1, "in (0, 1)"), ("C", c, c >= 0, ">= 0")):
            if not ok:
                from ..errors import ModelError

                raise ModelError(f"argument --theta-from: {label} is {value!r}; expected a number {what}")
        result = theorem_3_8(delta, theta_3_6 := theorem_3_6(phi0, level, mu, c, args.horizon))
        print(f"theta {format_bound(theta_3_6.value, BoundSide.UPPER, 17)} ({theta_3_6.theorem}, "
              f"branch {theta_3_6.branch})")  # 17 digits, each bound on its safe side (SPEC 5)
    print(f"delta {format_bound(result.value, BoundSide.UPPER, 17)}\n"
          f"safety {format_safety(result.value, 17, result.safety)}\nbranch {result.branch} ({result.theorem})")
    return 0


def _simulate(args) -> int:
    from .model_file import load_model
    from ..analysis.simulate import simulate

    model = load_model(args.model)
    controller = args.controller or model.controllers()[0] if model.controllers() else None
    if controller is None:
        print("netbarrier: error: the model has no controller to simulate", file=sys.stderr)
        return 2
    result = simulate(model.network(controller), args.runs or model.simulation.runs, model.horizon,
                      rng=model.simulation.seed if args.seed is None else args.seed,
                      initial=model.simulation.initial, progress=False if args.quiet else None)
    data = result.to_dict()
    data["controller"] = controller
    if args.json:
        print(json.dumps(data))
        return 0
    print(f"controller {controller}: {result.runs} runs of T = {result.horizon} from I0 ({model.simulation.initial})")
    print(f"{'event':<38} {'count':>7} {'frequency':>10} {'95 % upper':>11}")
    for name, ev in result.events.items():
        print(f"{name:<38} {ev.count:>7} {ev.frequency:>10.4g} {ev.upper_bound:>11.4g}")
    return 0


def _synthesize(args) -> int:
    """Design a law against the validated tube (SPEC 6.4) and write controller.toml, its certificate and a
    report; ``--no-design`` (or a model the design does not apply to) saves the local certificates."""
    from ..analysis.design import design_obstacle

    _check_out(args.out)
    _apply_memory_budget(args)
    model = _load(args)
    if model.certificate.strategy_inputs is not None:  # SPEC 6.5: a grid strategy, written as a table law
        from .strategy_commands import synthesize_table

        return synthesize_table(model, args)
    why = design_obstacle(model)
    if args.estimator and (args.no_design or why is not None):
        from ..errors import ModelError

        raise ModelError(f"--estimator designs the estimator gain with the law: it needs the tube design "
                         f"({'not --no-design' if args.no_design else why})")
    if args.no_design or why is not None:
        if why is not None and not args.no_design and not args.quiet:
            print(f"netbarrier: the tube design does not apply ({why}): local certificates only", file=sys.stderr)
        return _save_certificates(args, model)
    return _design(model, args)


def _design(model, args) -> int:
    """The design job of ``model`` (see :func:`_synthesize`), its files written under ``args.out``."""
    from pathlib import Path

    from .controller_file import write_controller_file
    from .design_report import bound_text, controller_header, design_figures, design_markdown
    from ..orchestration.design import design_controllers

    progress = _reporter(args.quiet)
    try:
        report = design_controllers(model, args.domain, runs=args.runs, seed=args.seed, budget=args.budget,
                                    seconds_per_type=args.seconds_per_type, progress=progress,
                                    estimator=args.estimator)
    finally:
        if progress is not None:
            progress.close()
    out = Path(args.out or ".")
    path = write_controller_file(out, report.model, report.design.controllers, report.designed.controller,
                                 controller_header(report), report.design.estimators)
    (out / "controller_certificate.json").write_text(json.dumps(report.to_dict(), indent=1, default=str))
    figures, errors = design_figures(report, out)
    for error in errors:
        print(f"netbarrier: warning: {error}", file=sys.stderr)
    (out / "controller_report.md").write_text(design_markdown(report, figures))
    d, p = report.designed, report.published
    if args.json:
        print(json.dumps({"controller": str(path), "designed": d.to_dict(), "published": None if p is None else
                          p.to_dict(), "guarantee": d.verified and d.bound < 1}))
    elif not args.quiet:
        if p is not None:
            print(f"published law {p.controller!r}: bound {bound_text(p)}")
        print(f"designed law: bound {bound_text(d)}\ncontroller: {path}\nreport: {out / 'controller_report.md'}")
        if not (d.verified and d.bound < 1):
            print("no law found certifies a bound below 1 (the noise may be too large for this family of laws)"
                  + (f"; the best law's witness: {d.witness.describe()}" if d.witness is not None else ""))
    return 0 if d.verified and d.bound < 1 else 1


def _save_certificates(args, model) -> int:
    """The local certificates of the ``model``'s (or the synthesized) law, saved as certificates.json."""
    from pathlib import Path

    from ..enums import CertificateStatus
    from .certificate_file import certificates_document
    from ..orchestration.runner import certify, prepare_controllers

    domain = args.domain or model.certificate.domain
    progress = _reporter(args.quiet)
    try:
        model, controller, _, failure = prepare_controllers(model, domain, args.synthesize, args.refine_budget,
                                                            progress)
        if failure is not None:
            print(f"netbarrier: {failure}", file=sys.stderr)
            return 1
        approaches = tuple(args.approach) if args.approach else model.certificate.approaches
        reports = certify(model, approaches, domain, controller, args.jobs, args.cluster, _cache(args), progress)
    finally:
        if progress is not None:
            progress.close()
    saved = certificates_document(model, reports)
    out = Path(args.out or ".")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "certificates.json"
    path.write_text(json.dumps(saved, indent=1))
    guarantee = any(rep.has_guarantee() for rep in reports)
    if args.json:
        print(json.dumps({"saved": str(path), "certificates": len(saved["certificates"]),
                          "verified": sum(e["status"] == CertificateStatus.VERIFIED for e in saved["certificates"]),
                          "guarantee": guarantee}))
    else:
        count = len(saved['certificates'])
        print(f"saved {count} certificate{'' if count == 1 else 's'} to {path}")
    return 0 if guarantee else 1


def _verify(args) -> int:
    """Re-validate certificates.json against the model, or (``--saved-controller DIR``) recompute the
    certificate of a saved controller file from scratch."""
    from ..errors import ModelError

    saved_dir = args.saved_controller if isinstance(args.saved_controller, str) else None
    if saved_dir is not None:
        if args.certificates is not None:
            raise ModelError("give either CERTIFICATES MODEL or MODEL --saved-controller DIR, not both")
        return _verify_controller(args, saved_dir)
    if args.certificates is None:
        raise ModelError("verify needs CERTIFICATES MODEL (or MODEL --saved-controller DIR)")
    return _verify_certificates(args)


def _verify_controller(args, saved_dir) -> int:
    """Recompute the tube certificate of the law in ``saved_dir`` on the model (nothing on disk believed)."""
    from .controller_file import controller_path, read_controller_file
    from .design_report import bound_text
    from .model_file import load_model
    from ..orchestration.design import certify_saved_law

    model = load_model(args.model)
    if _is_table(saved_dir):
        from .strategy_commands import verify_table

        return verify_table(model, args, saved_dir)
    saved = read_controller_file(saved_dir, model)
    law = certify_saved_law(model, saved, args.domain)
    claimed = _claimed_bound(controller_path(saved_dir).parent / "controller_certificate.json")
    if args.json:
        print(json.dumps({"controller": saved.path, "model": args.model, "recomputed": law.to_dict(),
                          "claimed_bound": claimed}))
    else:
        print(f"{saved.path}: law {saved.name!r} {'verified' if law.verified else 'unverified'} (recomputed from "
              f"the model, nothing on disk believed): bound {bound_text(law)} on {law.event}"
              + ("" if claimed is None else f"; the saved certificate claimed {claimed:.3g}"))
        for type_name, (gain, contraction) in (law.estimators or {}).items():
            print(f"  estimator of type {type_name!r}: the saved gain K = {gain} (in place of the model's); "
                  f"{contraction.reason}")
    return 0 if law.verified and law.bound < 1 else 1


def _claimed_bound(path):
    """The bound a saved controller_certificate.json claims (shown beside the recomputed one, never used)."""
    try:
        value = json.loads(path.read_text())["designed"]["bound"]
        return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _verify_certificates(args) -> int:
    """Re-validate certificates.json against the model: its controllers, domain mode and options."""
    from dataclasses import replace

    from .certificate_file import read_certificates, verify_saved_certificates
    from .model_file import load_model
    from ..orchestration.pipeline import barrier_options

    model = load_model(args.model)
    saved = read_certificates(args.certificates)
    domain = args.domain or model.certificate.domain

    def expected(approach, synthesized):
        opts = barrier_options(model, domain)
        return replace(opts, input_bounds=True) if synthesized else opts

    checks = verify_saved_certificates(model, saved, expected, bool(args.saved_controller), args.certificates)
    if args.json:
        print(json.dumps({"certificates": args.certificates, "model": args.model,
                          "checks": [{"label": c.label, "verified": c.verified, "message": c.message} for c in checks]}))
    else:
        for check in checks:
            print(f"{check.label}: {'verified' if check.verified else 'unverified'}: {check.message}")
    return 0 if checks and all(c.verified for c in checks) else 1


class _ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (``netbarrier run: error: argument --runs: ...``), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# The command-line limits are the model file's (netbarrier.interfaces.model_file, README "Limits"); repeated here so
# that parsing the flags imports nothing heavy (tests/test_loader_robustness.py checks they agree).
MAX_SEED = 2**63 - 1
MAX_RUNS = 10_000_000
MAX_HORIZON = 10_000
MAX_JOBS = 1024
MAX_REFINE_BUDGET = 10_000


def _int_in(low, high):
    """An argparse type: an integer ``low <= value <= high``."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer in {low}..{high}, got {text!r}")
        return value
    return parse


def _cluster_address(text):
    """An argparse type: ``local`` or a Dask scheduler address (``SCHEME://HOST:PORT`` or ``HOST:PORT``), checked
    here even when the run then has no local problem to send (a wrong flag is never silently ignored)."""
    import re

    from ..orchestration.jobs import DASK_LOCAL

    if text == DASK_LOCAL or re.fullmatch(r"[a-z][a-z0-9+.-]*://\S+|[^\s/:]+:\d+", text):
        return text
    raise argparse.ArgumentTypeError(f"expected 'local' or a Dask scheduler address such as tcp://HOST:PORT, "
                                     f"got {text!r}")


def _number(low=None, high=None, low_open=False, high_open=False):
    """An argparse type: a finite number in the given (closed unless ``*_open``) interval."""
    left, right = "(" if low_open or low is None else "[", ")" if high_open or high is None else "]"
    where = "" if low is None and high is None else \
        f" in {left}{'-inf' if low is None else f'{low:g}'}, {'inf' if high is None else f'{high:g}'}{right}"

    def parse(text):
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        ok = math.isfinite(value) and (low is None or (value > low if low_open else value >= low)) and \
            (high is None or (value < high if high_open else value <= high))
        if not ok:
            raise argparse.ArgumentTypeError(f"expected a finite number{where}, got {text!r}")
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    """The ``netbarrier`` argument parser: one sub-command per job (``run``, ``synthesize``, ``verify``, ...).

    :data:`HANDLERS` names the function :func:`main` calls for each sub-command; every option has a
    help text and every sub-command takes ``--debug``; usage errors exit 2 (the parser's ``error``
    is the project's, one line on stderr).
    """
    from ..solvers import BACKENDS

    epilog = EXIT_CODES[0].upper() + EXIT_CODES[1:] + "."
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error instead of one line")
    parser = _ArgumentParser(
        prog="netbarrier",
        description="Compositional safety controllers with probability guarantees for networks of POMDPs.",
        epilog=epilog, parents=[common],
    )
    parser.add_argument("--version", action="version", version=f"netbarrier {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def command(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text, parents=[common],
                              epilog=epilog)

    smoke = command("smoke", "solve and validate the core SOS smoke problem (checks the installation)")
    smoke.add_argument("--solver", default="clarabel", choices=tuple(BACKENDS), help="backend (default: clarabel)")
    smoke.add_argument("--json", action="store_true", help="print one JSON object")
    run = command("run", "certify, compose, simulate and report a model")
    run.add_argument("model", help="model file (.toml)")
    run.add_argument("--out", help="directory for report.md, report.html, summary.json and the figures, created "
                                   "if missing (default: none, nothing is written)")
    run.add_argument("--seed", type=_int_in(0, MAX_SEED), default=None,
                     help="Monte Carlo seed, 0 <= seed < 2^63 (default: the model's)")
    run.add_argument("--runs", type=_int_in(1, MAX_RUNS), default=None,
                     help=f"Monte Carlo runs, 1..{MAX_RUNS} (default: the model's)")
    run.add_argument("--controller", metavar="DIR", default=None,
                     help="certify and simulate the law of this controller file (a directory holding controller.toml, "
                          "or the file, as `synthesize` writes it) instead of the model's, with its estimator gain "
                          "(when it has one, re-certified stable) in place of the model's")
    _add_certificate_options(run)
    run.add_argument("--json", action="store_true", help="print the summary JSON as the last line")
    run.add_argument("--quiet", action="store_true", help="no progress lines or bars, no table")
    _add_solve_options(run)
    syn = command("synthesize", "design a law against the validated tube (SPEC 6.4): controller.toml, its certificate "
                                "and a report (--no-design: the local certificates, saved as certificates.json)")
    syn.add_argument("model", help="model file (.toml)")
    syn.add_argument("--out", help="directory for controller.toml, controller_certificate.json and "
                                   "controller_report.md (or certificates.json), created if missing (default: .)")
    syn.add_argument("--no-design", action="store_true",
                     help="no design: certify the model's (or the LMI-synthesized) law and save certificates.json")
    syn.add_argument("--estimator", action="store_true",
                     help="also design each type's Luenberger estimator gain (Kalman candidates and the local search, "
                          "each gain's error dynamics certified stable exactly) and write it into controller.toml "
                          "(default: the model's gain)")
    syn.add_argument("--budget", type=_int_in(1, MAX_REFINE_BUDGET), default=80,
                     help="Nelder-Mead evaluations of the local design stage per type (default 80)")
    syn.add_argument("--seconds-per-type", type=_number(0, low_open=True), default=55.0,
                     help="time cap of the design of each type, seconds (default 55; the local stage gets what is left)")
    syn.add_argument("--runs", type=_int_in(0, MAX_RUNS), default=None,
                     help="Monte Carlo runs judging each law, 0..10^7 (default: the model's)")
    syn.add_argument("--seed", type=_int_in(0, MAX_SEED), default=None,
                     help="Monte Carlo seed (default: the model's)")
    syn.add_argument("--strategy-inputs", dest="strategy_inputs", type=_int_in(1, 1000), default=None, metavar="N",
                     help="synthesize a grid strategy (SPEC 6.5) over N values per input coordinate instead of "
                          "designing a law, written as a table law (controller.toml + strategy.json; default: "
                          "certificate.strategy_inputs, else the design)")
    _add_certificate_options(syn)
    syn.add_argument("--json", action="store_true", help="print one JSON object (file, counts, guarantee)")
    syn.add_argument("--quiet", action="store_true", help="no progress lines or bars")
    _add_solve_options(syn)
    sim = command("simulate", "closed-loop Monte Carlo only")
    sim.add_argument("model", help="model file (.toml)")
    sim.add_argument("--runs", type=_int_in(1, MAX_RUNS), default=None,
                     help=f"Monte Carlo runs, 1..{MAX_RUNS} (default: the model's)")
    sim.add_argument("--seed", type=_int_in(0, MAX_SEED), default=None,
                     help="Monte Carlo seed, 0 <= seed < 2^63 (default: the model's)")
    sim.add_argument("--controller", default=None, help="controller name (default: the first)")
    sim.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    ver = command("verify", "re-validate saved certificates against a model")
    ver.add_argument("certificates", nargs="?", default=None,
                     help="certificates.json written by synthesize --no-design (omit with --saved-controller DIR)")
    ver.add_argument("model", help="model file (.toml) the certificates or the saved controller must belong to")
    ver.add_argument("--domain", choices=("strict", "assumed"), default=None,
                     help="domain mode the certificates must have been computed in (default: the model's)")
    ver.add_argument("--saved-controller", nargs="?", const=True, default=False, metavar="DIR",
                     help="with DIR (a directory holding controller.toml, or the file): recompute the certificate "
                          "of that designed law (and of its estimator gain, when saved) on MODEL from scratch; without: verify certificates of synthesized "
                          "controllers with the law saved in CERTIFICATES (the output says so)")
    ver.add_argument("--json", action="store_true", help="print one JSON object with every check")
    bnd = command("bound", "Theorem 3.3 / c-martingale calculator (optionally + Theorem 3.6)")
    bnd.add_argument("--gamma", type=_number(0), required=True, help="initial level gamma >= 0")
    bnd.add_argument("--lambda", dest="lam", type=_number(0, low_open=True), default=1.0,
                     help="unsafe level lambda > 0 (default 1)")
    bnd.add_argument("--kappa", type=_number(0, 1, low_open=True), default=None,
                     help="kappa in (0, 1]: below 1 the max form (Theorem 3.3); 1 or absent: the c-martingale")
    bnd.add_argument("--psi", type=_number(0), required=True, help="offset psi >= 0")
    bnd.add_argument("--horizon", type=_int_in(1, MAX_HORIZON), required=True, help=f"horizon T, 1..{MAX_HORIZON}")
    bnd.add_argument("--theta-from", type=_number(), nargs=4, metavar=("PHI0", "E_EPS", "MU", "C"),
                     help="add theta from Theorem 3.6 (Theorem 3.8)")
    check = command("check", "validate a model file and print what decides its result, with warnings")
    check.add_argument("model", help="model file (.toml)")
    check.add_argument("--verbose", action="store_true", help="list every distinct subsystem and uncovered edge")
    check.add_argument("--json", action="store_true", help="print one JSON object (summary, warnings, errors)")
    exp = command("export-grid", "write each distinct subsystem's grid abstraction (the interval Markov chain its "
                                 "grid certificate chose) as Storm DRN with interval probabilities, labels init and "
                                 "unsafe, and grid_export.json (T, sizes, netbarrier's validated bound)")
    exp.add_argument("model", help="model file (.toml)")
    exp.add_argument("--out", required=True, metavar="DIR",
                     help="directory for the .drn files and grid_export.json, created if missing")
    exp.add_argument("--json", action="store_true", help="print one JSON object (the sidecar) instead of the lines")
    exp.add_argument("--quiet", action="store_true", help="print nothing on success")
    command("solvers", "list the installed solver backends")
    return parser


def _add_certificate_options(parser):
    """The flags that override the model's ``[certificate]`` table (each validated like its key)."""
    from ..enums import CertificateKind
    from ..solvers import BACKENDS

    parser.add_argument("--approach", action="append", choices=("A", "B"),
                        help="approach, repeatable (default: certificate.approaches)")
    parser.add_argument("--domain", choices=("strict", "assumed"), default=None,
                        help="domain mode (default: certificate.domain)")
    parser.add_argument("--degree", type=int, default=None, metavar="D",
                        help="barrier degree, even, 2..20 (default: certificate.degree)")
    parser.add_argument("--kinds", default=None, metavar="K[,K...]",
                        help="certificate kinds, comma-separated, among " + ", ".join(k.value for k in CertificateKind)
                             + " (default: certificate.kinds, else every kind that applies, SPEC 2.6)")
    parser.add_argument("--solver", default=None, choices=tuple(BACKENDS),
                        help="SDP backend (default: certificate.solver, clarabel)")
    parser.add_argument("--time-budget", dest="time_budget_s", type=float, default=None, metavar="S",
                        help="seconds for the certification of each approach: the tube first, then the local "
                             "kinds while time is left (default: certificate.time_budget_s, no limit)")


def _add_solve_options(parser):
    parser.add_argument("--synthesize", action="store_true",
                        help="synthesize the controllers (LMIs + certified refinement) even if the model has some; "
                             "a model without controllers is always synthesized")
    parser.add_argument("--refine-budget", type=_int_in(1, MAX_REFINE_BUDGET), default=20,
                        help="certified evaluations of the controller refinement (default 20)")
    parser.add_argument("--jobs", type=_int_in(1, MAX_JOBS), default=1,
                        help="worker processes for the distinct local problems (default 1: serial)")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT", default=None, type=_cluster_address,
                        help="solve the local problems on this Dask scheduler, or 'local' for a local Dask cluster "
                             "of --jobs workers (extra 'dask'; replaces the process pool)")
    parser.add_argument("--cache", metavar="DIR", default=None,
                        help="result cache directory (default: $XDG_CACHE_HOME/netbarrier or ~/.cache/netbarrier)")
    parser.add_argument("--no-cache", action="store_true", help="neither read nor write the result cache")
    parser.add_argument("--memory-budget", metavar="SIZE", default=None,
                        help="memory one solve may use, bytes or with K, M, G, T (e.g. 8G), or 'off' (default: "
                             "$NETBARRIER_MEMORY_BUDGET, else half the memory available); a program that cannot fit "
                             "is refused before it is built (exit 2)")
    parser.add_argument("--solver-tolerance", type=float, default=None, metavar="TOL",
                        help="SDP gap/feasibility tolerance, 1e-14..1e-3 (default: the model's "
                             "certificate.solver_tolerance, 1e-8)")
    parser.add_argument("--solver-max-iterations", type=int, default=None, metavar="N",
                        help="SDP iteration limit, 1..100000 (default: certificate.solver_max_iterations, 200)")


def _list_solvers(args) -> int:
    from ..solvers import available_solvers

    print("\n".join(available_solvers()))
    return 0


# sub-command -> the function main() calls with the parsed arguments
HANDLERS = {"smoke": _smoke, "run": _run, "synthesize": _synthesize, "simulate": _simulate, "verify": _verify,
            "bound": _bound, "check": _check, "export-grid": _export_grid, "solvers": _list_solvers}


def sub_commands(parser: argparse.ArgumentParser) -> dict:
    """``{name: sub-parser}`` of the sub-commands of ``parser`` (:func:`build_parser`'s)."""
    return next(a.choices for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def undocumented_options(parser: argparse.ArgumentParser) -> list[str]:
    """``"COMMAND OPTION"`` for every option or argument of a sub-command of ``parser`` that has no
    help text (empty for :func:`build_parser`'s: every option documents itself and its default)."""
    return [f"{name} {'/'.join(a.option_strings) or a.dest}" for name, sub in sub_commands(parser).items()
            for a in sub._actions if not a.help]


EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: what a shell reports for a program its pipe's reader closed


def main(argv=None) -> int:
    """The ``netbarrier`` console script: parse ``argv``, run the sub-command, return its exit code.

    ``argv`` is the argument list without the program name (default ``sys.argv[1:]``).  Exit
    codes (:data:`EXIT_CODES`): 0 a guarantee, 1 none, 2 bad input (no sub-command included),
    3 internal error (``--debug`` re-raises for the traceback), 4 environment failure (a solver
    missing, out of memory, the cache not writable, Dask missing or unreachable).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help/--version
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help(sys.stderr)
        print("netbarrier: error: a sub-command is required", file=sys.stderr)
        return 2
    from ..errors import EnvironmentFailure, NetbarrierError, SolverUnavailableError

    from ..conic.memory import ENV_BUDGET

    debug = getattr(args, "debug", False)
    saved_budget = os.environ.get(ENV_BUDGET)  # --memory-budget holds for this command only
    try:
        return HANDLERS[args.command](args)
    except (EnvironmentFailure, SolverUnavailableError) as exc:  # the machine, not the input
        if debug:
            raise
        print(f"netbarrier: environment failure: {exc}", file=sys.stderr)
        return 4
    except MemoryError:
        if debug:
            raise
        print("netbarrier: environment failure: out of memory (lower certificate.degree, use fewer --jobs, or "
              "set --memory-budget so that too large a program is refused before it is built)", file=sys.stderr)
        return 4
    except NetbarrierError as exc:
        if debug:
            raise
        print(f"netbarrier: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (`netbarrier check ... | head -1`): stop quietly, as a
        devnull = os.open(os.devnull, os.O_WRONLY)  # pipe-killed program does (the rest of stdout goes nowhere)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except Exception as exc:  # a bug: one line unless --debug, distinct exit status
        if debug:
            raise
        print(f"netbarrier: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", file=sys.stderr)
        return 3
    finally:
        if saved_budget is None:
            os.environ.pop(ENV_BUDGET, None)
        else:
            os.environ[ENV_BUDGET] = saved_budget


if __name__ == "__main__":
    sys.exit(main())
