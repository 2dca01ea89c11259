"""`mrta learner`'s arguments (argparse only; the learner itself is imported when it runs)."""

from __future__ import annotations

import argparse

from mrta.flags import MAX_STEPS, SEED, bounded, seconds
from mrta.learner.node.node import NAME


def _run(args) -> int:
    from mrta.learner.node.process import cmd_learner

    return cmd_learner(args)


def add_command(sub) -> None:
    from mrta.run.args import SCENARIO_HELP
    from mrta.wire.process import add_node_args

    p = sub.add_parser(
        "learner",
        help="the learner process: robot states in, Psi hull vertices out",
        description="The learner process: robot states in, each robot's Psi hull vertices out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument(
        "--seed",
        type=SEED,
        default=0,
        help="seed of the a-priori collection drive (as `mrta run --seed`); online: the optimiser's",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="the team runs in real time: Psi at most once per robot per period, never blocking, "
        "online refits on a timer (default: lock-step, once per robot per step, online refits "
        "on the deterministic step schedule of `mrta run --online`)",
    )
    p.add_argument(
        "--online",
        action="store_true",
        help="learn the GPs from the robots' streams, starting from no data (default: a-priori models)",
    )
    p.add_argument(
        "--refit-every",
        type=seconds(),
        default=None,
        metavar="S",
        help="online: refit a model with new samples at least every S seconds (lock-step: every "
        "round(S / dt) steps; default: the scenario's [learner] refit_every, 2)",
    )
    p.add_argument(
        "--refit-samples",
        type=bounded(int, 1, MAX_STEPS),
        default=None,
        metavar="N",
        help="online: refit a model as soon as N new samples are stored (default: [learner], 25)",
    )
    p.add_argument(
        "--optimize-every",
        type=bounded(int, 1, MAX_STEPS),
        default=None,
        metavar="K",
        help="online: re-optimise the hyperparameters every K refits (default: [learner], 5; "
        "also when the data doubled); the others keep them",
    )
    p.add_argument(
        "--refit-delay",
        type=bounded(int, 1, 10_000),
        default=None,
        metavar="D",
        help="online, lock-step: a refit started at step k answers the states of steps >= k + D "
        "(default: the scenario's [learner] refit_delay; as `mrta run --online`)",
    )
    add_node_args(p, name_default=NAME)
    p.set_defaults(func=_run)
