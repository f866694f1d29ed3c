"""Command-line entry point.

Exit codes: 0 success, 1 no verified certificate, 2 bad input, 3 internal error.
``check`` validates a model file; ``smoke`` runs the core SOS smoke problem;
run, synthesize, simulate, verify and bound arrive with the certificates layer.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__

PLANNED = ("run", "synthesize", "simulate", "verify", "bound")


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="netbarrier",
        description="Compositional safety controllers with probability guarantees for networks of POMDPs.",
        epilog="Planned subcommands (model layer, not yet available): " + ", ".join(PLANNED),
    )
    parser.add_argument("--version", action="version", version=f"netbarrier {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks for errors")
    sub = parser.add_subparsers(dest="command")
    smoke = sub.add_parser("smoke", help="solve and validate the core SOS smoke problem")
    smoke.add_argument("--solver", default="clarabel", help="backend name (default: clarabel)")
    smoke.add_argument("--json", action="store_true", help="print one JSON object")
    smoke.set_defaults(handler=_smoke)
    check = sub.add_parser("check", help="validate a model file and print a summary")
    check.add_argument("model", help="model file (.toml)")
    check.set_defaults(handler=_check)
    solvers = sub.add_parser("solvers", help="list installed solver backends")
    solvers.set_defaults(handler=lambda args: _list_solvers())
    return parser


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
    from .errors import NetbarrierError

    try:
        return args.handler(args)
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
