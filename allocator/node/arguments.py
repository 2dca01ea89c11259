"""`mrta allocator`'s arguments. Only argparse here: `mrta --help` and the other processes never import the solver."""

from __future__ import annotations

from mrta.allocator.node.defaults import (
    PSI_MAX_AGE,
    PSI_TIMEOUT,
    SCHEDULE,
    SCHEDULES,
    START_TIMEOUT,
    STATE_TIMEOUT,
)
from mrta.flags import SEED, STEPS, seconds
from mrta.run.args import SCENARIO_HELP
from mrta.wire.process import add_node_args, add_rt_priority_arg
from mrta.wire.timing import Timing


def _run(args) -> int:
    from mrta.allocator.node.process import cmd_allocator

    return cmd_allocator(args)


def add_command(sub) -> None:
    """`mrta allocator`."""
    p = sub.add_parser("allocator", help="the central allocator: states and Psi in, commands and allocation out")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument("--mode", choices=("robust", "baseline"), default="robust", help="robust: with the learner's Psi")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the run (recorded in summary.json)")
    p.add_argument("--realtime", action="store_true", help="fixed-rate loop on the wall clock instead of lock-step")
    p.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default=SCHEDULE,
        help="real time: event (default): each step as soon as every robot's fresh state is in, "
        f"on a grid of period dt, at the latest {Timing.of(1.0).event_deadline:g} dt after its grid point "
        "(late robots from their last state); free: each step at its grid point from whatever "
        "states are in",
    )
    p.add_argument(
        "--open",
        action="store_true",
        help="robots not in the scenario may join while it runs (as the scenario's [team] open = true)",
    )
    p.add_argument("--steps", type=STEPS, default=None, help="stop after N steps (default: the scenario's duration)")
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument(
        "--rerun-url",
        action="append",
        default=[],
        metavar="URL",
        help="stream the live recording to this running Rerun viewer's gRPC URL (repeatable)",
    )
    p.add_argument("--recording-id", default=None, help="Rerun recording id (the same in every process)")
    p.add_argument("--record", default=None, metavar="FILE", help="also save the live recording to FILE (.rrd)")
    p.add_argument(
        "--state-timeout",
        type=seconds(),
        default=STATE_TIMEOUT,
        metavar="S",
        help="lock-step: leave a robot out of a step after waiting this long for its state",
    )
    p.add_argument(
        "--psi-timeout",
        type=seconds(),
        default=PSI_TIMEOUT,
        metavar="S",
        help="lock-step: wait this long for the learner's Psi of a step",
    )
    p.add_argument(
        "--psi-max-age",
        type=seconds(),
        default=PSI_MAX_AGE,
        metavar="S",
        help="use a robot's last Psi up to this age, then the nominal model",
    )
    p.add_argument(
        "--state-max-age",
        type=seconds(),
        default=None,
        metavar="S",
        help="real time: leave out a robot whose newest state is older (default: max(0.5 s, 5 dt))",
    )
    p.add_argument(
        "--start-timeout",
        type=seconds(),
        default=START_TIMEOUT,
        metavar="S",
        help="wait this long for the whole team before step 0",
    )
    add_rt_priority_arg(p, "the allocator")
    add_node_args(p, name_default="allocator")
    p.set_defaults(func=_run)
