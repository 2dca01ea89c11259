"""`mrta team status`: the running team's processes, like `ros2 node list`.

    mrta team status --connect tcp/HOST:7447 [--team NAME] [--wait S] [--secure DIR --name viewer]

One line per process holding a liveliness token (mrta/<team>/alive/<role>/<name>/<instance>), with its
newest heartbeat (mrta/<team>/heartbeat/<name>) heard within --wait seconds: its seq and how long ago it
was sent. A token says the process's session is up; a heartbeat says its loop still runs (a process whose
loop hangs keeps its token but its heartbeat ages).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

WAIT = 1.5  # s: longer than a heartbeat period (mrta.wire.process.HEARTBEAT_PERIOD), so each live loop is heard


@dataclass(frozen=True)
class Member:
    role: str
    name: str
    instance: str
    heartbeat_seq: int | None = None  # None: no heartbeat heard within the wait
    heartbeat_age: float | None = None  # s between its heartbeat's send time and the listing (wall clocks)


def team_status(session, team: str, wait: float = WAIT, clock=time.time) -> list[Member]:
    """The team's processes: its liveliness tokens (a query), each with the newest heartbeat of its name heard
    within `wait` s (less once every process has been heard). Malformed keys and heartbeats are skipped (the listing is for a person, not a decision)."""
    from mrta.wire import Heartbeat, Keys, WireError, decode_sample, parse_key

    keys, beats, lock = Keys(team), {}, threading.Lock()

    def on_beat(sample) -> None:
        try:
            hb = decode_sample(sample, Heartbeat)  # its key names its sender
        except WireError:
            return
        with lock:
            beats[hb.name] = hb

    sub = session.declare_subscriber(keys.all_heartbeats, on_beat)
    try:
        tokens = set()
        for reply in session.liveliness().get(keys.all_alive(), timeout=max(wait, 0.1)):
            try:
                info = parse_key(reply.ok.key_expr)
            except (WireError, AttributeError):  # a malformed key, or an error reply
                continue
            tokens.add((info.role, info.id, info.instance))
        deadline = time.monotonic() + max(0.0, wait)
        while time.monotonic() < deadline and not _all_heard(tokens, beats, lock):
            time.sleep(0.02)  # done early once every process has been heard: no wait for a full team
    finally:
        sub.undeclare()
    now = clock()
    out = []
    with lock:
        for role, name, instance in sorted(tokens):
            hb = beats.get(name)
            seen = hb is not None and hb.role == role
            out.append(Member(role, name, instance, hb.seq if seen else None, now - hb.t if seen else None))
    return out


def _all_heard(tokens: set, beats: dict, lock: threading.Lock) -> bool:
    with lock:
        return all(name in beats and beats[name].role == role for role, name, _ in tokens)


def format_status(members: list[Member], team: str) -> str:
    if not members:
        return f"no mrta process alive in team {team!r}"
    rows = [("ROLE", "NAME", "INSTANCE", "HEARTBEAT")]
    for m in members:
        beat = "-" if m.heartbeat_seq is None else f"seq {m.heartbeat_seq}, {m.heartbeat_age:.1f} s ago"
        rows.append((m.role, m.name, m.instance, beat))
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r[:3], widths)) + "  " + r[3] for r in rows)


def cmd_team_status(args) -> int:
    import zenoh

    from mrta.errors import UserError
    from mrta.wire import Keys, WireError
    from mrta.wire.process import default_router
    from mrta.wire.session import config_from_args

    try:
        Keys(args.team)
    except WireError as exc:
        raise UserError(f"--team: {exc}") from exc
    try:
        conf = config_from_args(default_router(args), name=args.name)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    try:
        with zenoh.open(conf) as session:
            members = team_status(session, args.team, args.wait)
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    print(format_status(members, args.team), flush=True)
    return 0


def add_command(sub) -> None:
    """`mrta team status`."""
    from mrta.flags import MAX_SECONDS, bounded
    from mrta.wire.process import add_node_args

    p = sub.add_parser("team", help="the running team: `mrta team status` lists its processes")
    tsub = p.add_subparsers(dest="team_command", required=True)
    s = tsub.add_parser("status", help="list the running team's processes (liveliness tokens and heartbeats)")
    s.add_argument(
        "--wait",
        type=bounded(float, 0.0, MAX_SECONDS),
        default=WAIT,
        metavar="S",
        help=f"listen this long for heartbeats (default {WAIT:g})",
    )
    add_node_args(s, name_default="viewer", name_help="the --secure identity to read with (default: viewer)")
    s.set_defaults(func=cmd_team_status)
