"""Command-line entry point.

Exit codes: 0 success, 1 no verified certificate, 2 bad input, 3 internal error,
4 environment failure (cache not writable, Dask missing or unreachable).
The CLI only translates: every computation lives in the library modules.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from .. import __version__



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
    """Validate a model file and print its summary (and W-coverage warnings)."""
    from .model_file import load_model

    model = load_model(args.model)
    print(model.summary(None if args.verbose else 5))
    problems = model.range_problems()
    for problem in problems if args.verbose else problems[:5]:
        print(f"warning: {problem} (the sound composition will refuse this edge)")
    if len(problems) > 5 and not args.verbose:
        print(f"warning: ... and {len(problems) - 5} more uncovered edges (--verbose lists all)")
    return 0


def _reporter(quiet: bool):
    """The progress callback of :func:`netbarrier.run.run`: one line per phase on stderr, with the
    seconds since the command started (the same on a terminal and off one); None when quiet."""
    import time

    started = time.perf_counter()
    if quiet:
        return None

    def report(phase, message):
        print(f"[{time.perf_counter() - started:6.1f} s] {phase}: {message}", file=sys.stderr, flush=True)

    return report


def _bar(total, desc, quiet):
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="subsystem")


def _cache(args):
    from ..orchestration.jobs import ResultCache, default_cache_dir

    return None if args.no_cache else ResultCache(args.cache or default_cache_dir())


def _load(args):
    """The model file with the solver flags applied (each checked like its model key)."""
    from dataclasses import replace

    from ..errors import ModelError
    from ..options import OptionError
    from .model_file import load_model

    model = load_model(args.model)
    changes = {name: getattr(args, name) for name in ("solver_tolerance", "solver_max_iterations")
               if getattr(args, name) is not None}
    try:
        certificate = replace(model.certificate, **changes)
    except OptionError as exc:  # validated by the options themselves; the message names the flag
        raise ModelError(f"--{exc.field.replace('_', '-')} {exc.shown}; expected {exc.expected}") from None
    return replace(model, certificate=certificate) if changes else model


def _run(args) -> int:
    """validate -> local certificates -> compositions -> bounds -> Monte Carlo -> report."""
    from ..orchestration.runner import RunOptions, run
    from .outputs import write_outputs
    from .report import guarantee_text, what_to_try, why_trivial

    progress = _reporter(args.quiet)
    model = _load(args)
    if progress:
        progress("model", f"{model.name}: {len(model.instances)} instances, {len(model.distinct_subsystems())} "
                          f"distinct subsystems, horizon {model.horizon}")
    options = RunOptions(approaches=tuple(args.approach) if args.approach else None, domain=args.domain,
                         runs=args.runs, seed=args.seed, jobs=args.jobs, cluster=args.cluster, cache=_cache(args),
                         synthesize=args.synthesize, refine_budget=args.refine_budget)
    bar = _bar(len(options.approaches or model.certificate.approaches) * len(model.distinct_subsystems()),
               "local problems", args.quiet)
    result = run(model, options, progress, bar)
    if bar is not None:
        bar.close()
    if result.failure is not None:
        print(f"netbarrier: {result.failure}", file=sys.stderr)
        return 1
    written = write_outputs(result, args.out) if args.out else None
    if written is not None:
        result = written.result  # with its figures (and the errors of those that failed)
    if progress and written:
        progress("report", f"{written.report} and {written.summary} written")
    if not args.quiet:
        for g in result.guarantees:
            print(f"[{g.approach}] {g.semantics:<11} {g.status:<18} {guarantee_text(g)}  ({g.event})")
            if g.sound:
                for reason in why_trivial(g, result)[:3]:
                    print(f"      why: {reason}")
                for tip in what_to_try(g, result)[:2]:
                    print(f"      try: {tip}")
        if written:
            print(f"report: {written.report}\nsummary: {written.summary}")
    if args.json:
        print(result.to_json(indent=None))
    if result.contradicted:
        approach, g = result.contradicted[0]
        print(f"netbarrier: internal error: the Monte Carlo contradicts the verified bound of approach {approach} "
              f"({g.warnings[-1]}); no guarantee is given (please report this model)", file=sys.stderr)
    return result.exit_status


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
    from pathlib import Path

    from .certificate_file import certificates_document
    from ..orchestration.runner import certify, prepare_controllers

    model = _load(args)
    domain = args.domain or model.certificate.domain
    progress = _reporter(args.quiet)
    model, controller, _, failure = prepare_controllers(model, domain, args.synthesize, args.refine_budget, progress)
    if failure is not None:
        print(f"netbarrier: {failure}", file=sys.stderr)
        return 1
    approaches = tuple(args.approach) if args.approach else model.certificate.approaches
    reports = certify(model, approaches, domain, controller, args.jobs, args.cluster, _cache(args), progress)
    saved = certificates_document(model, reports)
    out = Path(args.out or ".")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "certificates.json"
    path.write_text(json.dumps(saved, indent=1))
    print(f"saved {len(saved['certificates'])} certificates to {path}")
    return 0 if any(rep.any_verified() for rep in reports) else 1


def _verify(args) -> int:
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

    checks = verify_saved_certificates(model, saved, expected, args.saved_controller, args.certificates)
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

    Each sub-command's ``handler`` default is the function :func:`main` calls; usage errors
    exit 2 (the parser's ``error`` is the project's, one line on stderr).
    """
    parser = _ArgumentParser(
        prog="netbarrier",
        description="Compositional safety controllers with probability guarantees for networks of POMDPs.",
        epilog="Exit codes: 0 success, 1 no verified certificate, 2 bad input, 3 internal error, "
               "4 environment failure (cache not writable, Dask missing or unreachable).",
    )
    parser.add_argument("--version", action="version", version=f"netbarrier {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="command")
    smoke = sub.add_parser("smoke", help="solve and validate the core SOS smoke problem")
    smoke.add_argument("--solver", default="clarabel", help="backend name (default: clarabel)")
    smoke.add_argument("--json", action="store_true", help="print one JSON object")
    smoke.set_defaults(handler=_smoke)
    run = sub.add_parser("run", help="certify, compose, simulate and report a model")
    run.add_argument("model", help="model file (.toml)")
    run.add_argument("--out", help="directory for report.md, report.html, summary.json and figures")
    run.add_argument("--seed", type=_int_in(0, MAX_SEED), default=None,
                     help="Monte Carlo seed, 0 <= seed < 2^63 (default: the model's)")
    run.add_argument("--runs", type=_int_in(1, MAX_RUNS), default=None,
                     help=f"Monte Carlo runs, 1..{MAX_RUNS} (default: the model's)")
    run.add_argument("--approach", action="append", choices=("A", "B"), help="approach (default: the model's)")
    run.add_argument("--domain", choices=("strict", "assumed"), default=None, help="domain mode (default: model's)")
    run.add_argument("--json", action="store_true", help="print the summary JSON as the last line")
    run.add_argument("--quiet", action="store_true", help="no progress bars, no table")
    _add_solve_options(run)
    run.set_defaults(handler=_run)
    syn = sub.add_parser("synthesize", help="local certificates only, saved as certificates.json")
    syn.add_argument("model")
    syn.add_argument("--out", help="directory for certificates.json (default: .)")
    syn.add_argument("--approach", action="append", choices=("A", "B"))
    syn.add_argument("--domain", choices=("strict", "assumed"), default=None)
    syn.add_argument("--quiet", action="store_true")
    _add_solve_options(syn)
    syn.set_defaults(handler=_synthesize)
    sim = sub.add_parser("simulate", help="closed-loop Monte Carlo only")
    sim.add_argument("model")
    sim.add_argument("--runs", type=_int_in(1, MAX_RUNS), default=None, help=f"1..{MAX_RUNS} (default: the model's)")
    sim.add_argument("--seed", type=_int_in(0, MAX_SEED), default=None, help="0 <= seed < 2^63 (default: the model's)")
    sim.add_argument("--controller", default=None, help="controller name (default: the first)")
    sim.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    sim.add_argument("--quiet", action="store_true")
    sim.set_defaults(handler=_simulate)
    ver = sub.add_parser("verify", help="re-validate saved certificates against a model")
    ver.add_argument("certificates", help="certificates.json written by synthesize")
    ver.add_argument("model")
    ver.add_argument("--domain", choices=("strict", "assumed"), default=None,
                     help="domain mode the certificates must have been computed in (default: the model's)")
    ver.add_argument("--saved-controller", action="store_true",
                     help="verify certificates of synthesized controllers with the law saved in the file "
                          "(it is not in the model); the output says so")
    ver.set_defaults(handler=_verify)
    bnd = sub.add_parser("bound", help="Theorem 3.3 / c-martingale calculator (optionally + Theorem 3.6)")
    bnd.add_argument("--gamma", type=_number(0), required=True, help="initial level gamma >= 0")
    bnd.add_argument("--lambda", dest="lam", type=_number(0, low_open=True), default=1.0,
                     help="unsafe level lambda > 0 (default 1)")
    bnd.add_argument("--kappa", type=_number(0, 1, low_open=True), default=None,
                     help="kappa in (0, 1]: below 1 the max form (Theorem 3.3); 1 or absent: the c-martingale")
    bnd.add_argument("--psi", type=_number(0), required=True, help="offset psi >= 0")
    bnd.add_argument("--horizon", type=_int_in(1, MAX_HORIZON), required=True, help=f"horizon T, 1..{MAX_HORIZON}")
    bnd.add_argument("--theta-from", type=_number(), nargs=4, metavar=("PHI0", "E_EPS", "MU", "C"),
                     help="add theta from Theorem 3.6 (Theorem 3.8)")
    bnd.set_defaults(handler=_bound)
    check = sub.add_parser("check", help="validate a model file and print a summary")
    check.add_argument("model", help="model file (.toml)")
    check.add_argument("--verbose", action="store_true", help="list every distinct subsystem and uncovered edge")
    check.set_defaults(handler=_check)
    solvers = sub.add_parser("solvers", help="list installed solver backends")
    solvers.set_defaults(handler=lambda args: _list_solvers())
    return parser


def _add_solve_options(parser):
    parser.add_argument("--synthesize", action="store_true",
                        help="synthesize the controllers (LMIs + certified refinement) even if the model has some; "
                             "a model without controllers is always synthesized")
    parser.add_argument("--refine-budget", type=_int_in(1, MAX_REFINE_BUDGET), default=20,
                        help="certified evaluations of the controller refinement (default 20)")
    parser.add_argument("--jobs", type=_int_in(1, MAX_JOBS), default=1,
                        help="worker processes for the distinct local problems (default 1: serial)")
    parser.add_argument("--cluster", metavar="tcp://HOST:PORT", default=None,
                        help="solve the local problems on this Dask scheduler (extra 'dask'; overrides --jobs)")
    parser.add_argument("--cache", metavar="DIR", default=None,
                        help="result cache directory (default: $XDG_CACHE_HOME/netbarrier or ~/.cache/netbarrier)")
    parser.add_argument("--no-cache", action="store_true", help="neither read nor write the result cache")
    parser.add_argument("--solver-tolerance", type=float, default=None, metavar="TOL",
                        help="SDP gap/feasibility tolerance, 1e-14..1e-3 (default: the model's "
                             "certificate.solver_tolerance, 1e-8)")
    parser.add_argument("--solver-max-iterations", type=int, default=None, metavar="N",
                        help="SDP iteration limit, 1..100000 (default: certificate.solver_max_iterations, 200)")


def _list_solvers() -> int:
    from ..solvers import available_solvers

    print("\n".join(available_solvers()))
    return 0


def main(argv=None) -> int:
    """The ``netbarrier`` console script: parse ``argv``, run the sub-command, return its exit code.

    ``argv`` is the argument list without the program name (default ``sys.argv[1:]``).  Exit
    codes: 0 success, 1 no verified certificate, 2 bad input, 3 internal error (``--debug``
    re-raises for the traceback), 4 environment failure.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help/--version
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 0
    from ..errors import EnvironmentFailure, NetbarrierError

    try:
        return args.handler(args)
    except EnvironmentFailure as exc:  # the machine, not the input: cache not writable, Dask missing/unreachable
        if args.debug:
            raise
        print(f"netbarrier: environment failure: {exc}", file=sys.stderr)
        return 4
    except NetbarrierError as exc:
        if args.debug:
            raise
        print(f"netbarrier: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug: one line unless --debug, distinct exit status
        if args.debug:
            raise
        print(f"netbarrier: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
