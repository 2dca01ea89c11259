"""Plumbing shared by the distributed node programs (agent, allocator): stop signals, heartbeats, ready line.

Each node is a `main(conf, ...)` function with a `with zenoh.open(conf)` block
(zenoh-examples style). SIGINT and SIGTERM set a `threading.Event` instead of
raising in the middle of a step, so a node finishes the step it is in, closes
its session and exits well within the 2 s the launcher allows: 130 after SIGINT
(Ctrl-C), 0 after SIGTERM (a supervisor's stop: the launcher stops its children
so). A second stop signal forces the stop (`stop_event`'s `on_force`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

import zenoh

from mrta.wire import Heartbeat, Keys, encode
from mrta.wire.session import put_options

HEARTBEAT_PERIOD = 0.5  # s
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"  # where `mrta router` listens by default
# Set by `mrta launch` in its children's environment: a child whose parent is no longer
# this pid (the launcher was killed and the child re-parented) stops by itself: no orphans.
PARENT_ENV = "MRTA_LAUNCHER_PID"


def parent_gone() -> bool:
    pid = os.environ.get(PARENT_ENV, "")
    return pid.isdigit() and os.getppid() != int(pid)


class _StopSignals:
    """The process's stop signals, from their handler to the stop events through a self-pipe.

    The handler runs in the main thread between two bytecodes, possibly while that thread holds a
    lock (inside an Event's set or wait): it only records the signal and writes one byte, and a
    thread of its own sets the events. (Setting an Event in the handler deadlocked on two SIGINTs.)
    """

    def __init__(self) -> None:
        self.received: list[int] = []  # in order of arrival
        self.events: weakref.WeakSet[threading.Event] = weakref.WeakSet()
        self.on_force: Callable[[int], None] = _exit_now
        self._wake_w: int | None = None

    def install(self, signals: tuple[int, ...]) -> None:
        if self._wake_w is None:
            r, self._wake_w = os.pipe()
            os.set_blocking(self._wake_w, False)
            threading.Thread(target=self._deliver, args=(r,), name="stop-signals", daemon=True).start()
        for sig in signals:
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, _frame: object) -> None:
        self.received.append(signum)
        try:
            os.write(self._wake_w, bytes([signum]))  # type: ignore[arg-type]  # set by install(), before any handler
        except BlockingIOError:  # a full pipe: wake-ups are pending already
            pass

    def _deliver(self, r: int) -> None:
        seen = 0
        while True:
            for signum in os.read(r, 64):
                seen += 1
                if seen == 1:
                    for ev in list(self.events):
                        ev.set()
                else:
                    self.on_force(signum)


def _exit_now(signum: int) -> None:
    logging.getLogger("mrta").warning("second %s: exiting now", signal.Signals(signum).name)
    logging.shutdown()
    os._exit(128 + signum)


_SIGNALS = _StopSignals()


def stop_event(
    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP),
    on_force: Callable[[int], None] | None = None,
) -> threading.Event:
    """An Event set by the first SIGINT/SIGTERM/SIGHUP (handlers only from the main thread) or by the launcher's
    death (SIGHUP too: the kernel's, when the launcher dies while a fault holds this process stopped).

    A second signal calls `on_force(signum)` (from a thread, not the handler); by default the process
    exits at once, 128 + signum.
    """
    ev = threading.Event()
    _SIGNALS.events.add(ev)
    if on_force is not None:
        _SIGNALS.on_force = on_force
    if threading.current_thread() is threading.main_thread():
        _SIGNALS.install(signals)
    if os.environ.get(PARENT_ENV, "").isdigit():

        def watch() -> None:
            while not ev.wait(0.2):
                if parent_gone():
                    logging.getLogger("mrta").warning("the launcher is gone: stopping")
                    ev.set()

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()
    return ev


def interrupted_status(status: int) -> int:
    """A command's exit status: 130 for a run that a SIGINT (Ctrl-C) stopped and that did not fail otherwise."""
    if status == 0 and _SIGNALS.received[:1] == [signal.SIGINT]:
        return 128 + signal.SIGINT
    return status


def default_router(args: argparse.Namespace) -> argparse.Namespace:
    """A client given no endpoint and no config file connects to the local `mrta router` (DEFAULT_ROUTER)."""
    mode = args.zenoh_mode or getattr(args, "default_zenoh_mode", "client")
    if mode == "client" and not args.connect and not args.zenoh_config and not getattr(args, "secure", None):
        args.connect = [DEFAULT_ROUTER]
    return args


def id_flag(text: str) -> str:
    """An argparse type: an id (mrta.validate.identifier), as every key's chunk must be."""
    from mrta import validate

    if not validate.ID_RE.fullmatch(text):
        raise argparse.ArgumentTypeError(f"not an id of 1 to {validate.MAX_ID_LEN} ASCII letters, digits, '_' or '-'")
    return text


def add_node_args(
    parser: argparse.ArgumentParser,
    name_default: str | None = None,
    name_help: str = "process name: liveliness token, heartbeat key and --secure identity",
) -> None:
    """A node's common flags: the zenoh ones (mrta.wire.session.add_zenoh_args), --name, --team and the log flags
    (add_log_args).

    `--name` is also the identity `--secure DIR` picks (DIR/<name>.json5); None: the command decides.
    """
    from mrta.wire.session import add_zenoh_args

    add_zenoh_args(parser)
    parser.add_argument("--name", type=id_flag, default=name_default, help=name_help)
    parser.add_argument(
        "--team", type=id_flag, default="default", help="team id: keys live under mrta/<team>/ (default: default)"
    )
    add_log_args(parser)


LOG_LEVELS = ("debug", "info", "warning", "error")


def add_log_args(parser: argparse.ArgumentParser) -> None:
    """`--log-level L`, `--quiet` and `--verbose`, one meaning in every command that runs something: the lowest
    level of log line printed on stderr (default info); --quiet: warnings and errors only, and no progress
    bar; --verbose: debug lines too."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--log-level", choices=LOG_LEVELS, default=None, help="lowest level of log line (default: info)")
    g.add_argument("--quiet", "-q", action="store_true", help="warnings and errors only, no progress bar")
    g.add_argument("--verbose", "-v", action="store_true", help="debug lines too (--log-level debug)")


def log_level(args: argparse.Namespace) -> str:
    """The level the log flags of `add_log_args` ask for (a name of LOG_LEVELS)."""
    if getattr(args, "quiet", False):
        return "warning"
    if getattr(args, "verbose", False):
        return "debug"
    return getattr(args, "log_level", None) or "info"


RT_PRIORITY_RANGE = (1, 99)  # SCHED_FIFO's priorities on Linux


def _rt_priority(text: str) -> int:
    lo, hi = RT_PRIORITY_RANGE
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"must be an integer {lo}-{hi}, got {text!r}")
    return value


def add_rt_priority_arg(parser: argparse.ArgumentParser, who: str) -> None:
    """`--rt-priority N`: this process at SCHED_FIFO priority N (apply_rt_priority); checked as it is parsed."""
    lo, hi = RT_PRIORITY_RANGE
    parser.add_argument(
        "--rt-priority",
        type=_rt_priority,
        default=None,
        metavar="N",
        help=f"run {who} at real-time priority N ({lo}-{hi}, SCHED_FIFO; needs root or "
        "CAP_SYS_NICE, else a warning and normal priority): a robot process waking on the "
        "same host then does not preempt it",
    )


def apply_rt_priority(priority: int | None, log: logging.Logger) -> bool:
    """This process at SCHED_FIFO `priority` (None: left as it is); True if it now is.

    Called before the zenoh session opens, so zenoh's threads, started later, inherit it (threads do, by
    default; SCHED_RESET_ON_FORK would stop that for threads too, so a child process would inherit it as
    well: the allocator and the router start none). A shared host's kernel keeps 5% of each second for
    normal processes (sched_rt_runtime_us), so a real-time process that spins cannot lock the host up.
    Without the privilege the run goes on at normal priority, with a warning.
    """
    if priority is None:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        log.warning("--rt-priority %d not applied (%s): running at normal priority", priority, exc.strerror or exc)
        return False
    log.info("running at real-time priority %d (SCHED_FIFO)", priority)
    return True


def say_ready(text: str) -> None:
    """The one stdout line launchers and tests wait for, e.g. "agent r1 ready"."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def say_stats(stats: dict[str, Any]) -> None:
    """A process's exit figures as one stdout line `stats {json}` (the launcher keeps it: mrta/launch/supervisor.py)."""
    sys.stdout.write("stats " + json.dumps(stats, separators=(",", ":")) + "\n")
    sys.stdout.flush()


class ReasonThrottle(logging.Filter):
    """At most one line per reason every `period` s; the next line of that reason says how many were held back.
    A reason is a logger, its message's format and the format's text arguments (who: a robot's id), not its
    numbers (when, how many): "step %d: %s: no Psi from the learner", repeated every step for r1, is said for
    r1 every few seconds with a count, and r2's line is its own."""

    def __init__(self, period: float = 5.0, clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        from mrta.wire.bounds import ReasonGate

        self.period = period
        self._gate = ReasonGate(period, clock)

    def filter(self, record: logging.LogRecord) -> bool:
        args = record.args if isinstance(record.args, tuple) else ()
        held = self._gate.admit((record.name, str(record.msg), *(a for a in args if isinstance(a, str))))
        if held is None:
            return False
        if held:
            record.msg = f"{record.msg} ({held} more like this in the last {self.period:.0f} s)"
        return True


def setup_logging(name: str, level: str | bool = "info") -> logging.Logger:
    """stderr logging, `<name>: message`, once per process, throttled per reason (ReasonThrottle), through the
    process's console (mrta.run.console: above a progress bar, never glued to it). level: a name of LOG_LEVELS
    (True: debug, False: info)."""
    from mrta.run.console import ConsoleHandler

    root = logging.getLogger()
    if not root.handlers:
        h = ConsoleHandler()
        h.setFormatter(logging.Formatter(f"{name}: %(levelname)s %(message)s"))
        h.addFilter(ReasonThrottle())
        root.addHandler(h)
    name_of = {True: "debug", False: "info"}
    root.setLevel(getattr(logging, (name_of[level] if isinstance(level, bool) else level).upper()))
    return logging.getLogger(name)


class NodeObservers:
    """Lists of callbacks a node calls at given moments (subclasses: dataclasses, one list field per moment).

    `call` never raises into the node: an observer (a benchmark, a test) must never stop the team.
    """

    def merged(self, other: NodeObservers) -> NodeObservers:
        """Both sets of callbacks (self's first), as one of self's type."""
        import dataclasses

        fields = dataclasses.fields(self)  # type: ignore[arg-type]  # every subclass is a dataclass
        return type(self)(**{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields})

    def call(self, which: str, *args: Any) -> None:
        for fn in getattr(self, which):
            try:
                fn(*args)
            except Exception as exc:
                logging.getLogger("mrta.observers").warning("observer %r failed: %s", fn, exc)


class Heartbeater:
    """Publishes a Heartbeat on mrta/<team>/heartbeat/<name> whenever `beat()` finds one due."""

    def __init__(
        self,
        session: zenoh.Session,
        keys: Keys,
        name: str,
        role: str,
        period: float = HEARTBEAT_PERIOD,
        lockstep: bool = True,
    ):
        self.name, self.role, self.period = name, role, period
        self.pub = session.declare_publisher(keys.heartbeat(name), **put_options("heartbeat", lockstep))
        self.seq = 0
        self.next = 0.0

    def beat(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        if now >= self.next:
            self.pub.put(encode(Heartbeat(self.name, self.role, self.seq, time.time())))
            self.seq += 1
            self.next = now + self.period
