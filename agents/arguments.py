"""`mrta agent`'s arguments (argparse only; the agent itself is imported when it runs)."""

from __future__ import annotations

from mrta.flags import bounded, seconds
from mrta.run.args import SCENARIO_HELP
from mrta.wire.process import add_node_args


def _run(args) -> int:
    from mrta.agents.node.process import cmd_agent

    return cmd_agent(args)


def _check(args) -> int:
    from mrta.agents.check import cmd_check_body

    return cmd_check_body(args)


def _ros2_team(args) -> int:
    from mrta.agents.ros2_team import cmd_ros2_team

    return cmd_ros2_team(args)


def add_command(sub) -> None:
    """`mrta agent`, `mrta check-body` and `mrta ros2-team`."""
    p = sub.add_parser("agent", help="one robot: its simulated body, its state out, commands in")
    p.add_argument("--id", required=True, help="the robot's id in the scenario (or a new one, with --kind, --pose)")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument("--kind", default=None, help="a robot not in the scenario: its kind (it joins a team that is open)")
    p.add_argument(
        "--pose",
        default=None,
        metavar="X,Y[,THETA]",
        help="a robot not in the scenario: where it starts (m, rad; a negative X: --pose=-0.5,0.5)",
    )
    p.add_argument(
        "--open",
        action="store_true",
        help="the team is open: its own safety filter also keeps clear of robots not in the scenario (a robot "
        "given --kind and --pose is open anyway)",
    )
    p.add_argument("--realtime", action="store_true", help="own fixed-rate clock instead of lock-step")
    p.add_argument(
        "--watchdog",
        type=seconds(),
        default=None,
        metavar="S",
        help="zero velocity when the newest command is older than this (default: 3 dt)",
    )
    p.add_argument(
        "--republish",
        type=seconds(),
        default=None,
        metavar="S",
        help="lock-step: re-publish the state this often while waiting for its command (default 0.2)",
    )
    p.add_argument(
        "--body",
        default="sim",
        metavar="NAME",
        help="what moves: sim (default), ros2, module:factory, or an installed `mrta.bodies` "
        "entry point (docs/driver.md)",
    )
    p.add_argument(
        "--body-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option for the body's factory (repeatable), e.g. pose_topic=/tb3/odom",
    )
    p.add_argument(
        "--no-safety-filter",
        action="store_true",
        help="apply commands without the robot's own barrier filter (default: filter every command)",
    )
    p.add_argument("--live-view", action="store_true", help="log to MRTA_RERUN_URL's view (launch --agent-view)")
    add_node_args(p, name_help="identity for --secure DIR (default: the --id)")
    p.set_defaults(func=_run)

    p = sub.add_parser("check-body", help="check a robot body (driver) against the Body contract (docs/driver.md)")
    p.add_argument("body", help="body name: sim, ros2, module:factory, or an `mrta.bodies` entry point")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument("--id", required=True, help="the robot's id in the scenario")
    p.add_argument("--body-option", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--no-move", action="store_true", help="skip the motion check (it drives the robot a few cm)")
    p.set_defaults(func=_check)

    p = sub.add_parser("ros2-team", help="the team's allocation and goals as ROS 2 topics (RViz markers)")
    p.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    p.add_argument(
        "--rate",
        type=bounded(float, 0.0, 1000.0, above=True),
        default=5.0,
        metavar="HZ",
        help="publishing rate (default 5 Hz)",
    )
    p.add_argument("--frame", default="map", help="frame id of the markers (the arena frame; default map)")
    add_node_args(p, name_help="identity for --secure DIR (default: viewer, the read-only one)")
    p.set_defaults(func=_ros2_team)
