"""Command-line entry point.

Exit codes: 0 success, 1 no verified certificate, 2 bad input, 3 internal error,
4 environment failure (cache not writable, Dask missing or unreachable).
The CLI only translates: every computation lives in the library modules.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys

from . import __version__



def _smoke(args) -> int:
    """Certify the smallest core case: a lower bound of a quartic, and validate it."""
    from .poly import variables
    from .sos import SOSProgram, solve_program
    from .verify import verify_certificate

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
    from .io import load_model

    model = load_model(args.model)
    print(model.summary())
    for problem in model.range_problems():
        print(f"warning: {problem} (the sound composition will refuse this edge)")
    return 0


def _approaches(model, requested):
    return tuple(requested) if requested else model.certificate.approaches


def _controllers(model, domain, args):
    """The model and the controller name to certify: synthesized when asked or when the model has none."""
    from .pipeline import SYNTHESIZED, synthesize_controllers

    if not (args.synthesize or not model.controllers()):
        return model, None, []
    bar = _bar(len(model.distinct_subsystems()), "synthesis", args.quiet)
    model, records = synthesize_controllers(model, domain, args.refine_budget, bar)
    if bar is not None:
        bar.close()
    if SYNTHESIZED not in model.controllers():
        failed = [f"{r['type']} {r['parameters']}: " + "; ".join(a["reason"] for a in r["lmi"]) for r in records
                  if "refinement" not in r]
        raise _NoController("no controller could be synthesized: " + " | ".join(failed))
    if not args.quiet:
        for r in records:
            ref = r["refinement"]
            bound = (f"certified local bound {ref['best']['bound']:.4g}, from {ref['start']['bound']:.4g} at the "
                     f"LMI design" if ref["best"]["status"] == "verified" else "no certificate verified")
            print(f"synthesized for {r['type']} {r['parameters'] or ''}: {ref['law']} ({bound}, "
                  f"{len(ref['history'])} evaluations)", file=sys.stderr)
    return model, SYNTHESIZED, records


class _NoController(Exception):
    """No controller was given and none could be synthesized (exit status 1)."""


def _certify(model, approaches, domain, args, controller=None):
    from .jobs import ResultCache, default_cache_dir
    from .pipeline import certify_approach

    cache = None if args.no_cache else ResultCache(args.cache or default_cache_dir())
    bar = _bar(len(approaches) * len(model.distinct_subsystems()), "certificates", args.quiet)
    reports = [certify_approach(model, a, domain, bar, args.jobs, args.cluster, cache, controller)
               for a in approaches]
    if bar is not None:
        bar.close()
    if not args.quiet:
        for rep in reports:
            st = rep.stats
            print(f"[{rep.approach}] {st.problems} local problems, {st.distinct} distinct, {st.cache_hits} from "
                  f"the cache, {st.solved} solved in {st.seconds:.1f} s" +
                  (f"; raised: {', '.join(st.raised)}" if st.raised else ""), file=sys.stderr)
    return reports


def _bar(total, desc, quiet):
    if quiet or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="subsystem")


def _run(args) -> int:
    """validate -> local certificates -> compositions -> bounds -> Monte Carlo -> report."""
    import time
    from pathlib import Path

    from .figures import plot_trajectories
    from .inputs import check_input_bounds
    from .io import load_model
    from .published import check_published
    from .report import html_report, markdown, summary
    from .simulate import simulate

    started = time.perf_counter()
    model = load_model(args.model)
    domain = args.domain or model.certificate.domain
    timings = {"load_s": time.perf_counter() - started}
    t = time.perf_counter()
    model, controller, synthesis = _controllers(model, domain, args)
    timings["synthesis_s"] = time.perf_counter() - t
    t = time.perf_counter()
    reports = _certify(model, _approaches(model, args.approach), domain, args, controller)
    timings["certificates_s"] = time.perf_counter() - t
    out = Path(args.out) if args.out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    runs = args.runs or model.simulation.runs
    seed = model.simulation.seed if args.seed is None else args.seed
    monte_carlo, figures, input_warnings = {}, {}, []
    for rep in reports:
        network = model.network(rep.controller)
        middle = network.instances[len(network) // 2].name
        monte_carlo[rep.approach] = simulate(network, runs, model.horizon, rng=seed, initial=model.simulation.initial,
                                             memory_budget_mb=model.simulation.memory_budget_mb, record=middle,
                                             progress=False if args.quiet else None)
        if out is not None:
            inst = network.instances[network.index(middle)]
            figures[f"controller {rep.approach}"] = plot_trajectories(
                monte_carlo[rep.approach], inst.subsystem, out / f"trajectories_{rep.approach}.png",
                f"controller {rep.approach}, {middle}: 10 noise realisations")
        inst = network.instances[0]
        for check in check_input_bounds(inst.subsystem, inst.estimator, inst.controller):
            if not check.certified:
                input_warnings.append(f"controller {rep.approach}: {check.input} is not certified within its "
                                      f"{check.side} bound {check.bound:g} on X x W; worst value "
                                      f"{check.worst_value:.4g} at {check.worst_point}")
    timings["monte_carlo_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - started
    data = summary(model, reports, monte_carlo, check_published(), timings, domain)
    data["input_warnings"] = input_warnings
    data["local_problems"] = {rep.approach: dataclasses.asdict(rep.stats) for rep in reports}
    data["synthesis"] = synthesis
    if out is not None:
        text = markdown(data, figures)
        (out / "report.md").write_text(text)
        (out / "report.html").write_text(html_report(text, figures))
        (out / "summary.json").write_text(json.dumps(data, indent=2, default=str))
    if not args.quiet:
        for g in data["guarantees"]:
            value = g["safety_probability_lower_bound"]
            if g["status"] == "small-gain-violated" and g["constants"].get("cycle"):
                cycle = g["constants"]["cycle"]
                names = " -> ".join(cycle[:4] + (["..."] if len(cycle) > 4 else []) + cycle[:1])
                text = f"cycle {names} ({len(cycle)} instances) has gain {g['constants']['max_cycle_gain']:.4g} >= 1"
            elif g["semantics"] == "paper-max":
                text = f"paper's formula gives {value} (NOT a guarantee: SPEC 4.1)" if value is not None else "-"
            else:
                text = f"safety >= {value}" if g["status"] == "verified" else "no guarantee"
            print(f"[{g['approach']}] {g['semantics']:<11} {g['status']:<18} {text}  ({g['event']})")
    if args.json:
        print(json.dumps(data, default=str))
    return 0 if any(rep.any_verified() for rep in reports) else 1


def _bound(args) -> int:
    from .bounds import c_martingale, theorem_3_3, theorem_3_6, theorem_3_8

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
                from .errors import ModelError

                raise ModelError(f"argument --theta-from: {label} is {value!r}; expected a number {what}")
        result = theorem_3_8(delta, theta_3_6 := theorem_3_6(phi0, level, mu, c, args.horizon))
        print(f"theta {theta_3_6.value!r} ({theta_3_6.theorem}, branch {theta_3_6.branch})")
    print(f"delta {result.value!r}\nsafety {result.safety!r}\nbranch {result.branch} ({result.theorem})")
    return 0


def _simulate(args) -> int:
    from .io import load_model
    from .simulate import simulate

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
    print(json.dumps(data))
    return 0


def _synthesize(args) -> int:
    from pathlib import Path

    from .io import load_model

    model = load_model(args.model)
    domain = args.domain or model.certificate.domain
    model, controller, _ = _controllers(model, domain, args)
    reports = _certify(model, _approaches(model, args.approach), domain, args, controller)
    saved = {"netbarrier_certificates": 1, "model": model.name, "model_file": model.path, "domain": domain,
             "certificates": []}
    for rep in reports:
        for type_name, params, count, r in rep.locals:
            entry = {"type": type_name, "parameters": [list(p) for p in params], "approach": rep.approach,
                     "status": r.status.value, "reason": r.reason, "degree": r.options.degree,
                     "input_bounds": r.options.input_bounds}
            if controller is not None:  # a synthesized law is not in the model file: save it
                law = model._built[(type_name, params)][2][controller].law
                entry["controller"] = {"name": controller, "laws": [p.to_json() for p in law]}
            if r.verified:
                c = r.constants
                entry.update(r.barrier.to_json(), gamma=c.initial_level,
                             psi=c.offset_sum, rho=c.gain_sum,
                             decisions=[float(v) for v in r.verification.decisions])
            saved["certificates"].append(entry)
    out = Path(args.out or ".")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "certificates.json"
    path.write_text(json.dumps(saved, indent=1))
    print(f"saved {len(saved['certificates'])} certificates to {path}")
    return 0 if any(rep.any_verified() for rep in reports) else 1


def _verify(args) -> int:
    from pathlib import Path

    from dataclasses import replace

    from .certificates import revalidate_local_barrier
    from .errors import ModelError
    from .systems import make_controller
    from .io import load_model
    from .pipeline import barrier_options
    from .poly import Polynomial

    model = load_model(args.model)
    path = Path(args.certificates)
    try:
        saved = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: file not found") from None
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: not a readable JSON certificate file ({exc})") from None
    if not isinstance(saved, dict) or saved.get("netbarrier_certificates") != 1:
        raise ModelError(f"{path}: not a netbarrier certificate file (key netbarrier_certificates missing)")
    ok_all = True
    for k, entry in enumerate(saved.get("certificates", [])):
        try:
            params = tuple(tuple(p) for p in entry["parameters"])
            built = model._built.get((entry["type"], params))
            if built is None:
                raise ModelError(f"{path}: certificates[{k}] is for type {entry['type']!r} with parameters "
                                 f"{dict(params)}, which the model {model.path} does not have")
            if entry["status"] != "verified":
                print(f"{entry['type']} {entry['approach']}: saved as {entry['status']}, nothing to verify")
                ok_all = False
                continue
            sub, est, ctrls = built
            opts = replace(barrier_options(model, saved.get("domain"), entry["degree"]),
                           input_bounds=bool(entry.get("input_bounds", False)))
            if "controller" in entry:
                laws = tuple(Polynomial.from_json(p) for p in entry["controller"]["laws"])
                ctrl = make_controller(sub, est, laws, entry["controller"]["name"])
            else:
                ctrl = ctrls[entry["approach"]]
            claimed = {k: entry[k] for k in ("gamma", "psi", "rho")}
            result = revalidate_local_barrier(sub, est, ctrl, entry["approach"], opts, entry["decisions"], claimed)
            saved_barrier = Polynomial.from_json(entry)
            if result.verified and not saved_barrier.equals(result.barrier):
                ok_all = False
                print(f"{entry['type']} {entry['approach']}: unverified (the saved barrier polynomial differs "
                      f"from the one its decisions define)")
                continue
        except (KeyError, TypeError) as exc:
            raise ModelError(f"{path}: certificates[{k}] is malformed (missing or bad {exc})") from None
        ok_all &= result.verified
        print(f"{entry['type']} {entry['approach']}: {result.status.value} ({result.reason})")
    return 0 if ok_all else 1


class _ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (``netbarrier run: error: argument --runs: ...``), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# The command-line limits are the model file's (netbarrier.io.model_file, README "Limits"); repeated here so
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
    sim.add_argument("--quiet", action="store_true")
    sim.set_defaults(handler=_simulate)
    ver = sub.add_parser("verify", help="re-validate saved certificates against a model")
    ver.add_argument("certificates", help="certificates.json written by synthesize")
    ver.add_argument("model")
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
    check.set_defaults(handler=_check)
    solvers = sub.add_parser("solvers", help="list installed solver backends")
    solvers.set_defaults(handler=lambda args: _list_solvers())
    return parser


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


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


def _list_solvers() -> int:
    from .solvers import available_solvers

    print("\n".join(available_solvers()))
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help/--version
        return int(exc.code or 0)
    if args.command is None:
        parser.print_help()
        return 0
    from .errors import EnvironmentFailure, NetbarrierError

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
    except _NoController as exc:
        print(f"netbarrier: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a bug: one line unless --debug, distinct exit status
        if args.debug:
            raise
        print(f"netbarrier: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
