"""The robot's loop, transport-agnostic: lock-step (it moves when told) and real time (a tick every dt)."""

from __future__ import annotations

import logging
import random
import threading
import time
from typing import Any, cast

from mrta.agents.body import Body, BodyStep
from mrta.agents.node.inbox import CommandInbox
from mrta.agents.phase import PhaseAligner
from mrta.wire import Command, RobotState
from mrta.wire.timing import Timing

log = logging.getLogger("mrta.agent")

REPUBLISH = 0.2  # s, lock-step: re-publish the current state this often while waiting for its command
LOCKSTEP_WINDOW = 1.0  # s, lock-step: the freshness window's floor (a step may take a solve and a republish)
SEQ_START = 2**32  # the counter starts at a random value below this at every start

STATS_TIMES = 1000  # at most this many times kept per list in the exit stats


def _note(times: list, t: float) -> None:
    if len(times) < STATS_TIMES:
        times.append(t)


class Agent:
    """The robot's loop, transport-agnostic: `publish(RobotState)` (the callable given) is the only way out.

    `guard(u, x) -> u` (agents/guard.py: RobotGuard, the robot's own safety filter) sees
    every command's input before the body does, and `guard.drain()` empties its ring of the other
    robots' states in every period without one (the ring stays short: each queued sample pins a
    zenoh receive buffer, ~50 KB); None applies commands as they come.
    """

    def __init__(
        self,
        robot_id: str,
        body: Body,
        dt: float,
        inbox: CommandInbox,
        publish,
        watchdog: float | None = None,
        republish: float = REPUBLISH,
        realtime: bool = False,
        guard=None,
        seq0: int | None = None,
        clock=time.monotonic,
    ):
        self.id, self.body, self.dt, self.inbox, self._put = robot_id, body, dt, inbox, publish
        self.observers = inbox.observers
        self.timing = Timing.of(dt)
        self.watchdog = self.timing.watchdog if watchdog is None else watchdog
        self.republish = republish
        self.guard = guard
        self.clock = clock
        inbox.window = self.watchdog if realtime else max(self.watchdog, LOCKSTEP_WINDOW)
        n = len(body.state())
        self.last = BodyStep(body.state(), (0.0,) * n, (0.0, 0.0))
        self.step = -1 if realtime else 0  # step of self.last (-1 in real time)
        self.seq = random.randrange(SEQ_START) if seq0 is None else seq0  # the next state's counter
        self.applied = 0
        self.watchdog_trips = 0
        self.unmeasured = 0  # real-time periods the body had no fresh measurement (a silent sensor)
        self.stopped = True  # no command yet: at rest
        self._begun = False  # a command has come (the body was told: Body.begin)
        self.left = False  # real time: a fresh command told it to leave the team (Command.leave)
        # real time, for the fault report (exit stats, mrta/launch/faults.py): monotonic times the robot
        # went to zero velocity and was commanded again, and commands first applied when older than
        # the watchdog plus a period by the allocator's issued_at (one host's clock: the launcher's own check,
        # independent of the protocol's freshness rule, which makes it 0)
        self.stops: list = []
        self.resumes: list = []
        self.stale_applied: list = []
        self._used: tuple[str, int] | None = None  # (instance, seq) of the command applied last period
        # real time: ((instance, seq), x, u) of the command filtered ahead of its tick
        self._ready: tuple[tuple[str, int], tuple[float, ...], Any] | None = None
        self._last_cmd = clock()
        self._t0 = clock()

    def _state_msg(self, t: float, stopped: bool = False) -> RobotState:
        s = self.last
        xdot, u = ((0.0,) * len(s.xdot), (0.0, 0.0)) if stopped else (s.xdot, s.u)
        reading = getattr(self.body, "charge", None)  # an optional battery reading (agents/body.py)
        charge = reading() if reading is not None else None
        vec = tuple[float, ...]
        return RobotState(
            self.id, self.step, self.seq, t, self.body.kind, cast(vec, s.x), cast(vec, xdot), cast(vec, u), charge
        )

    def publish(self, t: float, stopped: bool = False, now: float | None = None) -> RobotState:
        """Put the current state (at time t; `stopped`: saying u = 0, xdot = 0) with the next seq, remembering
        when (commands answer it), telling the observers first."""
        msg = self._state_msg(t, stopped)
        now = self.clock() if now is None else now
        self.inbox.sent(self.seq, now)
        self.seq += 1
        if self.observers.state:
            self.observers.call("state", msg, now)
        self._put(msg)
        return msg

    def _begin(self) -> None:
        """The first command: the team's run has started for this robot (its body's optional `begin`)."""
        if self._begun:
            return
        self._begun = True
        begin = getattr(self.body, "begin", None)
        if begin is not None:
            begin()

    def _input(self, cmd: Command) -> tuple:
        return cmd.u if self.guard is None else self.guard(cmd.u, self.body.state())

    def prepare(self) -> None:
        """Real time, between ticks: pass the held command through the guard now, against the body's state now,
        so that its tick only applies and publishes (the robots tick together on the event schedule: a guard in
        every tick delayed every state's transit: docs/performance.md sec. 2). Idempotent; the tick filters again unless
        the command and the body's state are still the ones filtered here."""
        cmd, _ = self.inbox.newest()
        if cmd is None or self.guard is None:
            return
        key, x = (cmd.instance, cmd.seq), self.body.state()
        if self._ready is None or self._ready[:2] != (key, tuple(x)):
            self._ready = (key, tuple(x), self.guard(cmd.u, x))

    def to_prepare(self, tick: float) -> bool:
        """Real time: whether prepare() has a command to filter for the tick at monotonic time `tick`: one held
        whose state is still fresh then (a staler one is not applied: the tick goes to zero velocity)."""
        if self.guard is None:
            return False
        cmd, t_answered = self.inbox.newest()
        return cmd is not None and tick - t_answered <= self.watchdog

    def _tick_input(self, cmd: Command) -> tuple:
        ready = self._ready
        if ready is not None and ready[0] == (cmd.instance, cmd.seq) and ready[1] == tuple(self.body.state()):
            return ready[2]  # filtered on arrival, from the state the body is still in: the guard's answer now
        return self._input(cmd)

    # --- lock-step --------------------------------------------------------------------
    def lockstep_start(self) -> None:
        self.publish(self.step * self.dt)
        self._next_pub = self.clock() + self.republish

    def lockstep_poll(self, timeout: float) -> bool:
        """Wait up to `timeout` for a command; apply it or re-publish when due. True if it moved."""
        wake = self._next_pub if self.stopped else min(self._next_pub, self._last_cmd + self.watchdog)
        cmd = self.inbox.take(min(timeout, max(0.0, wake - self.clock())))
        now = self.clock()
        if cmd is None and self.guard is not None:
            self.guard.drain()
        if cmd is not None:
            self._begin()
            self.last = self.body.apply(self._input(cmd), self.dt)
            self.step = cmd.step + 1
            self.inbox.floor(self.seq)  # commands answering the states before this move are stale now
            self.applied += 1
            self.stopped = False
            self._last_cmd = now
            self.publish(self.step * self.dt)
            self._next_pub = now + self.republish
            return True
        # Between steps a lock-step robot is at rest; once the watchdog time has passed without a
        # command, its state is re-published at once saying so (u = 0, xdot = 0), then periodically.
        tripped = not self.stopped and now - self._last_cmd >= self.watchdog
        if tripped:
            self.stopped = True
            self.watchdog_trips += 1
            self.observers.call("event", f"watchdog: no command for {self.watchdog:.3f} s: stopped")
            self.body.stop()
        if tripped or now >= self._next_pub:
            self.publish(self.step * self.dt, stopped=self.stopped)
            self._next_pub = now + self.republish
        return False

    # --- real time --------------------------------------------------------------------
    def realtime_tick(self, now: float) -> None:
        """One period: the held command while the state it answers is fresh (else zero: the watchdog), publish."""
        cmd, t_answered = self.inbox.newest()
        if cmd is not None and now - t_answered <= self.watchdog and cmd.leave:
            self.body.stop()  # out of the team (a remove_robot event): stopped, no more states; the loop ends
            self.left = True
            return
        if cmd is not None and now - t_answered <= self.watchdog:
            u = self._tick_input(cmd)
            self._begin()
            if (cmd.instance, cmd.seq) != self._used:  # its first period
                self._used = (cmd.instance, cmd.seq)
                if time.time() - cmd.issued_at > self.watchdog + self.dt:  # older than it could be fresh
                    _note(self.stale_applied, now)
            if self.stopped:
                log.debug("commanded again")
                self.observers.call("event", "commanded again")
                _note(self.resumes, now)
            self.stopped = False
        else:
            u = (0.0, 0.0)
            if self.guard is not None:
                self.guard.drain()
            if not self.stopped:
                self.watchdog_trips += 1
                log.warning("watchdog: no fresh command for %.3f s: zero velocity", self.watchdog)
                self.observers.call("event", f"watchdog: no fresh command for {self.watchdog:.3f} s: zero velocity")
                self.body.stop()
                _note(self.stops, now)
            self.stopped = True
        step = self.body.apply(u, self.dt)
        if step.measured != self.last.measured:
            self.observers.call("event", "sensor back" if step.measured else "sensor lost: robot stopped")
        if not step.measured:  # the body lost its sensor and stopped the robot: no state to report
            self.unmeasured += 1
            self.last = BodyStep(self.last.x, self.last.xdot, self.last.u, measured=False)
            return
        self.last = step
        self.applied += 0 if self.stopped else 1
        self.publish(now - self._t0, now=now)

    def stats(self) -> dict:
        """The exit stats (one `stats {json}` line on stdout): counts, and monotonic times (real time).

        stale: valid commands not applied because they answer no fresh own state; unbound: fresh ones
        from an allocator instance it does not follow; allocator_losses: times the token of the
        instance it followed went away; with the safety filter, corrected/stopped/state_dropped."""
        ib = self.inbox
        out = {
            "robot": self.id,
            "started_at": self._t0,
            "ended_at": self.clock(),
            "applied": self.applied,
            "watchdog_trips": self.watchdog_trips,
            "stale": ib.stale,
            "unbound": ib.unbound,
            "allocator_losses": ib.resets,
            "unmeasured": self.unmeasured,
            "stale_applied": len(self.stale_applied),
            "stale_applied_at": self.stale_applied,
            "stops_at": self.stops,
            "resumes_at": self.resumes,
            "seq": self.seq,
            "dropped": {f"{t}/{r}": n for (t, r), n in sorted(ib.drops.snapshot().items())},
        }
        if self.guard is not None:
            out.update(self.guard.stats())
        return out


def _until_tick(agent: Agent, inbox: CommandInbox, tick: float, prepare_at: float, stop: threading.Event) -> None:
    """Real time, between ticks: wait for the tick, passing the held command through the guard at `prepare_at`
    (Agent.prepare) and each command accepted after that as it arrives.

    Every wake-up of a thread costs a good part of an agent's CPU per period (docs/performance.md sec. 2), so the loop
    wakes only when there is work: at `prepare_at` only if a command is held that is still fresh at the tick
    (else the tick applies zero and nothing is worth filtering: an idle robot wakes once a period, at its tick);
    on a command that arrives before `prepare_at` only to sleep on until then (the first after a pause)."""
    if agent.guard is None:  # nothing is filtered ahead: a command waits for the tick, asleep
        time.sleep(max(0.0, tick - time.monotonic()))
        return
    version = inbox.version
    while not stop.is_set():
        now = time.monotonic()
        if now >= tick:
            return
        if now < prepare_at:
            if agent.to_prepare(tick):
                time.sleep(prepare_at - now)  # < a period: a stop is seen within one
                continue
        else:
            version = inbox.version  # read before filtering: a command accepted meanwhile is filtered next
            agent.prepare()
        version = inbox.wait_newer(version, tick - time.monotonic())


def run_lockstep(agent: Agent, stop: threading.Event, ready, each_period, leave_step: int | None = None) -> None:
    """Lock-step until `stop`: step 0's state out, `ready()`, then move when told; `each_period()` after each poll.
    `leave_step`: a remove_robot event's step (docs/missions.md): the robot stops there and the loop returns."""
    agent.lockstep_start()
    ready()
    while not stop.is_set():
        agent.lockstep_poll(0.05)
        each_period()
        if leave_step is not None and agent.step >= leave_step:
            log.info("step %d: removed from the team (the scenario's remove_robot): leaving", agent.step)
            return


def run_realtime(agent: Agent, phase: PhaseAligner, stop: threading.Event, ready, each_period) -> None:
    """Real time until `stop`, or until a fresh command says leave: a tick every dt, moved by the allocator's phase
    hints (agents/phase.py)."""
    inbox, dt = agent.inbox, agent.dt
    agent.publish(0.0)
    ready()
    nxt = time.monotonic()
    while not stop.is_set():
        cmd, t_answered = inbox.newest()  # the command applied: its hint may move the phase
        if cmd is not None and time.monotonic() - t_answered <= agent.watchdog:
            phase.hear(cmd.instance, cmd.seq, cmd.answers, cmd.ahead)
        nxt = phase.next_tick(nxt, agent.seq)
        _until_tick(agent, inbox, nxt, nxt - agent.timing.prepare_before, stop)
        if time.monotonic() - nxt > dt:  # overran by more than a period: do not try to catch up
            nxt = time.monotonic()
        if stop.is_set():
            break
        agent.realtime_tick(time.monotonic())
        if agent.left:
            log.info("removed from the team (the allocator's leave: a remove_robot event): stopped, leaving")
            return
        each_period()
