"""`mrta agent`'s process: the zenoh session, the publishers and subscribers around the loop (loop.py)."""

from __future__ import annotations

import gc
import logging
import os
import threading
import time
from dataclasses import replace
from typing import cast

import zenoh

from mrta.agents.body import Body
from mrta.agents.node.inbox import AgentObservers, CommandInbox
from mrta.agents.node.loop import REPUBLISH, Agent, run_lockstep, run_realtime
from mrta.agents.phase import PhaseAligner
from mrta.run.live import URL_ENV
from mrta.sim.kinds import model_params
from mrta.wire import DropCounter, Keys, RobotInfo, RobotState, encode, new_instance
from mrta.wire.bounds import AHEAD_BASE, AHEAD_RATE_LOCKSTEP, Budget
from mrta.wire.process import Heartbeater, default_router, log_level, say_ready, say_stats, setup_logging, stop_event
from mrta.wire.session import put_options

log = logging.getLogger("mrta.agent")

INFO_PERIOD = 1.0  # s between announcements of the body's model (RobotInfo)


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
    leave_step: int | None = None,
) -> int:
    """Run one robot until SIGINT/SIGTERM (or `stop` is set). Returns the exit status.

    0 after a stop; 1 when the body failed (any exception from it: the body is stopped, the
    failure logged in one line, the session closed, so the team drops the robot and re-assigns).
    `observers` watch it (AgentObservers: per state put, per command received, allocator gone).
    `guard`: the robot's own safety filter (agents/guard.py: RobotGuard), fed with the states it hears.
    `leave_step`: lock-step, a remove_robot event's step (docs/missions.md): the robot exits 0 on reaching it.
    """
    stop = stop if stop is not None else stop_event()
    keys = Keys(team)
    drops = drops if drops is not None else DropCounter()
    lockstep = not realtime
    # an allocator answers each state once, re-sends a late one in lock-step: 2 per period (lock-step: per ms)
    budget = Budget(2.0 / dt if realtime else AHEAD_RATE_LOCKSTEP, AHEAD_BASE)
    inbox = CommandInbox(robot_id, drops, observers, budget=budget)
    instance = new_instance()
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

        def each_period() -> None:
            beats.beat()
            announce()

        with session.liveliness().declare_token(keys.alive("agent", robot_id, instance)):
            _log_start(agent, instance, realtime)
            gc.collect()  # what the set-up left out of the collector's sight: a full collection of it took a
            gc.freeze()  # good part of a period, at any tick (docs/performance.md sec. 2)
            status = _run(
                agent, phase, stop, lambda: ready(f"agent {robot_id} ready"), each_period, realtime, leave_step
            )
    stats = agent.stats()
    if realtime:
        stats.update(phase.stats())
    _log_stopped(agent, stats)
    say_stats(stats)
    return status


def _log_start(agent: Agent, instance: str, realtime: bool) -> None:
    log.info(
        "%s %s (instance %s), dt %.4g s, %s, watchdog %.3g s, freshness window %.3g s%s",
        agent.id,
        agent.body.kind,
        instance,
        agent.dt,
        "real time" if realtime else "lock-step",
        agent.watchdog,
        agent.inbox.window,
        ", safety filter on" if agent.guard is not None else "",
    )


def _run(
    agent: Agent, phase: PhaseAligner, stop: threading.Event, ready, each_period, realtime: bool, leave_step=None
) -> int:
    """The loop until `stop`: 0, or 1 when the body failed (logged in one line); the body stopped and closed."""
    body = agent.body
    try:
        if realtime:
            run_realtime(agent, phase, stop, ready, each_period)
        else:
            run_lockstep(agent, stop, ready, each_period, leave_step)
        return 0
    except Exception as exc:
        log.error("the body failed: %s: %s: robot stopped", type(exc).__name__, exc)
        return 1
    finally:
        try:
            body.stop()
        finally:
            agent.inbox.wake()
            if hasattr(body, "close"):
                body.close()


def _log_stopped(agent: Agent, stats: dict) -> None:
    log.info(
        "stopped after %d commands applied at step %d; watchdog trips %d; stale commands %d; unbound "
        "commands %d; unmeasured periods %d; dropped %s",
        agent.applied,
        agent.step,
        agent.watchdog_trips,
        agent.inbox.stale,
        agent.inbox.unbound,
        agent.unmeasured,
        stats["dropped"] or "none",
    )


def _leave_step(scenario, rid: str, realtime: bool) -> int | None:
    """Lock-step: the step at which a remove_robot event takes this robot out (the allocator's, the same rule)."""
    if realtime:  # real time: the allocator's command with `leave` ends its loop (run_realtime)
        return None
    return next((e.step(scenario.dt) for e in scenario.events if e.op == "remove_robot" and e.value == rid), None)


def _scenario_of(args, scenario):
    """The scenario this robot runs in: as read, or, for a robot not in it (--kind, --pose), with it added (it joins
    a team that is open: docs/missions.md sec. 4)."""
    from mrta.config.guests import with_guest
    from mrta.errors import UserError

    guest = args.kind is not None or args.pose is not None
    if getattr(args, "open", False):  # its own safety filter hears the robots that join too (agents/guard.py)
        scenario = replace(scenario, open=True)
    if args.id in scenario.robot_ids:
        if guest:
            raise UserError(f"--kind and --pose are for a robot not in the scenario; {args.id!r} is in it")
        return scenario
    if args.kind is None or args.pose is None:
        raise UserError(
            f"robot {args.id!r} is not in scenario {scenario.name} (robots: {', '.join(scenario.robot_ids)}); "
            "to join an open team give its --kind and --pose"
        )
    try:
        pose = [float(v) for v in args.pose.split(",")]
    except ValueError:
        raise UserError(f"--pose: expected X,Y or X,Y,THETA, got {args.pose!r}") from None
    return replace(with_guest(scenario, args.id, args.kind, pose), open=True)  # it joins an open team


def cmd_agent(args, observers: AgentObservers | None = None) -> int:
    """`mrta agent`; `observers` for benchmarks (mrta.bench.loop)."""
    from mrta.agents.bodies import make_body, parse_options
    from mrta.agents.guard import RobotGuard
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.session import config_from_args, lean_runtime

    lean_runtime()  # one session in this process: one zenoh worker thread per runtime is plenty
    setup_logging(f"agent {args.id}", log_level(args))
    scenario = _scenario_of(args, load_scenario(args.scenario))
    if args.watchdog is not None and args.watchdog <= 0:
        raise UserError("--watchdog must be > 0 seconds")
    try:
        conf = config_from_args(default_router(args), name=args.name or args.id)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    body = make_body(args.body, scenario, args.id, parse_options(args.body_option))
    guard = None if args.no_safety_filter else RobotGuard(args.id, scenario, args.realtime)
    view = None
    if getattr(args, "live_view", False) and os.environ.get(
        URL_ENV
    ):  # the launcher's live recording (or a viewer named by hand)
        from mrta.agents.live_view import agent_view

        view, callbacks = agent_view(args.id, body.kind)
        seen = AgentObservers(**callbacks)
        observers = seen if observers is None else cast(AgentObservers, observers.merged(seen))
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
            leave_step=_leave_step(scenario, args.id, args.realtime),
        )
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
    finally:
        if view is not None:
            view.close()
