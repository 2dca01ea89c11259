"""`mrta agent`: one robot as its own process: a Body (agents/body.py) in a loop, its state out, commands in.

    mrta agent --id r1 --scenario exp1 [--realtime] [--watchdog S] [--connect tcp/HOST:7447 ...]

Publishes RobotState on mrta/<team>/robot/<id>/state, subscribes to Command on
mrta/<team>/robot/<id>/cmd, holds the liveliness token
mrta/<team>/alive/agent/<id>/<instance> and publishes heartbeats. Prints "agent <id> ready"
once subscribed and publishing.

Freshness and binding (protocol v2, docs/protocol.md sec. 3.3): every state it
publishes carries its own counter `seq` (from a random start), and it applies a
command only if the command *answers* one of its own states sent within the
freshness window, on its own clock, and comes from the allocator instance it
follows. So a queued, delayed or replayed command is never applied, whatever the
network did; such commands are counted as `stale`, commands of another instance
as `unbound`. It follows one instance at a time (one with a liveliness token
alive/allocator/<name>/<instance>): the first whose command it applies; it lets
go of it when that token goes away (it then stops at once) or when the instance
has sent nothing applicable for a watchdog period (the watchdog has stopped the
robot anyway), and then follows the next instance whose command it can apply.
A DELETE of any other token changes nothing; the command seq is never used for
ordering (a forged seq far ahead locks nobody out).

Lock-step (default): the robot moves only when told. It publishes its state
for step k (step 0, its initial state, at start) and re-publishes it (a new
seq each time) every `republish` seconds until a command answering one of its
states of this step arrives; it then applies that command for exactly one dt and
publishes the result as step command.step + 1. A command answering a state from
before its last move is stale, so a re-sent or duplicated command never moves the
robot twice. Freshness window: max(watchdog, LOCKSTEP_WINDOW).

Real time (--realtime): a fixed-rate loop at 1/dt on the robot's own clock:
apply the held command while the state it answers is at most `watchdog`
seconds old (default 3 dt), otherwise zero velocity (the watchdog), integrate,
publish. Commands of an allocator on the event schedule say how long before
its step the state they answer arrived (`ahead`); the loop moves its next tick
by a bounded part of that (agents/phase.py), so its states arrive just before
the allocator's steps. Between ticks, from half a period before the tick on
(PREPARE_BEFORE), the loop passes the held command through the robot's safety
filter (below) and each command accepted after that as it arrives, against the
body's state then, which for the simulated body is the state it will move from;
the tick applies that answer while the command and the state are the same (else
it filters again), so the tick itself only integrates and publishes: a team
phase-aligned to one grid puts its states out together, and a filter in every
tick was a burst that delayed them all.

Both modes: malformed commands, commands on a wrong key or for another robot
are counted and dropped (mrta.wire.DropCounter) and never move the robot.
Robot-side safety (agents/guard.py): every command's input passes the robot's own
barrier filter (the arena boundary and the robots it hears on robot/*/state, the
allocator's radius and gain) before the body gets it, so a command that would
collide or leave the arena is corrected at the robot, whoever sent it; what the
allocator's own filter sent comes through unchanged, bit for bit.

SIGINT/SIGTERM: exit 0 within a control period or so, session closed in every
case; the last stdout line is `stats {json}` (commands applied, stale, unbound,
watchdog trips, corrected by the safety filter, drops by reason).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import random
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import zenoh

from mrta.agents.body import Body, BodyStep
from mrta.agents.phase import PhaseAligner
from mrta.run.live import URL_ENV
from mrta.sim.kinds import model_params
from mrta.wire import (
    BAD_KEY,
    SPOOFED,
    Command,
    DropCounter,
    Keys,
    RobotInfo,
    RobotState,
    WireError,
    encode,
    is_delete,
    new_instance,
    parse_key,
)
from mrta.wire.process import (
    Heartbeater,
    NodeObservers,
    default_router,
    say_ready,
    say_stats,
    setup_logging,
    stop_event,
)
from mrta.wire.session import keep_thread_state, put_options

log = logging.getLogger("mrta.agent")

REPUBLISH = 0.2  # s, lock-step: re-publish the current state this often while waiting for its command
INFO_PERIOD = 1.0  # s between announcements of the body's model (RobotInfo)
LOCKSTEP_WINDOW = 1.0  # s, lock-step: the freshness window's floor (a step may take a solve and a republish)
SENT_KEPT = 1024  # own states remembered for freshness (>= window / period)
SEQ_START = 2**32  # the counter starts at a random value below this at every start
# real time: a command is filtered (Agent.prepare) from this fraction of a period before its tick on, or when it
# arrives if later. Not at once: on the event schedule the team's commands arrive together a few ms after the
# step's grid point, and 16 robots filtering then delayed the rest of the team's commands (~1 ms at p50)
PREPARE_BEFORE = 0.5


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
    ):
        self.robot_id = robot_id
        self.drops = drops or DropCounter()
        self.observers = observers if observers is not None else AgentObservers()
        self.window = window
        self.clock = clock
        self._cond = threading.Condition()
        # real time's wait (wait_newer): a plain lock as a doorbell, held while nothing new has come. Waiting on
        # it is one C call; a Condition's wait is Python (a new lock per wait): ~75 us of CPU per wake-up on this
        # VM against ~45 (a bare sleep's ~30), at the loop's one or two waits a period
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
        """zenoh's receive thread (a direct callback, mrta.agents.agent.main): decode, check, offer. Small and bounded."""
        keep_thread_state(self._pinned)
        rx = self.clock()
        msg = self.drops.decode_sample(sample, Command, topic="cmd")
        if msg is not None:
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
        if info.role != "allocator":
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
        self.watchdog = 3 * dt if watchdog is None else watchdog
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
        # real time, for the fault report (exit stats, mrta/launch/faults.py): monotonic times the robot
        # went to zero velocity and was commanded again, and commands first applied when older than
        # the watchdog plus a period by the allocator's issued_at (one host's clock: the launcher's own check,
        # independent of the protocol's freshness rule, which makes it 0)
        self.stops: list = []
        self.resumes: list = []
        self.stale_applied: list = []
        self._used = None  # (instance, seq) of the command applied last period
        self._ready = None  # real time: ((instance, seq), x, u) of the command filtered ahead of its tick
        self._last_cmd = clock()
        self._t0 = clock()

    def _state_msg(self, t: float, stopped: bool = False) -> RobotState:
        s = self.last
        xdot, u = ((0.0,) * len(s.xdot), (0.0, 0.0)) if stopped else (s.xdot, s.u)
        return RobotState(self.id, self.step, self.seq, t, self.body.kind, s.x, xdot, u)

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

    def _input(self, cmd: Command) -> tuple:
        return cmd.u if self.guard is None else self.guard(cmd.u, self.body.state())

    def prepare(self) -> None:
        """Real time, between ticks: pass the held command through the guard now, against the body's state now,
        so that its tick only applies and publishes (the robots tick together on the event schedule: a guard in
        every tick, ~0.5-1 ms each, delayed every state's transit). Idempotent; the tick filters again unless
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
        if cmd is not None and now - t_answered <= self.watchdog:
            u = self._tick_input(cmd)
            if (cmd.instance, cmd.seq) != self._used:  # its first period
                self._used = (cmd.instance, cmd.seq)
                if time.time() - cmd.issued_at > self.watchdog + self.dt:  # older than it could be fresh
                    _note(self.stale_applied, now)
            if self.stopped:
                log.info("commanded again")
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


def _announcer(session, keys: Keys, robot_id: str, body: Body, lockstep: bool, period: float = INFO_PERIOD):
    """A function that puts the body's RobotInfo (its model: kind and limits) now and then every `period` s,
    so an allocator that starts later learns it too. A body without a model announces nothing."""
    model = getattr(body, "model", None)
    if model is None:
        return lambda: None
    params = model_params(model)
    payload = encode(RobotInfo(robot_id, body.kind, tuple(params), tuple(params.values())))
    pub = session.declare_publisher(keys.info(robot_id), **put_options("info", lockstep))
    due = [0.0]

    def announce() -> None:
        now = time.monotonic()
        if now >= due[0]:
            pub.put(payload)
            due[0] = now + period

    announce()
    return announce


def _until_tick(agent: Agent, inbox: CommandInbox, tick: float, prepare_at: float, stop: threading.Event) -> None:
    """Real time, between ticks: wait for the tick, passing the held command through the guard at `prepare_at`
    (Agent.prepare) and each command accepted after that as it arrives.

    Every wake-up of a thread costs this VM ~70-90 us of CPU, a good part of an agent's period, so the loop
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


def main(
    conf: zenoh.Config,
    robot_id: str,
    body: Body,
    dt: float,
    team: str = "default",
    realtime: bool = False,
    watchdog: float | None = None,
    republish: float = REPUBLISH,
    stop: threading.Event | None = None,
    ready=say_ready,
    drops: DropCounter | None = None,
    observers: AgentObservers | None = None,
    guard=None,
) -> int:
    """Run one robot until SIGINT/SIGTERM (or `stop` is set). Returns the exit status.

    0 after a stop; 1 when the body failed (any exception from it: the body is stopped, the
    failure logged in one line, the session closed, so the team drops the robot and re-assigns).
    `observers` watch it (AgentObservers: per state put, per command received, allocator gone).
    `guard`: the robot's own safety filter (agents/guard.py: RobotGuard), fed with the states it hears.
    """
    stop = stop if stop is not None else stop_event()
    keys = Keys(team)
    drops = drops if drops is not None else DropCounter()
    inbox = CommandInbox(robot_id, drops, observers)
    lockstep = not realtime
    instance = new_instance()
    status = 0
    with zenoh.open(conf) as session:
        pub = session.declare_publisher(keys.state(robot_id), **put_options("state", lockstep))

        def put_state(m: RobotState) -> None:
            pub.put(payload := encode(m))
            if guard is not None:
                guard.put_near(m.x, payload)  # real time: its copy on its cell's key (agents/guard.py)

        agent = Agent(robot_id, body, dt, inbox, put_state, watchdog, republish, realtime=realtime, guard=guard)
        phase = PhaseAligner(dt, agent.watchdog)  # real time: its ticks follow the allocator's step grid
        if guard is not None:
            guard.subscribe(session, keys)

        # in zenoh's receive thread (awake for the sample anyway), not in a Python thread of its own (a plain
        # function's default: one more thread woken per command): the work is small and bounded (a decode, a few
        # checks under the inbox's lock, a wake-up); a flood on the key holds up the receive thread as a full
        # callback queue would
        session.declare_subscriber(keys.cmd(robot_id), zenoh.handlers.Callback(inbox.on_command, indirect=False))
        session.liveliness().declare_subscriber(keys.all_alive("allocator"), inbox.on_allocator_alive, history=True)
        beats = Heartbeater(session, keys, robot_id, "agent", lockstep=lockstep)
        announce = _announcer(session, keys, robot_id, body, lockstep)
        with session.liveliness().declare_token(keys.alive("agent", robot_id, instance)):
            log.info(
                "%s %s (instance %s), dt %.4g s, %s, watchdog %.3g s, freshness window %.3g s%s",
                robot_id,
                body.kind,
                instance,
                dt,
                "real time" if realtime else "lock-step",
                agent.watchdog,
                inbox.window,
                ", safety filter on" if guard is not None else "",
            )
            gc.collect()  # what the set-up left (~17k objects) out of the collector's sight: a full collection
            gc.freeze()  # of it took ~7 ms, a quarter period, at any tick
            try:
                if lockstep:
                    agent.lockstep_start()
                    ready(f"agent {robot_id} ready")
                    while not stop.is_set():
                        agent.lockstep_poll(0.05)
                        beats.beat()
                        announce()
                else:
                    agent.publish(0.0)
                    ready(f"agent {robot_id} ready")
                    nxt = time.monotonic()
                    while not stop.is_set():
                        cmd, t_answered = inbox.newest()  # the command applied: its hint may move the phase
                        if cmd is not None and time.monotonic() - t_answered <= agent.watchdog:
                            phase.hear(cmd.instance, cmd.seq, cmd.answers, cmd.ahead)
                        nxt = phase.next_tick(nxt, agent.seq)
                        _until_tick(agent, inbox, nxt, nxt - PREPARE_BEFORE * dt, stop)
                        if time.monotonic() - nxt > dt:  # overran by more than a period: do not try to catch up
                            nxt = time.monotonic()
                        if stop.is_set():
                            break
                        agent.realtime_tick(time.monotonic())
                        beats.beat()
                        announce()
            except Exception as exc:
                log.error("the body failed: %s: %s: robot stopped", type(exc).__name__, exc)
                status = 1
            finally:
                try:
                    body.stop()
                finally:
                    inbox.wake()
                    if hasattr(body, "close"):
                        body.close()
    stats = agent.stats()
    if realtime:
        stats.update(phase.stats())
    log.info(
        "stopped after %d commands applied at step %d; watchdog trips %d; stale commands %d; unbound "
        "commands %d; unmeasured periods %d; dropped %s",
        agent.applied,
        agent.step,
        agent.watchdog_trips,
        inbox.stale,
        inbox.unbound,
        agent.unmeasured,
        stats["dropped"] or "none",
    )
    say_stats(stats)
    return status


def cmd_agent(args, observers: AgentObservers | None = None) -> int:
    """`mrta agent`; `observers` for benchmarks (mrta.bench.loop)."""
    from mrta.agents.bodies import make_body, parse_options
    from mrta.agents.guard import RobotGuard
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.session import config_from_args, lean_runtime

    lean_runtime()  # one session in this process: one zenoh worker thread per runtime is plenty
    setup_logging(f"agent {args.id}", args.verbose)
    scenario = load_scenario(args.scenario)
    if args.id not in scenario.robot_ids:
        raise UserError(
            f"robot {args.id!r} is not in scenario {scenario.name} (robots: {', '.join(scenario.robot_ids)})"
        )
    if args.watchdog is not None and args.watchdog <= 0:
        raise UserError("--watchdog must be > 0 seconds")
    try:
        conf = config_from_args(default_router(args), name=args.name or args.id)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    body = make_body(args.body, scenario, args.id, parse_options(args.body_option))
    guard = None if args.no_safety_filter else RobotGuard(args.id, scenario, args.realtime)
    view = None
    if os.environ.get(URL_ENV):  # the launcher's live recording (or a viewer named by hand)
        from mrta.agents.live_view import agent_view

        view, callbacks = agent_view(args.id, body.kind)
        seen = AgentObservers(**callbacks)
        observers = seen if observers is None else observers.merged(seen)
    if getattr(body, "realtime_only", False) and not args.realtime:
        if hasattr(body, "close"):
            body.close()
        raise UserError(f"--body {args.body} drives a real robot: it needs --realtime (and so does the allocator)")
    try:
        return main(
            conf,
            args.id,
            body,
            scenario.dt,
            args.team,
            args.realtime,
            args.watchdog,
            REPUBLISH if args.republish is None else args.republish,
            observers=observers,
            guard=guard,
        )
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    finally:
        if view is not None:
            view.close()
