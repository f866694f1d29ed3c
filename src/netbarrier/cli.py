"""Command-line entry point.

Exit codes: 0 success, 1 no verified certificate, 2 bad input.  The modelling
subcommands (check, run, synthesize, simulate, verify, bound) arrive with the
model layer; for now the CLI reports its version, the subcommands and the
available solvers, and runs the core SOS smoke problem.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__

PLANNED = ("check", "run", "synthesize", "simulate", "verify", "bound")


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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="netbarrier",
        description="Compositional safety controllers with probability guarantees for networks of POMDPs.",
        epilog="Planned subcommands (model layer, not yet available): " + ", ".join(PLANNED),
    )
    parser.add_argument("--version", action="version", version=f"netbarrier {__version__}")
    sub = parser.add_subparsers(dest="command")
    smoke = sub.add_parser("smoke", help="solve and validate the core SOS smoke problem")
    smoke.add_argument("--solver", default="clarabel", help="backend name (default: clarabel)")
    smoke.add_argument("--json", action="store_true", help="print one JSON object")
    smoke.set_defaults(handler=_smoke)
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
        print(f"netbarrier: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
