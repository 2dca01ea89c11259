"""`mrta secure init`, `add` and `revoke` (argparse only; the crypto is imported when they run)."""

from __future__ import annotations

from mrta.flags import PORT, host
from mrta.run.args import SCENARIO_HELP


def _init(args) -> int:
    from mrta.config import ScenarioError, load_scenario
    from mrta.errors import UserError
    from mrta.secure.layout import LOOPBACK_HOSTS, SecureError, init
    from mrta.wire import WireError

    try:
        scenario = load_scenario(args.scenario)
        extras = list(args.extra) + [f"{name}=operator" for name in args.operator]
        m = init(args.dir, scenario, args.router_host, extras, team=args.team, port=args.port)
    except (ScenarioError, SecureError, WireError) as exc:
        raise UserError(str(exc)) from exc
    names = [n for n in m["identities"]]
    print(
        f"{args.dir}: CA and {len(names) + 1} identities for team {m['team']!r} ({scenario.name}): "
        f"router, {', '.join(names)}"
    )
    print(f"router listens on {', '.join(m['listen'])}; the others connect to tls/{m['router_hosts'][0]}:{m['port']}")
    print(f"copy {args.dir}/<name>.json5 (secret, 0600) to the host that runs <name>; keep {args.dir}/ca.key offline")
    if any(h not in LOOPBACK_HOSTS for h in m["router_hosts"]):
        print(f"guard the router's port from connection churn: docs/deploy.md sec. 8 (iptables, port {m['port']})")
    return 0


def _add(args) -> int:
    from mrta.errors import UserError
    from mrta.secure.layout import SecureError, add

    name, role = (
        (args.operator, "operator")
        if args.operator
        else (args.robot, "robot")
        if args.robot
        else (args.viewer, "viewer")
    )
    if (args.kind is not None) != (role == "robot"):
        raise UserError("--kind goes with --robot (and --robot needs it)")
    try:
        add(args.dir, name, role, args.kind)
    except SecureError as exc:
        raise UserError(str(exc)) from exc
    print(f"{name} ({role}{f', {args.kind}' if args.kind else ''}) added: {args.dir}/{name}.json5 (secret, 0600)")
    print(f"{args.dir}/router.json5 regenerated: restart the router for it to take effect")
    return 0


def _revoke(args) -> int:
    from mrta.errors import UserError
    from mrta.secure.layout import SecureError, revoke

    try:
        m = revoke(args.dir, args.name)
    except SecureError as exc:
        raise UserError(str(exc)) from exc
    print(f"{args.name} revoked (out of the router's trust bundle and its ACL; revoked: {', '.join(m['revoked'])})")
    print(
        f"{args.dir}/router.json5 regenerated: restart the router (mrta router --secure {args.dir}, "
        f"or mrta launch ... --secure {args.dir}) for it to take effect"
    )
    return 0


def add_command(sub) -> None:
    """`mrta secure init|revoke`."""
    p = sub.add_parser("secure", help="certificates and access control for a secured team (mutual TLS)")
    ss = p.add_subparsers(dest="secure_command", required=True)
    q = ss.add_parser("init", help="a CA, one identity per process of the scenario, every zenoh config")
    q.add_argument("dir", help="directory to create (refused if it already holds a team)")
    q.add_argument("--scenario", required=True, help=SCENARIO_HELP)
    q.add_argument(
        "--router-host",
        action="append",
        type=host,
        default=[],
        metavar="HOST",
        help="a name or address the other hosts dial the router by (repeatable; the first one goes "
        "into every identity's connect endpoint; default 127.0.0.1). A non-loopback host makes "
        "the router listen on tls/0.0.0.0:PORT",
    )
    q.add_argument(
        "--extra",
        action="append",
        default=[],
        metavar="NAME[=ROLE]",
        help="one more identity: a read-only viewer, or ROLE allocator|learner (repeatable)",
    )
    q.add_argument(
        "--operator",
        action="append",
        default=[],
        metavar="NAME",
        help="an operator identity: may put task operations (mrta task; docs/missions.md) (repeatable)",
    )
    q.add_argument("--port", type=PORT, default=7447, help="the router's TLS port (default 7447)")
    q.add_argument("--team", default="default", help="team id the access control is written for (default: default)")
    q.set_defaults(func=_init)
    q = ss.add_parser("add", help="one more identity in an existing team (needs DIR/ca.key); restart the router")
    q.add_argument("dir", help="the team directory of `mrta secure init`")
    g = q.add_mutually_exclusive_group(required=True)
    g.add_argument("--operator", metavar="NAME", help="an operator (may put task operations)")
    g.add_argument("--viewer", metavar="NAME", help="a read-only viewer")
    g.add_argument(
        "--robot", metavar="ID", help="a robot not in the scenario (with --kind): it may join a team launched --open"
    )
    q.add_argument("--kind", default=None, help="--robot's kind (unicycle, single_integrator)")
    q.set_defaults(func=_add)
    q = ss.add_parser("revoke", help="refuse an identity from the next router start on")
    q.add_argument("dir", help="the team directory of `mrta secure init`")
    q.add_argument("name", help="the identity to refuse")
    q.set_defaults(func=_revoke)
