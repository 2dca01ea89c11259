"""`mrta`: the command line (DESIGN.md sec. 3). Each subcommand is a thin shell.

Errors the user can fix (bad files, bad arguments) are reported in one line
on stderr with exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import sys

from mrta.errors import UserError


def _cmd_solve(args) -> int:
    from allocator.instance import InstanceError, solve_instance

    try:
        with open(args.instance, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as exc:
        raise UserError(f"{args.instance}: cannot read: {exc.strerror}") from exc
    except json.JSONDecodeError as exc:
        raise UserError(f"{args.instance}: line {exc.lineno} column {exc.colno}: invalid JSON: {exc.msg}") from exc
    try:
        out = solve_instance(data)
    except InstanceError as exc:
        raise UserError(f"{args.instance}: {exc}") from exc
    json.dump(out, sys.stdout, indent=None if args.compact else 2)
    sys.stdout.write("\n")
    return 0 if out["status"] == "optimal" else 1


def _cmd_bench(args) -> int:
    if args.what == "solver":
        from allocator.bench import main as bench_solver

        return bench_solver(args)
    if args.what == "run":
        from mrta.bench_run import main as bench_run

        return bench_run(args)
    if args.what == "loop":
        from mrta.bench_loop import main as bench_loop

        return bench_loop(args)
    raise UserError(f"bench: unknown benchmark {args.what!r}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mrta", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("solve", help="solve one MIQP instance (JSON) and print the solution JSON")
    p.add_argument("instance", help="instance JSON file (DESIGN.md sec. 3)")
    p.add_argument("--compact", action="store_true", help="print the solution on one line")
    p.set_defaults(func=_cmd_solve)

    p = sub.add_parser("bench", help="benchmarks that print their figures")
    p.add_argument("what", choices=["solver", "run", "loop"],
                   help="solver: MIQP vs anchors; run: embedded loop; loop: distributed real-time latency")
    p.add_argument("--quick", action="store_true", help="fewer instances (a smoke run)")
    p.add_argument("--instances", type=int, default=None, help="instances per size")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    p.add_argument("--scenario", default=None, help="bench run: the scenario (default exp1)")
    p.set_defaults(func=_cmd_bench)

    from mrta.commands import add_commands

    add_commands(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"mrta {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mrta {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
