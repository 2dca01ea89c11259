"""The commands one robot may apply: freshness and binding (docs/protocol.md sec. 3.3), fed by zenoh callbacks."""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

from mrta.wire import BAD_KEY, OVER_BUDGET, SPOOFED, Command, DropCounter, WireError, is_delete, parse_key
from mrta.wire.process import NodeObservers
from mrta.wire.session import keep_thread_state

log = logging.getLogger("mrta.agent")

SENT_KEPT = 1024  # own states remembered for freshness (>= window / period)


@dataclass
class AgentObservers(NodeObservers):
    """Callbacks the agent calls, never raising into it (benchmarks, tests):

    - `state(RobotState, t)`: per state published, t the monotonic time just before the put;
    - `command(Command, arrival)`: per valid command for this robot, stale or not, arrival the
      monotonic time its sample reached the callback (before decoding);
    - `allocator_gone()`: the token of the allocator instance it follows went away (its run is over);
    - `event(text)`: something a person watching should know: watchdog trips, commanded again,
      the body's sensor lost or back.
    """

    state: list = field(default_factory=list)
    command: list = field(default_factory=list)
    allocator_gone: list = field(default_factory=list)
    event: list = field(default_factory=list)


class CommandInbox:
    """The command to apply for one robot, fed by zenoh callbacks (thread-safe).

    The agent tells it every state it publishes (`sent`) and, in lock-step, the
    first seq after a move (`floor`). `on_command` decodes and checks key and
    robot id; `offer` keeps a command only if it answers one of those states sent
    within `window` seconds and not before the floor, answers a newer state than
    the command held, and comes from the bound allocator instance (binding it if
    none is bound).
    """

    def __init__(
        self,
        robot_id: str,
        drops: DropCounter | None = None,
        observers: AgentObservers | None = None,
        window: float = 0.1,
        clock=time.monotonic,
        budget=None,
    ):
        self.robot_id = robot_id
        self.drops = drops or DropCounter()
        self.observers = observers if observers is not None else AgentObservers()
        self.window = window
        self.clock = clock
        # the allocator's commands held to the protocol's rate (a mrta.wire.bounds.Budget; None: none): the
        # excess of a flooding (compromised) allocator identity is dropped before it is decoded, counted
        self.budget = budget
        self._cond = threading.Condition()
        # real time's wait (wait_newer): a plain lock as a doorbell, held while nothing new has come. Waiting on
        # it is one C call; a Condition's wait is Python (a new lock per wait), dearer per wake-up, at the loop's
        # one or two waits a period (docs/performance.md sec. 2)
        self._bell = threading.Lock()
        self._bell.acquire()
        self._sent: OrderedDict[int, float] = OrderedDict()  # own seq -> monotonic time it was put
        self._floor = 0
        self._newest: Command | None = None
        self._fresh = False  # _newest not yet taken
        self.version = 0  # commands accepted so far (real time: the loop waits for the next one)
        self.alive: dict[str, str] = {}  # allocator instance -> name, from liveliness
        self.bound: str | None = None
        self._bound_used = 0.0  # monotonic time the bound instance last sent an applicable command
        self.resets = 0  # times the bound instance's token went away
        self.received = 0  # commands accepted
        self.stale = 0  # valid commands that answer no fresh own state (or an older one than held)
        self.unbound = 0  # valid, fresh commands from an instance this robot does not follow
        self._pinned: set = set()  # the threads on_command keeps a Python thread state on (keep_thread_state)

    # --- own states -----------------------------------------------------------------------
    def sent(self, seq: int, t: float) -> None:
        with self._cond:
            self._sent[seq] = t
            while len(self._sent) > SENT_KEPT:
                self._sent.popitem(last=False)

    def floor(self, seq: int) -> None:
        """Lock-step, after a move: only states from `seq` on are the robot's current step."""
        with self._cond:
            self._floor = seq
            if self._newest is not None and self._newest.answers < seq:
                self._newest, self._fresh = None, False

    def sent_at(self, seq: int) -> float | None:
        with self._cond:
            return self._sent.get(seq)

    # --- commands --------------------------------------------------------------------------
    def on_command(self, sample) -> None:
        """zenoh's receive thread (a direct callback, mrta.agents.node.process.main): decode, check, offer. Small and bounded."""
        keep_thread_state(self._pinned)
        rx = self.clock()
        if self.budget is not None and not self.budget.allow("cmd", rx):
            self.drops.drop("cmd", OVER_BUDGET, self.robot_id)
            return
        msg = self.drops.decode_sample(sample, Command, topic="cmd")
        if isinstance(msg, Command):  # or None: dropped and counted
            self.offer(msg, rx)

    def offer(self, msg: Command, now: float | None = None) -> bool:
        """Keep `msg` (received at monotonic time `now`, default now) if it is for us, fresh and bound."""
        if msg.robot != self.robot_id:  # the subscription is on our key, so only via a wrong wildcard
            self.drops.drop("cmd", SPOOFED, "a command for another robot")
            return False
        now = self.clock() if now is None else now
        if self.observers.command:
            self.observers.call("command", msg, now)
        with self._cond:
            t_sent = self._sent.get(msg.answers)
            held = self._newest
            if (
                t_sent is None
                or now - t_sent > self.window
                or msg.answers < self._floor
                or (held is not None and held.instance == msg.instance and msg.answers <= held.answers)
            ):
                self.stale += 1  # queued, delayed, replayed, or not newer than the one held
                return False
            if msg.instance not in self.alive:
                self.unbound += 1  # no token: not an allocator
                return False
            if self.bound != msg.instance:
                if self.bound is not None and now - self._bound_used <= self.window:
                    self.unbound += 1  # we follow another instance, which is commanding
                    return False
                log.info("following allocator %s (instance %s)", self.alive[msg.instance], msg.instance)
                self.bound = msg.instance
            self._bound_used = now
            self._newest, self._fresh = msg, True
            self.received += 1
            self.version += 1
            self._cond.notify_all()
        self._ring()
        return True

    # --- allocator liveliness ------------------------------------------------------------------
    def on_allocator_alive(self, sample) -> None:
        try:
            info = parse_key(sample.key_expr)
        except WireError:
            self.drops.drop("alive", BAD_KEY, "not an allocator token key")
            return
        if info.role != "allocator" or info.instance is None or info.id is None:
            self.drops.drop("alive", BAD_KEY, "not an allocator token key")
            return
        if not is_delete(sample):
            with self._cond:
                self.alive[info.instance] = info.id
            return
        with self._cond:
            self.alive.pop(info.instance, None)
            mine = info.instance == self.bound
        if mine:
            self.allocator_gone()

    def allocator_gone(self) -> None:
        """The bound instance's token went away: let go of it and of its command (zero velocity now)."""
        with self._cond:
            self.bound = None
            self._newest, self._fresh = None, False
            self.resets += 1
            self._cond.notify_all()
        self._ring()
        log.info("the allocator's liveliness token went away: forgetting its command seq and binding")
        self.observers.call("allocator_gone")

    def take(self, timeout: float) -> Command | None:
        """Lock-step: the newest applicable command not yet taken, waiting up to timeout seconds."""
        with self._cond:
            if not self._fresh:
                self._cond.wait(timeout)
            if not self._fresh:
                return None
            self._fresh = False
            return self._newest

    def wait_newer(self, version: int, timeout: float) -> int:
        """Real time: wait up to `timeout` s for a command accepted after `version` was read; the version now
        (the same one, too, when woken by a change already seen before the call: the caller waits again)."""
        if self.version == version:
            self._bell.acquire(True, max(timeout, 0.0))  # taken: the bell is held again, the next wait waits
        return self.version

    def _ring(self) -> None:
        """Wake wait_newer (from any thread; a Lock, unlike an RLock, may be released by another thread)."""
        try:
            self._bell.release()
        except RuntimeError:
            pass  # rung already, and not yet heard

    def newest(self) -> tuple[Command | None, float]:
        """Real time: (the command held, monotonic time the state it answers was sent)."""
        with self._cond:
            cmd = self._newest
            return cmd, (self._sent.get(cmd.answers, -math.inf) if cmd is not None else -math.inf)

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()
        self._ring()
