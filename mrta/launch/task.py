"""`mrta task add|update|cancel|list`: an operator's commands against a running team (docs/missions.md sec. 3).

    mrta task add --connect tcp/127.0.0.1:7447 t5 --kind go_to_goal --goal 0.3,0 [--pi-star W] [--param K=V ...]
    mrta task update --connect ... t5 --goal -0.5,0.2        mrta task cancel --connect ... t5
    mrta task list --connect ...                              (each with --secure DIR --name NAME)

Exit 0 once the allocator acknowledged the operation, 2 with one line when it refused it (its reason and the
key), or when no allocator subscribed, or answered, within --timeout.
"""

from __future__ import annotations

import math
import threading
import time

from mrta import validate
from mrta.errors import UserError

TIMEOUT = 10.0  # s for the allocator's answer (it applies an operation between two steps)


def _floats(text: str, flag: str, length: int | None = None) -> list:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UserError(f"{flag}: expected numbers separated by commas, got {text!r}") from None
    if not all(math.isfinite(v) for v in values) or (length is not None and len(values) != length):
        raise UserError(
            f"{flag}: expected {length or ''} finite numbers separated by commas, got {text!r}".replace("  ", " ")
        )
    return values


def _table(args) -> dict:
    """The operation's keys from the flags: --goal, --pi-star, --T, --complete-below/--hold, --param K=V."""
    table: dict = {}
    if getattr(args, "goal", None) is not None:
        table["goal"] = _floats(args.goal, "--goal", 2)
    for flag, key in (("pi_star", "pi_star"), ("T", "T"), ("complete_below", "energy_below"), ("hold", "hold_s")):
        if getattr(args, flag, None) is not None:
            table[key] = args.__dict__[flag]
    for item in args.param or []:
        key, sep, value = item.partition("=")
        if not sep or not validate.ID_RE.fullmatch(key):
            raise UserError(f"--param {item!r}: expected KEY=VALUE (numbers: 0.4, or a point: 0.3,0)")
        v = _floats(value, f"--param {key}")
        table[key] = v[0] if len(v) == 1 else v
    return table


def _session(args):
    import zenoh

    from mrta.wire.process import default_router
    from mrta.wire.session import config_from_args

    try:
        conf = config_from_args(default_router(args))
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc


def _operate(args) -> int:
    import zenoh

    from mrta.wire import Keys, WireError, decode, encode
    from mrta.wire.tasks import ACK, TaskOp, TaskReply, op_values

    keys = Keys(args.team)
    name = args.name
    try:
        params, values = op_values(_table(args)) if args.task_command != "cancel" else ((), ())
        op = TaskOp(
            name, time.time_ns() // 1000, args.task_command, args.id, getattr(args, "kind", "") or "", params, values
        )
    except WireError as exc:
        raise UserError(f"{exc.detail or exc.reason}") from None
    got, done = [], threading.Event()

    def on_reply(sample):
        try:
            reply = decode(sample.payload.to_bytes(), TaskReply, str(sample.key_expr))
        except WireError:
            return
        if reply.op_id == op.op_id:
            got.append(reply)
            done.set()

    with _session(args) as s:
        # the reply's subscription goes first: on this session's one link the router takes it in before the
        # operation, so it routes the answer; the operation is put once the router has told this session that
        # an allocator subscribes (a put before that, to an allocator just started, would be dropped unseen)
        s.declare_subscriber(keys.task_reply(name), on_reply)
        pub = s.declare_publisher(keys.task_op(name), congestion_control=zenoh.CongestionControl.BLOCK)
        end = time.monotonic() + args.timeout
        while not pub.matching_status.matching:
            if time.monotonic() >= end:
                raise UserError(
                    f"no allocator of team {args.team!r} subscribed to task operations within {args.timeout:g} s"
                )
            time.sleep(0.01)
        t_put = time.monotonic()
        pub.put(encode(op))
        if not done.wait(max(0.0, end - t_put)):
            raise UserError(f"no answer from an allocator of team {args.team!r} within {args.timeout:g} s")
    reply = got[0]
    if reply.result != ACK:
        raise UserError(f"{reply.result}: {reply.detail}")
    took = time.monotonic() - t_put
    print(
        f"{args.task_command} {args.id}: acknowledged {took:.3f} s after it was put (task set version {reply.version})"
    )
    return 0


def _list(args) -> int:
    from mrta.wire import Keys, WireError, decode
    from mrta.wire.tasks import TaskList

    keys, got, done = Keys(args.team), [], threading.Event()

    def on_list(sample):
        try:
            got.append(decode(sample.payload.to_bytes(), TaskList, str(sample.key_expr)))
            done.set()
        except WireError:
            pass

    with _session(args) as s:
        s.declare_subscriber(keys.tasks, on_list)
        if not done.wait(args.timeout):
            raise UserError(f"no task list from an allocator of team {args.team!r} within {args.timeout:g} s")
    m = got[-1]
    print(f"{'id':<12} {'kind':<12} {'state':<10} {'weight':>6}  {'energy':>8}  holders")
    for i, tid in enumerate(m.tasks):
        energy = "-" if m.energy[i] < 0 else f"{m.energy[i]:.3g}"
        holders = ",".join(m.holders[i]) or "-"
        print(f"{tid:<12} {m.kinds[i]:<12} {m.states[i]:<10} {m.weights[i]:>6.3f}  {energy:>8}  {holders}")
    print(f"(task set version {m.version}, t = {m.t:.2f} s)")
    return 0


def add_command(sub) -> None:
    """`mrta task`."""
    from mrta.flags import MAX_SECONDS, bounded, seconds
    from mrta.wire.process import add_node_args, id_flag

    weight, positive = bounded(float, 0.0, 1e6), bounded(float, 0.0, 1e6, above=True)

    p = sub.add_parser("task", help="add, update, cancel or list the tasks of a running team (an operator)")
    ss = p.add_subparsers(dest="task_command", required=True)
    for what, help_ in (
        ("add", "add a task (allocated from the allocator's next step)"),
        ("update", "change an active task's parameters or weight"),
        ("cancel", "cancel an active task (its robots are re-allocated)"),
        ("list", "print the tasks: id, kind, state, weight, energy, holders"),
    ):
        q = ss.add_parser(what, help=help_)
        if what != "list":
            q.add_argument("id", help="the task's id")
        if what == "add":
            q.add_argument("--kind", type=id_flag, default="go_to_goal", help="the task kind (default go_to_goal)")
        if what in ("add", "update"):
            q.add_argument("--goal", default=None, metavar="X,Y", help="go_to_goal: the goal, m")
            q.add_argument("--pi-star", dest="pi_star", type=weight, default=None, metavar="W", help="its weight")
            q.add_argument("--T", dest="T", type=weight, default=None, help="its weight in the distribution term")
            q.add_argument("--complete-below", type=positive, default=None, metavar="E", help="done below this V, m^2")
            q.add_argument(
                "--hold",
                type=bounded(float, 0.0, MAX_SECONDS),
                default=None,
                metavar="S",
                help="... for this many seconds",
            )
            q.add_argument("--param", action="append", default=[], metavar="K=V", help="any key of the kind")
        q.add_argument(
            "--timeout", type=seconds(), default=TIMEOUT, metavar="S", help="wait this long for the allocator"
        )
        add_node_args(q, name_default="operator", name_help="the operator's name (and --secure identity)")
        q.set_defaults(func=_list if what == "list" else _operate)
