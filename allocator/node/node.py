"""AllocatorNode: the allocator process's state, its publishers, and the step it runs (mrta.allocator.team_step).

Its loop is an object of its own that holds the node, the lock-step gate (lockstep.py) or the
real-time loop (realtime.py), made by the process (process.py); the inbox, the Psi policy and the live view are their own
modules. Observers (`StepRecord` per step, `on_publish` per command) let
benchmarks and tests watch a run without touching private methods.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import zenoh

from mrta.allocator.node.defaults import (
    LEARNER_START_WAIT,
    PSI_MAX_AGE,
    PSI_TIMEOUT,
    SCHEDULE,
    SCHEDULES,
    START_TIMEOUT,
    STATE_TIMEOUT,
)
from mrta.allocator.node.inbox import TeamInbox
from mrta.allocator.node.operators import OperatorDesk
from mrta.allocator.node.psi_policy import PsiPolicy
from mrta.allocator.team_step import RunStats, team_step
from mrta.config import scenario_allocator
from mrta.config.events import Timeline
from mrta.run.health import LoopHealth
from mrta.run.live import LiveView
from mrta.run.mission import mission_events, mission_scenario, mission_summary, with_guests
from mrta.run.outputs import RunResult
from mrta.run.trace import Trace
from mrta.sim.safety import create_safety_filter
from mrta.sim.world import SafetyMonitor
from mrta.wire import Allocation, Command, DropCounter, Keys, Specializations, encode, new_instance
from mrta.wire.codec import encode_commands
from mrta.wire.process import Heartbeater, NodeObservers
from mrta.wire.session import put_options
from mrta.wire.timing import Timing

log = logging.getLogger("mrta.allocator")

_STATUS_BAD = re.compile(r"[^A-Za-z0-9_.:=+ -]")


def _wire_status(status: str) -> str:
    return (_STATUS_BAD.sub("_", str(status)) or "unknown")[:64]


@dataclass
class StepRecord:
    """What one step used and sent, for observers (benchmarks, tests): given after the step's commands are out."""

    k: int
    t: float  # the step's time (simulated in lock-step, since the loop's start in real time)
    t_in: float  # monotonic time the step started (states chosen)
    t_out: float  # monotonic time its commands and allocation were put (and its trace row kept)
    ids: list
    used: list  # per robot: (state seq, state t, monotonic receipt time) of the state stepped from
    seqs: list  # per robot: the seq of the command sent
    miqp: float = float("nan")  # s, the MIQP's solve time
    t_solved: float = float("nan")  # monotonic time the step's inputs were known (the filter answered)
    t_sent: float = float("nan")  # monotonic time its last command was put (before its trace rows)
    grid: float = float("nan")  # real time: monotonic time of its grid point
    timing: dict = field(default_factory=dict)  # s, the step's parts (mrta.allocator.team_step.TIMING_KEYS)


@dataclass
class Observers(NodeObservers):
    """Callbacks the allocator calls, never raising into it: `start(node)` when step 0 begins, `step(StepRecord)`,
    `publish(Command)` per command put, `end(node)` when its loop is over (before the outputs are written)."""

    start: list = field(default_factory=list)
    step: list = field(default_factory=list)
    publish: list = field(default_factory=list)
    end: list = field(default_factory=list)


class AllocatorNode:
    """The allocator's state and step; zenoh only through `session` (publishers) and `inbox` (callbacks)."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario,
        mode: str,
        seed: int,
        team: str,
        realtime: bool,
        steps: int | None,
        stop: threading.Event,
        state_timeout: float = STATE_TIMEOUT,
        psi_timeout: float = PSI_TIMEOUT,
        psi_max_age: float = PSI_MAX_AGE,
        start_timeout: float = START_TIMEOUT,
        view: LiveView | None = None,
        observers: Observers | None = None,
        schedule: str = SCHEDULE,
    ):
        if schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}")
        self.schedule = schedule  # real time only; lock-step has its own gate
        self.session, self.mode, self.seed, self.realtime, self.stop = session, mode, seed, realtime, stop
        self.instance = new_instance()  # this run of the allocator: its token's last segment, in every command
        self.n_steps = int(steps) if steps is not None else scenario.steps
        self.scenario = scenario
        self.scenario_ids = frozenset(scenario.robot_ids)  # the robots of the list (others may join an open team)
        self.keys = Keys(team)
        self.drops = DropCounter()
        self.inbox = TeamInbox(scenario, self.drops, realtime, self.keys)
        self.dt = scenario.dt
        self.timing = Timing.of(self.dt)
        self.model = self.inbox.models  # the scenario's models, replaced by what the robots' bodies announce
        self.allocator = scenario_allocator(scenario, mode)
        self.timeline = Timeline(scenario.events, self.dt)  # the scenario's [[events]] (docs/missions.md)
        self.removed: set = set()  # robots a remove_robot event took out of the team
        self.desk = OperatorDesk(session, self.keys, self.drops)  # task operations from the wire
        self.safety = create_safety_filter(**scenario.safety_options(), decompose=scenario.safety_decompose)
        self.monitor = SafetyMonitor()
        self.stats = RunStats()
        self.trace = Trace(list(scenario.task_ids))
        self.psi_policy = PsiPolicy(mode == "robust", psi_max_age, self.dt, lockstep=not realtime)
        self.state_timeout, self.psi_timeout, self.start_timeout = state_timeout, psi_timeout, start_timeout
        self.view = view
        self.observers = observers if observers is not None else Observers()
        self.last_cmd: dict[str, tuple[int, tuple]] = {}  # rid -> (step, u) of the last command sent
        self.seq = 0
        self.k = 0
        self.events: dict[str, Any] = {"state_timeouts": 0, "command_resends": 0, "psi_timeouts": 0, "overruns": 0}
        self.health = LoopHealth()  # real time: late and unjudged robot-steps, said when they cross (realtime.py)
        self.prev: tuple[list[str], np.ndarray] | None = (
            None  # (ids, u_safe) of the previous step, for the safety monitor
        )
        self._cmd_pubs: dict[str, zenoh.Publisher] = {}
        lockstep = not realtime
        self._alloc_pub = session.declare_publisher(self.keys.allocation, **put_options("allocation", lockstep))
        self._spec_pub = session.declare_publisher(self.keys.specialization, **put_options("specialization", lockstep))
        self._lockstep = lockstep

    # --- wiring ------------------------------------------------------------------------------
    def subscribe(self) -> None:
        s, k, ib = self.session, self.keys, self.inbox
        # The states: one subscriber of robot/*/state whose callback runs in zenoh's receive thread (a direct
        # callback, awake anyway) and only queues each state on its robot's key (TeamInbox.on_state). A callback
        # in a thread of its own (zenoh's default) costs a thread wake-up per state, and its bounded queue,
        # full, blocks the receive thread: a 20000 msg/s replay flood on one key then held every robot's states.
        self._state_sub = s.declare_subscriber(k.all_states, zenoh.handlers.Callback(ib.on_state, indirect=False))
        s.declare_subscriber(k.all_info, ib.on_info)
        if self.mode == "robust":
            s.declare_subscriber(k.all_psi, ib.on_psi)
            s.liveliness().declare_subscriber(k.all_alive("learner"), ib.on_learner_alive, history=True)
        s.liveliness().declare_subscriber(k.all_alive("agent"), ib.on_agent_alive, history=True)
        s.declare_subscriber(k.all_task_ops, self.desk.on_op)

    def _cmd_pub(self, rid: str):
        if rid not in self._cmd_pubs:
            self._cmd_pubs[rid] = self.session.declare_publisher(
                self.keys.cmd(rid), **put_options("cmd", self._lockstep)
            )
        return self._cmd_pubs[rid]

    def _command(self, rid: str, step: int, u, answers: int, ahead: float | None = None, leave=None) -> Command:
        u = [float(u[0]), float(u[1])]
        cmd = Command(rid, step, u, self.instance, self.seq, answers, time.time(), ahead, leave)
        self.seq += 1
        return cmd

    def send(self, rid: str, step: int, u, answers: int, ahead: float | None = None, leave=None) -> None:
        self._put_commands([self._command(rid, step, u, answers, ahead, leave)])

    def _put_commands(self, cmds: list) -> None:
        """Put the commands back to back, all built and encoded first: each put wakes zenoh's transmit thread
        and, through the router, the robot it is for, which on a shared CPU then competes with the puts still
        to come (docs/performance.md sec. 3: `mrta bench loop`'s send figure)."""
        out = [(self._cmd_pub(c.robot), encode(c)) for c in cmds]
        for pub, payload in out:
            pub.put(payload)
        if self.observers.publish:
            for c in cmds:
                self.observers.call("publish", c)

    def _put_step(self, ids: list, step: int, us: list, answers: list, hints: list) -> None:
        """A step's commands, encoded in one pass (encode_commands: the bytes each Command would give) and put
        back to back; through the Commands' own checks if a value is not one that pass vouches for."""
        issued_at, seq0 = time.time(), self.seq
        payloads = encode_commands(ids, step, us, self.instance, seq0, answers, issued_at, hints)
        if payloads is None:
            self._put_commands([self._command(r, step, u, a, h) for r, u, a, h in zip(ids, us, answers, hints)])
            return
        self.seq += len(ids)
        for rid, payload in zip(ids, payloads):
            self._cmd_pub(rid).put(payload)
        if self.observers.publish:
            for i, (rid, u, a, h) in enumerate(zip(ids, us, answers, hints)):
                self.observers.call("publish", Command(rid, step, u, self.instance, seq0 + i, a, issued_at, h))

    # --- start ---------------------------------------------------------------------------------
    def wait_for_team(self, beats: Heartbeater | None = None) -> bool:
        """Before step 0: the whole team with a state (and the learner in robust mode), or the start timeout."""
        t0 = time.monotonic()
        said, team_at = False, None
        while not self.stop.is_set():
            with self.inbox.cond:
                ids = self.inbox.member_ids()
                with_state = [r for r in ids if self.inbox.state_since_join(r) is not None]
                learner = bool(self.inbox.learners) or self.mode != "robust"
                waited = time.monotonic() - t0
                if len(with_state) == len(self.inbox.order):
                    if learner:
                        return True
                    team_at = team_at if team_at is not None else waited
                    if waited - team_at >= min(self.start_timeout, LEARNER_START_WAIT):
                        log.warning("no learner after %.3g s: starting with the nominal model", waited - team_at)
                        return True
                else:
                    team_at = None
                if waited >= self.start_timeout and with_state:
                    log.warning(
                        "start timeout: starting with %s%s",
                        ", ".join(with_state),
                        "" if learner else " and no learner (nominal model)",
                    )
                    return True
                if not said and waited > 2.0:
                    said = True
                    log.info(
                        "waiting for the team: %d/%d robots%s",
                        len(with_state),
                        len(self.inbox.order),
                        "" if learner else ", no learner yet",
                    )
                self.inbox.cond.wait(0.1)
            if beats:
                beats.beat()
        return False

    def monitor_previous(self, ids, states: dict) -> None:
        if self.prev is None:
            return
        prev_ids, u_prev = self.prev
        both = [i for i, r in enumerate(prev_ids) if r in states]
        if both:
            self.monitor.update(
                [self.model[prev_ids[i]] for i in both], [np.array(states[prev_ids[i]].x) for i in both], u_prev[both]
            )

    def apply_events(self, t: float) -> None:
        """The mission's events due at step time t: tasks changed for this step, removed robots left out."""
        for rid in self.timeline.take(t, self.allocator):
            log.info("t = %.3f s: robot %s leaves the team (remove_robot)", t, rid)
            self.removed.add(rid)
        self.desk.apply(self.allocator, t)  # the operators' (mrta task), in order of arrival

    # --- the step --------------------------------------------------------------------------------
    def solve_and_publish(
        self,
        k: int,
        t: float,
        ids: list,
        states: list,
        fresh: dict,
        used: list,
        ahead: list | None = None,
        grid: float = float("nan"),
        charges: list | None = None,
    ) -> None:
        """Step k from `states` (arrays, `ids` order); `used`: (state seq, state t, receipt time) per robot;
        `ahead`: per robot, the commands' phase hint (the event schedule), or None; `grid`: real time, the
        step's grid point (for the observers); `charges`: per robot its state's battery charge (J) or None
        (default: the last accepted state's, docs/method.md sec. 12)."""
        t_in = time.monotonic()
        seq0 = self.seq
        psis = self.psi_policy.choose(k, time.monotonic(), ids, fresh)
        if charges is None:
            charges = [getattr(self.inbox.states.get(r, (None,))[0], "charge", None) for r in ids]
        if all(c is None for c in charges):
            charges = None
        step = k if self._lockstep else -1
        sent: dict = {}

        def send(u_safe: np.ndarray) -> None:  # as soon as the filter answered: the trace rows come after
            sent["solved"], t1 = time.monotonic(), time.perf_counter()
            hints = [None] * len(ids) if ahead is None else [float(h) for h in ahead]
            self._put_step(ids, step, u_safe.tolist(), [a for a, _, _ in used], hints)
            sent["sent"], sent["cpu"] = time.monotonic(), time.perf_counter() - t1

        models = [self.model[r] for r in ids]
        out = team_step(self.allocator, self.safety, k, t, ids, models, states, psis, charges, on_inputs=send)
        self.stats.add(out)
        self._after_commands(k, step, t, ids, out, sent["cpu"])
        if self.observers.step:
            record = StepRecord(k, t, t_in, time.monotonic(), list(ids), list(used), list(range(seq0, seq0 + len(ids))))
            record.miqp, record.t_solved, record.t_sent = out.decision.solve_time, sent["solved"], sent["sent"]
            record.grid, record.timing = grid, dict(out.timing)
            self.observers.call("step", record)

    def _after_commands(self, k: int, step: int, t: float, ids: list, out, put_cpu: float) -> None:
        """What a step does once its commands are out: the allocation and specializations put, the task list,
        the trace rows, the live view, the monitor's previous inputs."""
        t1 = time.perf_counter()
        for r, u in zip(ids, out.u_safe.tolist()):
            self.last_cmd[r] = (step, (u[0], u[1]))
        d = out.decision
        tids = list(d.task_ids)  # the step's columns: the task set may have changed since the scenario's
        try:
            if self._watched(self._alloc_pub):
                top = [tids[m] if m >= 0 else "" for m in d.top]
                obj = float(d.objective) if d.objective is not None and np.isfinite(d.objective) else None
                self._alloc_pub.put(encode(Allocation(step, t, ids, tids, top, _wire_status(d.status), obj)))
            if self._watched(self._spec_pub):
                self._spec_pub.put(encode(Specializations(step, t, ids, tids, np.clip(d.s, 0.0, 1.0))))
        except Exception as exc:
            log.warning("step %d: allocation/specializations not published: %s", k, exc)
        self.desk.list_tasks(self.allocator, step, t)  # on change, and every second
        self.stats.add_time("publish", put_cpu + time.perf_counter() - t1)
        self.trace.add_block(out.block)
        if self.view is not None:
            self.view.log(k, t, out.rows, d.status, out.tasks)
        self.prev = (ids, np.asarray(out.u_safe))

    def _watched(self, pub) -> bool:
        """Whether a put on `pub` would reach anyone: always in lock-step; in real time only while a subscriber
        matches (zenoh's matching status, under a microsecond): an unwatched allocation and specializations cost
        their encoding here and a put through the router every period (docs/performance.md sec. 3)."""
        status = getattr(pub, "matching_status", None)  # a test's stand-in publisher has none: it is watched
        return self._lockstep or status is None or bool(status.matching)

    def result(self):
        sc = replace(mission_scenario(self.scenario, self.allocator), duration=self.k * self.dt)
        events = dict(self.allocator.events)
        events.update(self.events)
        events.update(self.psi_policy.counts)
        events.update(mission_events(self.timeline))
        events.update(self.desk.counts)
        events["robots_joined"], events["robots_left"] = self.inbox.joined, self.inbox.left
        if self.inbox.guests is not None:  # an open team: who joined beyond the scenario's list, and its kind
            events["guests"] = dict(self.inbox.guests.admitted)
            sc = with_guests(sc, self.inbox.guests.admitted, self.trace)
        events["state_queue_overflow"] = self.inbox.overflow
        events["instance"] = self.instance
        if self.realtime:
            events["health"] = self.health.summary()
        events["dropped"] = {f"{t}/{r}": n for (t, r), n in sorted(self.drops.snapshot().items())}
        if self.view is not None:
            events["viewer_steps_dropped"] = self.view.dropped
        result = RunResult.from_stats(self.stats, sc, self.mode, self.seed, self.trace, self.monitor.totals, events)
        result.tasks = mission_summary(self.allocator, self.trace)
        return result
