"""`mrta bench NAME`'s arguments: one subcommand per benchmark, each with its own flags and help.

Argparse only: a benchmark's module (and the solver stack) is imported when it runs.
"""

from __future__ import annotations

import argparse
from importlib import import_module
from pathlib import Path
from typing import Any

from mrta.errors import UserError
from mrta.flags import SEED, bounded, seconds
from mrta.wire.process import add_rt_priority_arg

# name -> (module with main(args), help)
BENCHES = {
    "solver": ("mrta.bench.solver", "the MIQP solver against the anchors (exact references), the claims as PASS/MISS"),
    "needs": ("mrta.bench.needs", "the MIQP with head counts and requirements against without, exactness, PASS/MISS"),
    "run": ("mrta.bench.run", "the embedded loop's real-time factor and where its time goes"),
    "loop": ("mrta.bench.loop", "the distributed real-time loop's latency (a router, agents, the allocator)"),
    "online": ("mrta.bench.online", "real-time online learning: `mrta launch exp1 --realtime --online`, measured"),
    "agent": ("mrta.bench.agent", "one real-time agent process's CPU per period, idle and commanded"),
    "bodies": ("mrta.bench.bodies", "a hostile allocator driving robots at each other: the bodies' closest distance"),
    "view": ("mrta.bench.view", "the live web viewer's latency in headless Chromium, with screenshots"),
}


def _run(args: argparse.Namespace) -> int:
    if getattr(args, "json", None):  # checked before the bench: figures are written at its end
        from mrta.run.outputs import output_dir

        if Path(args.json).is_dir():
            raise UserError(f"--json {args.json}: is a directory, not a file")
        output_dir(Path(args.json).absolute().parent, "--json")
    if getattr(args, "replay", None) and not Path(args.replay).is_file():
        raise UserError(f"--replay {args.replay}: no such recording file")
    name = "mrta.bench.families" if getattr(args, "families", False) else BENCHES[args.bench][0]
    main = import_module(name).main
    return int(main(args) or 0)


def _common(p: argparse.ArgumentParser, quick: bool = True, seed: bool = True) -> None:
    if quick:
        p.add_argument("--quick", action="store_true", help="a smoke run: fewer or shorter cases")
    if seed:
        p.add_argument("--seed", type=SEED, default=0, help="seed of the generated instances or runs")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the figures to this JSON file")


def add_command(sub: Any) -> None:
    """`mrta bench solver|run|loop|online|agent|bodies|view`."""
    p = sub.add_parser("bench", help="benchmarks that print their figures (and their claims as PASS/MISS)")
    benches = p.add_subparsers(dest="bench", required=True, metavar="NAME")
    parsers = {name: benches.add_parser(name, help=text, description=text) for name, (_, text) in BENCHES.items()}
    for q in parsers.values():
        q.set_defaults(func=_run)

    _common(parsers["bodies"], quick=False, seed=False)

    q = parsers["solver"]
    _common(q)
    q.add_argument(
        "--instances",
        type=bounded(int, 1, 100_000),
        default=None,
        metavar="N",
        help="instances per size (default: the bench's, fewer with --quick)",
    )
    q.add_argument(
        "--families",
        action="store_true",
        help="per instance family (paper, adversarial, wide) and size: both engines, Gurobi (build+solve and its "
        "own runtime), SCIP, the exactness count and issue 21's targets as PASS/MISS",
    )

    q = parsers["needs"]
    _common(q)
    q.add_argument("--instances", type=bounded(int, 1, 100_000), default=None, metavar="N", help="instances per family")

    q = parsers["run"]
    _common(q)
    q.add_argument(
        "--scenario", default=None, help="this scenario alone, both modes (default: exp1, team24, team100 and targets)"
    )

    q = parsers["loop"]
    _common(q)
    q.add_argument("--scenario", default=None, help="this team alone (default: the bench's teams)")
    q.add_argument("--secure", action="store_true", help="also each team secured (mutual TLS, ACL), against plain")
    q.add_argument(
        "--no-perturb",
        action="store_true",
        help="skip the perturbations (flood, stall): two more runs of the first team",
    )
    q.add_argument(
        "--schedule",
        choices=("both", "event", "free"),
        default="both",
        help="the allocator schedules to run (default both: free, then event; the targets judge event's)",
    )
    add_rt_priority_arg(q, "the bench's allocator and router")

    q = parsers["online"]
    _common(q)
    q.add_argument("--instances", type=bounded(int, 1, 1000), default=None, metavar="RUNS", help="runs (default 1)")

    q = parsers["view"]
    _common(q, quick=False)
    q.add_argument("--scenario", default="team16", help="the real-time team (default: team16)")
    q.add_argument("--steps", type=bounded(int, 100, 100_000), default=2000, help="its steps (default 2000: 66 s)")
    q.add_argument("--out", default="out/bench_view", help="the recording, screenshots and launch log go here")
    q.add_argument(
        "--replay",
        default=None,
        metavar="FILE.rrd",
        help="the viewer alone: stream this recording at its pace instead of running the team (an A/B of what it sends)",
    )
    q.add_argument(
        "--agent-view", action="store_true", help="the robots log to the live view too (`mrta launch --agent-view`)"
    )

    q = parsers["agent"]
    _common(q, quick=False, seed=False)
    q.add_argument("--seconds", type=seconds(3600.0), default=5.0, metavar="S", help="seconds per phase")
    q.add_argument("--scenario", default="team16", help="the team the agent is part of")
