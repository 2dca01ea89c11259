"""`mrta router` and `mrta launch`'s arguments (argparse only; the launcher is imported when it runs)."""

from __future__ import annotations

from mrta.allocator.node.defaults import SCHEDULE, SCHEDULES
from mrta.flags import PORT, SEED, STEPS, seconds
from mrta.launch.supervisor import GRACE

READY_TIMEOUT = 180.0  # s for a child's "ready" line (a learner may train its a-priori GPs first)

FAULTS_HELP = """\
scripted faults ([[faults]] in the scenario, or --faults FILE; docs/faults.md):
  [[faults]]
  t = 4.0                # s of run time from the allocator's first step (lock-step: step round(t/dt))
  process = "allocator"  # a robot id, "allocator", "learner" or "router"
  action = "stop"        # kill (kill -9) | stop (SIGSTOP, SIGCONT after duration) | restart (kill, start again)
  duration = 2.0         # s, stop only
The launcher performs them and measures them from outside: its own zenoh session
(states, allocations, psi, stamped at receipt) and the agents' exit stats (the
times each robot went to zero velocity, was commanded again, applied a command
older than its watchdog). It prints the fault table and writes it into
OUT/summary.json under "faults": per fault stop, drop, re-assign, recover (from
the fault's end), stale commands applied, stall (longest gap between
allocations). A fault naming the router runs the router as a child process
(`mrta router`) so it can be stopped and restarted on its port. A kill of the
allocator or the router ends the run 3 s later (unless a restart follows).
"""


def _router(args) -> int:
    from mrta.launch.router import cmd_router

    return cmd_router(args)


def _launch(args) -> int:
    from mrta.launch.launcher import cmd_launch

    return cmd_launch(args)


def add_commands(sub) -> None:
    """`mrta router`, `mrta launch` and `mrta team`."""
    from mrta.launch.team_status import add_command as add_team
    from mrta.wire.process import add_log_args, add_rt_priority_arg
    from mrta.wire.session import add_zenoh_args

    p = sub.add_parser("router", help="a zenoh router (a Python session in router mode)")
    add_zenoh_args(p, default_mode="router")
    p.add_argument("--name", default="router", help="the identity --secure DIR picks (default: router)")
    p.add_argument(
        "--budgets",
        metavar="SCENARIO",
        help="real time: hold each robot of this scenario to a few times its keys' rates on every link "
        "(docs/protocol.md sec. 4.3): a flooding peer's excess is dropped here, before anyone receives it",
    )
    p.add_argument("--team", default="default", help="the team whose keys --budgets names (default: default)")
    add_log_args(p)
    add_rt_priority_arg(p, "the router")
    p.set_defaults(func=_router)

    _add_launch(sub)
    add_team(sub)


def _add_launch(sub) -> None:
    from mrta.run.args import SCENARIO_HELP, add_online_args
    from mrta.wire.process import add_log_args, add_rt_priority_arg
    from mrta.wire.session import add_zenoh_flags

    p = sub.add_parser(
        "launch",
        help="the whole distributed system from one scenario file",
        description="The whole distributed system from one scenario file.",
        epilog=FAULTS_HELP,
    )
    p.add_argument("scenario", help=SCENARIO_HELP)
    p.add_argument("--mode", choices=("robust", "baseline"), default="robust", help="the allocator's")
    p.add_argument("--realtime", action="store_true", help="every process on its own clock (default: lock-step)")
    p.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default=SCHEDULE,
        help="--realtime: the allocator's schedule (`mrta allocator --schedule`): event (default) or free",
    )
    add_rt_priority_arg(
        p,
        "the allocator (`mrta allocator --rt-priority`; the router runs in this process: "
        "`mrta router --rt-priority` for it)",
    )
    add_online_args(
        p,
        "the learner learns the disturbances while the team works (lock-step: on the step "
        "schedule of `mrta run --online`, the same trace; --realtime: refits on a timer)",
    )
    _add_viewer(p)
    _add_run(p)
    add_zenoh_flags(
        p.add_argument_group("zenoh"),
        {
            "connect": "use this router instead of starting one (repeatable)",
            "listen": "the started router also listens here for other hosts: tls/0.0.0.0:7447 with --secure "
            "(plaintext tcp/0.0.0.0:7447 needs --insecure)",
            "config": "zenoh JSON5 config file, the base of the started router's (mrta's required settings "
            "merged in, a contradiction is an error)",
            "secure": "run secured with the identities of `mrta secure init DIR`: the router on TLS only "
            "(mutual TLS, the ACL of DIR/router.json5), each child with its own certificate",
            "insecure": "allow a plaintext --listen endpoint reachable from other hosts",
            "gossip_scouting": "gossip in the started router (for peers that meet through it)",
        },
    )
    p.add_argument("--team", default="default", help="team id: keys live under mrta/<team>/")
    add_log_args(p)
    p.set_defaults(func=_launch)


def _add_viewer(p) -> None:
    from mrta.run.args import add_rerun_args

    g = p.add_argument_group(
        "rerun (--connect is the zenoh router's here; --rerun-connect/--rerun-url name a running viewer)"
    )
    g.add_argument(
        "--viewer",
        choices=("web", "native", "none"),
        default="web",
        help="web: the Rerun web viewer on loopback (default; at a terminal it keeps serving "
        "after the run until Ctrl-C); native: the desktop viewer",
    )
    g.add_argument(
        "--serve", "--serve-web", dest="viewer", action="store_const", const="web", help="the web viewer (the default)"
    )
    g.add_argument("--headless", dest="viewer", action="store_const", const="none", help="no viewer")
    add_rerun_args(
        g,
        "stream to the viewer running at --grpc-port (a local `rerun`) and start none",
        "stream to this running viewer and start none",
    )
    g.add_argument(
        "--record",
        "--save",
        dest="record",
        default=None,
        metavar="FILE",
        help="save the live recording of every process (allocator, robots, learner) to FILE (.rrd)",
    )
    g.add_argument(
        "--agent-view",
        action="store_true",
        help="the robot processes log their measured poses, inputs and events to the live view too (off by "
        "default: the allocator's view already shows every robot, and a browser's viewer takes in a few dozen "
        "messages a second)",
    )


def _add_run(p) -> None:
    p.add_argument(
        "--print",
        action="store_true",
        help="print the commands of the launch (one per line, shell-quoted: to start them on several hosts "
        "by hand) and start nothing",
    )
    p.add_argument("--out", default=None, help="output directory (default out/<scenario>)")
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument(
        "--open",
        action="store_true",
        help="robots not in the scenario may join while it runs: `mrta agent --id ID --kind K --pose X,Y` "
        "(as the scenario's [team] open = true; docs/missions.md)",
    )
    p.add_argument("--steps", type=STEPS, default=None, help="stop after N steps (default: the scenario's duration)")
    p.add_argument(
        "--faults",
        default=None,
        metavar="FILE",
        help="perform the [[faults]] of this TOML file (instead of the scenario's own); see below",
    )
    p.add_argument(
        "--skip-agent",
        action="append",
        default=[],
        metavar="ID",
        help="do not start this robot here (it runs on another machine); repeatable",
    )
    p.add_argument("--web-port", type=PORT, default=9090, help="web viewer HTTP port (loopback)")
    p.add_argument("--grpc-port", type=PORT, default=9876, help="Rerun gRPC port (loopback)")
    p.add_argument(
        "--grace",
        type=seconds(),
        default=GRACE,
        metavar="S",
        help="after the stop (SIGTERM), kill a child still running after this long",
    )
    p.add_argument(
        "--ready-timeout",
        type=seconds(),
        default=READY_TIMEOUT,
        metavar="S",
        help="give up when a child is not ready within this long",
    )
