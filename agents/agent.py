"""`mrta agent`: one robot as its own process: a Body (agents/body.py) in a loop, its state out, commands in.

    mrta agent --id r1 --scenario exp1 [--realtime] [--watchdog S] [--connect tcp/HOST:7447 ...]

Publishes RobotState on mrta/<team>/robot/<id>/state, subscribes to Command on
mrta/<team>/robot/<id>/cmd, holds the liveliness token
mrta/<team>/alive/agent/<id> and publishes heartbeats. Prints "agent <id> ready"
once subscribed and publishing.

Lock-step (default): the robot moves only when told. It publishes its state
for step k (step 0, its initial state, at start) and re-publishes it every
`republish` seconds until a Command for a step >= k arrives; it then applies
that command for exactly one dt and publishes the result as step
command.step + 1. A command for an older step, or one whose seq is not above
the last accepted, is stale and dropped, so a re-sent or duplicated command
never moves the robot twice.

Real time (--realtime): a fixed-rate loop at 1/dt on the robot's own clock:
apply the newest command if it arrived within `watchdog` seconds (default
3 dt), otherwise zero velocity (the watchdog), integrate, publish (step = the
robot's own counter).

Both modes: malformed commands, commands on a wrong key or for another robot
are counted and dropped (mrta.wire.DropCounter) and never move the robot; when
the allocator's liveliness token goes away the robot forgets the last seq (a
restarted allocator counts from 0 again). SIGINT/SIGTERM: exit 0 within a
control period or so, session closed in every case.
"""
from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import zenoh

from agents.body import Body, BodyStep
from mrta.wire.process import (Heartbeater, NodeObservers, default_router, say_ready, say_stats, setup_logging,
                               stop_event)
from mrta.wire import SPOOFED, Command, DropCounter, Keys, RobotState, encode
from mrta.run.live import URL_ENV
from mrta.wire.session import put_options

log = logging.getLogger("mrta.agent")

REPUBLISH = 0.2  # s, lock-step: re-publish the current state this often while waiting for its command


@dataclass
class AgentObservers(NodeObservers):
    """Callbacks the agent calls, never raising into it (benchmarks, tests):

    - `state(RobotState, t)`: per state published, t the monotonic time just before the put;
    - `command(Command, arrival)`: per valid command for this robot, stale or not, arrival the
      monotonic time its sample reached the callback (before decoding);
    - `allocator_gone()`: the allocator's liveliness token went away (its run is over);
    - `event(text)`: something a person watching should know: watchdog trips, commanded again,
      the body's sensor lost or back.
    """

    state: list = field(default_factory=list)
    command: list = field(default_factory=list)
    allocator_gone: list = field(default_factory=list)
    event: list = field(default_factory=list)


class CommandInbox:
    """The newest valid command for one robot, fed by zenoh callbacks (thread-safe).

    `on_command` decodes, checks key and robot id, and keeps a command only if
    its seq is above every seq seen since the last reset; `allocator_gone`
    resets that (liveliness DELETE of an allocator).
    """

    def __init__(self, robot_id: str, drops: DropCounter | None = None, observers: AgentObservers | None = None):
        self.robot_id = robot_id
        self.drops = drops or DropCounter()
        self.observers = observers if observers is not None else AgentObservers()
        self._cond = threading.Condition()
        self._newest: Command | None = None
        self._rx = 0.0  # monotonic receipt time of _newest
        self._fresh = False  # _newest not yet taken
        self._last_seq = -1
        self.resets = 0  # incremented by allocator_gone
        self.received = 0
        self.stale = 0  # valid commands ignored: seq not new, or (lock-step) for an older step

    def on_command(self, sample) -> None:
        rx = time.monotonic()
        msg = self.drops.decode_sample(sample, Command, topic="cmd")
        if msg is not None:
            self.offer(msg, rx)

    def offer(self, msg: Command, rx: float | None = None) -> bool:
        """Keep `msg` (received at monotonic time `rx`, default now) if it is for us and its seq is new."""
        if msg.robot != self.robot_id:  # the subscription is on our key, so only via a wrong wildcard
            self.drops.drop("cmd", SPOOFED, f"a command for {msg.robot}")
            return False
        rx = time.monotonic() if rx is None else rx
        if self.observers.command:
            self.observers.call("command", msg, rx)
        with self._cond:
            if msg.seq <= self._last_seq:  # valid but old: not a drop of a malformed message
                self.stale += 1
                log.debug("stale command: seq %d <= %d", msg.seq, self._last_seq)
                return False
            self._last_seq = msg.seq
            self._newest, self._rx, self._fresh = msg, rx, True
            self.received += 1
            self._cond.notify_all()
        return True

    def count_stale(self) -> None:
        with self._cond:
            self.stale += 1

    def on_allocator_alive(self, sample) -> None:
        if str(sample.kind).endswith("DELETE"):
            self.allocator_gone()

    def allocator_gone(self) -> None:
        with self._cond:
            self._last_seq = -1
            self._newest, self._fresh = None, False
            self.resets += 1
            self._cond.notify_all()
        log.info("the allocator's liveliness token went away: forgetting its command seq")
        self.observers.call("allocator_gone")

    def take(self, timeout: float) -> Command | None:
        """Lock-step: the newest command not yet taken, waiting up to timeout seconds."""
        with self._cond:
            if not self._fresh:
                self._cond.wait(timeout)
            if not self._fresh:
                return None
            self._fresh = False
            return self._newest

    def newest(self) -> tuple[Command | None, float]:
        """Real time: (newest command, monotonic receipt time)."""
        with self._cond:
            return self._newest, self._rx

    def wake(self) -> None:
        with self._cond:
            self._cond.notify_all()


STATS_TIMES = 1000  # at most this many times kept per list in the exit stats


def _note(times: list, t: float) -> None:
    if len(times) < STATS_TIMES:
        times.append(t)


class Agent:
    """The robot's loop, transport-agnostic: `publish(RobotState)` is the only way out."""

    def __init__(self, robot_id: str, body: Body, dt: float, inbox: CommandInbox, publish,
                 watchdog: float | None = None, republish: float = REPUBLISH):
        self.id, self.body, self.dt, self.inbox, self._put = robot_id, body, dt, inbox, publish
        self.observers = inbox.observers
        self.watchdog = 3 * dt if watchdog is None else watchdog
        self.republish = republish
        n = len(body.state())
        self.last = BodyStep(body.state(), np.zeros(n), np.zeros(2))
        self.step = 0  # step of self.last
        self.floor = 0  # lock-step: the oldest command step still accepted
        self.applied = 0
        self.watchdog_trips = 0
        self.unmeasured = 0  # real-time periods the body had no fresh measurement (a silent sensor)
        self.stopped = True  # no command yet: at rest
        # real time, for the fault report (exit stats, mrta/launch/faults.py): monotonic times the robot
        # went to zero velocity and was commanded again, and commands first applied when older than
        # the watchdog plus a period by the allocator's issued_at (one host's clock: the launcher's own check,
        # independent of the protocol's freshness rule)
        self.stops: list = []
        self.resumes: list = []
        self.stale_applied: list = []
        self._used_seq = None
        self._resets = inbox.resets
        self._last_cmd = time.monotonic()
        self._t0 = time.monotonic()

    def stats(self) -> dict:
        """The exit stats (one `stats {json}` line on stdout): counts, and monotonic times (real time)."""
        return {"robot": self.id, "started_at": self._t0, "ended_at": time.monotonic(),
                "applied": self.applied, "watchdog_trips": self.watchdog_trips,
                "stale": self.inbox.stale, "unmeasured": self.unmeasured, "stale_applied": len(self.stale_applied),
                "stale_applied_at": self.stale_applied, "stops_at": self.stops, "resumes_at": self.resumes,
                "dropped": {f"{t}/{r}": n for (t, r), n in sorted(self.inbox.drops.snapshot().items())}}

    def _state_msg(self, t: float, stopped: bool = False) -> RobotState:
        s = self.last
        xdot, u = (np.zeros_like(s.xdot), np.zeros(2)) if stopped else (s.xdot, s.u)
        return RobotState(self.id, self.step, t, self.body.kind, s.x, xdot, u)

    def publish(self, t: float, stopped: bool = False) -> None:
        """Put the current state (at time t; `stopped`: saying u = 0, xdot = 0), telling the observers first."""
        msg = self._state_msg(t, stopped)
        if self.observers.state:
            self.observers.call("state", msg, time.monotonic())
        self._put(msg)

    # --- lock-step --------------------------------------------------------------------
    def lockstep_start(self) -> None:
        self.publish(self.step * self.dt)
        self._next_pub = time.monotonic() + self.republish

    def lockstep_poll(self, timeout: float) -> bool:
        """Wait up to `timeout` for a command; apply it or re-publish when due. True if it moved."""
        if self.inbox.resets != self._resets:  # the allocator went away: accept any step again
            self._resets = self.inbox.resets
            self.floor = 0
        wake = self._next_pub if self.stopped else min(self._next_pub, self._last_cmd + self.watchdog)
        cmd = self.inbox.take(min(timeout, max(0.0, wake - time.monotonic())))
        now = time.monotonic()
        if cmd is not None:
            if cmd.step >= self.floor:
                self.last = self.body.apply(np.array(cmd.u, dtype=float), self.dt)
                self.step = self.floor = cmd.step + 1
                self.applied += 1
                self.stopped = False
                self._last_cmd = now
                self.publish(self.step * self.dt)
                self._next_pub = now + self.republish
                return True
            self.inbox.count_stale()
            log.debug("stale command: step %d < %d", cmd.step, self.floor)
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
        """One period: newest fresh command (or zero: the watchdog), integrate dt, publish."""
        cmd, rx = self.inbox.newest()
        if cmd is not None and now - rx <= self.watchdog:
            u = np.array(cmd.u, dtype=float)
            if cmd.seq != self._used_seq:  # its first period
                self._used_seq = cmd.seq
                if time.time() - cmd.issued_at > self.watchdog + self.dt:  # older than it could be fresh
                    _note(self.stale_applied, now)
            if self.stopped:
                log.info("commanded again")
                self.observers.call("event", "commanded again")
                _note(self.resumes, now)
            self.stopped = False
        else:
            u = np.zeros(2)
            if not self.stopped:
                self.watchdog_trips += 1
                log.warning("watchdog: no fresh command for %.3f s: zero velocity", self.watchdog)
                self.observers.call("event", f"watchdog: no fresh command for {self.watchdog:.3f} s: zero velocity")
                self.body.stop()
                _note(self.stops, now)
            self.stopped = True
        step = self.body.apply(u, self.dt)
        self.step += 1
        if step.measured != self.last.measured:
            self.observers.call("event", "sensor back" if step.measured else "sensor lost: robot stopped")
        if not step.measured:  # the body lost its sensor and stopped the robot: no state to report
            self.unmeasured += 1
            self.last = BodyStep(self.last.x, self.last.xdot, self.last.u, measured=False)
            return
        self.last = step
        self.applied += 0 if self.stopped else 1
        self.publish(now - self._t0)


def main(conf: zenoh.Config, robot_id: str, body: Body, dt: float, team: str = "default",
         realtime: bool = False, watchdog: float | None = None, republish: float = REPUBLISH,
         stop: threading.Event | None = None, ready=say_ready, drops: DropCounter | None = None,
         observers: AgentObservers | None = None) -> int:
    """Run one robot until SIGINT/SIGTERM (or `stop` is set). Returns the exit status.

    0 after a stop; 1 when the body failed (any exception from it: the body is stopped, the
    failure logged in one line, the session closed, so the team drops the robot and re-assigns).
    `observers` watch it (AgentObservers: per state put, per command received, allocator gone).
    """
    stop = stop if stop is not None else stop_event()
    keys = Keys(team)
    drops = drops if drops is not None else DropCounter()
    inbox = CommandInbox(robot_id, drops, observers)
    lockstep = not realtime
    status = 0
    with zenoh.open(conf) as session:
        pub = session.declare_publisher(keys.state(robot_id), **put_options("state", lockstep))
        agent = Agent(robot_id, body, dt, inbox, lambda m: pub.put(encode(m)), watchdog, republish)

        session.declare_subscriber(keys.cmd(robot_id), inbox.on_command)
        session.liveliness().declare_subscriber(keys.all_alive("allocator"), inbox.on_allocator_alive,
                                                history=True)
        beats = Heartbeater(session, keys, robot_id, "agent", lockstep=lockstep)
        with session.liveliness().declare_token(keys.alive("agent", robot_id)):
            log.info("%s %s, dt %.4g s, %s, watchdog %.3g s", robot_id, body.kind, dt,
                     "real time" if realtime else "lock-step", agent.watchdog)
            try:
                if lockstep:
                    agent.lockstep_start()
                    ready(f"agent {robot_id} ready")
                    while not stop.is_set():
                        agent.lockstep_poll(0.05)
                        beats.beat()
                else:
                    agent.publish(0.0)
                    ready(f"agent {robot_id} ready")
                    nxt = time.monotonic()
                    while not stop.is_set():
                        nxt += dt
                        delay = nxt - time.monotonic()
                        if delay > 0:
                            stop.wait(delay)
                        elif delay < -dt:  # overran by more than a period: do not try to catch up
                            nxt = time.monotonic()
                        if stop.is_set():
                            break
                        agent.realtime_tick(time.monotonic())
                        beats.beat()
            except Exception as exc:  # noqa: BLE001 - a failing driver: stop the robot, leave the team
                log.error("the body failed: %s: %s: robot stopped", type(exc).__name__, exc)
                status = 1
            finally:
                try:
                    body.stop()
                finally:
                    inbox.wake()
                    if hasattr(body, "close"):
                        body.close()
    dropped = drops.snapshot()
    log.info("stopped after %d commands applied at step %d; watchdog trips %d; stale commands %d; "
             "unmeasured periods %d; dropped %s", agent.applied, agent.step, agent.watchdog_trips, inbox.stale,
             agent.unmeasured, {f"{t}/{r}": n for (t, r), n in sorted(dropped.items())} or "none")
    say_stats(agent.stats())
    return status


def cmd_agent(args, observers: AgentObservers | None = None) -> int:
    """`mrta agent`; `observers` for benchmarks (mrta.bench.loop)."""
    from agents.bodies import make_body, parse_options
    from mrta.errors import UserError
    from mrta.config import load_scenario
    from mrta.wire.session import config_from_args

    setup_logging(f"agent {args.id}", args.verbose)
    scenario = load_scenario(args.scenario)
    if args.id not in scenario.robot_ids:
        raise UserError(f"robot {args.id!r} is not in scenario {scenario.name} "
                        f"(robots: {', '.join(scenario.robot_ids)})")
    if args.watchdog is not None and args.watchdog <= 0:
        raise UserError("--watchdog must be > 0 seconds")
    try:
        conf = config_from_args(default_router(args), name=args.name or args.id)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    body = make_body(args.body, scenario, args.id, parse_options(args.body_option))
    view = None
    if os.environ.get(URL_ENV):  # the launcher's live recording (or a viewer named by hand)
        from agents.live_view import agent_view

        view, callbacks = agent_view(args.id, body.kind)
        seen = AgentObservers(**callbacks)
        observers = seen if observers is None else observers.merged(seen)
    if getattr(body, "realtime_only", False) and not args.realtime:
        if hasattr(body, "close"):
            body.close()
        raise UserError(f"--body {args.body} drives a real robot: it needs --realtime (and so does the allocator)")
    try:
        return main(conf, args.id, body, scenario.dt, args.team, args.realtime, args.watchdog,
                    REPUBLISH if args.republish is None else args.republish, observers=observers)
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    finally:
        if view is not None:
            view.close()
