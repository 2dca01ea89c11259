"""`mrta allocator`: the central allocator as its own process, a thin shell around allocator/team_step.py.

    mrta allocator --scenario exp1 [--mode robust|baseline] [--realtime] [--steps N] [--out DIR]
                   [--record FILE] [--rerun-url URL] [--connect tcp/HOST:7447 ...]

Team membership is liveliness: the tokens mrta/<team>/alive/agent/<id> (a
subscriber with history, so robots already up are seen at once). A robot of
the scenario that joins is in the next step; one whose token goes away (a
clean exit, or a kill -9: its session dies) is out of the next step. N changes
between steps without a restart (AdaptiveAllocator is keyed by robot id).

Every step it solves from the newest states and Psi (allocator/team_step.py:
the same function the embedded run's loop body is), then publishes one
Command per robot, the Allocation and the Specializations, records the trace
row and logs the step to Rerun. At the end (the scenario's steps, --steps, or
SIGINT/SIGTERM) it writes trace.csv and summary.json into --out, plus the
plots and recording.rrd when the run was not interrupted (mrta.commands.write_run).

Lock-step (default), step k:
  1. wait until every member has published its state for step k (a robot that
     is new, or was left out of a step, is taken at its newest state, whatever
     its step number), re-sending the command of step k-1 to a robot whose
     state k is late (a fresh seq; the robot ignores it if it has moved already);
     after --state-timeout, a member still without that state is taken at its
     newest state from then on (left out while it has none: timeouts counted);
  2. robust mode, a learner alive: wait for the learner's Psi for step k
     (same step, same x) up to --psi-timeout;
  3. team_step; Command(step=k) to every robot, then Allocation, Specializations.
Psi policy (robust mode): the learner's Psi for this state; else the robot's
last Psi while it is at most --psi-max-age old (simulated time in lock-step,
wall time in real time); else the nominal model (no disturbance term). Each
change is logged once per robot and the robot-steps are counted
(summary.json: allocator_events.psi_last_used / psi_nominal).

Real time (--realtime): a fixed-rate loop at 1/dt using the newest state of
each member (one older than --state-max-age is left out) and the newest Psi.
"""
from __future__ import annotations

import argparse
import json
import logging
import queue
import re
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import zenoh

from agents.process import Heartbeater, default_router, say_ready, setup_logging, stop_event
from allocator.controller import AdaptiveAllocator
from allocator.team_step import RunStats, team_step
from mrta.trace import Trace
from mrta.wire import (
    BAD_KEY, BAD_SHAPE, KINDS, OUT_OF_RANGE, UNKNOWN_ROBOT, Allocation, Command, DropCounter, Keys, Psi, RobotState, Specializations, encode, parse_key,
)
from mrta.zenoh_config import put_options
from sim.safety import create_safety_filter
from sim.world import SafetyMonitor

log = logging.getLogger("mrta.allocator")

STATE_TIMEOUT = 5.0  # s, lock-step: wait this long for a member's state before leaving it out of a step
PSI_TIMEOUT = 2.0  # s, lock-step: wait this long for the learner's Psi of a step
PSI_DEGRADED_WAIT = 0.05  # s, after a Psi timeout: wait only this long until the learner catches up
PSI_MAX_AGE = 1.0  # s, use a robot's last Psi up to this age, then the nominal model
RESEND = 0.5  # s, lock-step: re-send a command whose resulting state is late this often
START_TIMEOUT = 60.0  # s, wait this long for the whole team before step 0
LEARNER_START_WAIT = 10.0  # s, robust mode: then this long for a learner before starting without one
_STATUS_BAD = re.compile(r"[^A-Za-z0-9_.:=+ -]")


def _wire_status(status: str) -> str:
    return (_STATUS_BAD.sub("_", str(status)) or "unknown")[:64]


class TeamInbox:
    """What the zenoh callbacks deliver, for the main loop: membership, newest states and Psi. Thread-safe."""

    def __init__(self, scenario, drops: DropCounter):
        self.order = list(scenario.robot_ids)
        self.kind = {r.id: r.kind for r in scenario.robots}
        self.drops = drops
        self.cond = threading.Condition()
        self.members: dict[str, float] = {}  # robot id -> monotonic join time
        self.learners: set[str] = set()
        self.states: dict[str, tuple[RobotState, float]] = {}
        self.psis: dict[str, tuple[Psi, float]] = {}
        self.joined = self.left = 0
        self._unknown_logged: set[str] = set()

    # --- zenoh callbacks (zenoh threads) --------------------------------------------------
    def on_agent_alive(self, sample) -> None:
        try:
            info = parse_key(sample.key_expr)
        except Exception:  # noqa: BLE001 - a bad key is dropped, never raised into zenoh
            self.drops.drop("alive", BAD_KEY, str(sample.key_expr)[:120])
            return
        rid, gone = info.id, str(sample.kind).endswith("DELETE")
        if rid not in self.kind:
            self.drops.drop("alive", UNKNOWN_ROBOT, f"{rid} ({'DELETE' if gone else 'PUT'})")  # counted like a message
            if rid not in self._unknown_logged:
                self._unknown_logged.add(rid)
                log.warning("robot %s is not in the scenario: ignored", rid)
            return
        with self.cond:
            if gone:
                if self.members.pop(rid, None) is not None:
                    self.left += 1
                    log.info("robot %s left (liveliness token gone)", rid)
                self.states.pop(rid, None)
                self.psis.pop(rid, None)
            elif rid not in self.members:
                self.members[rid] = time.monotonic()
                self.joined += 1
                log.info("robot %s joined", rid)
            self.cond.notify_all()

    def on_learner_alive(self, sample) -> None:
        try:
            name = parse_key(sample.key_expr).id
        except Exception:  # noqa: BLE001
            return
        with self.cond:
            if str(sample.kind).endswith("DELETE"):
                self.learners.discard(name)
                log.warning("learner %s gone", name)
            else:
                self.learners.add(name)
                log.info("learner %s alive", name)
            self.cond.notify_all()

    def on_state(self, sample) -> None:
        msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kind)
        if msg is None:
            return
        if msg.kind != self.kind[msg.robot]:
            self.drops.drop("state", OUT_OF_RANGE, f"{msg.robot} is a {self.kind[msg.robot]}, state says {msg.kind}")
            return
        with self.cond:
            self.states[msg.robot] = (msg, time.monotonic())
            self.cond.notify_all()

    def on_psi(self, sample) -> None:
        msg = self.drops.decode_sample(sample, Psi, topic="psi", known_robots=self.kind)
        if msg is None:
            return
        if len(msg.x) != KINDS[self.kind[msg.robot]]:
            self.drops.drop("psi", BAD_SHAPE, f"{msg.robot}: x of length {len(msg.x)}")
            return
        with self.cond:
            self.psis[msg.robot] = (msg, time.monotonic())
            self.cond.notify_all()

    # --- queries (hold self.cond) ---------------------------------------------------------
    def member_ids(self) -> list:
        return [r for r in self.order if r in self.members]

    def state_since_join(self, rid: str) -> tuple[RobotState, float] | None:
        """The newest state received after the robot's token appeared (older ones may be a past life's)."""
        got = self.states.get(rid)
        if got is None or rid not in self.members or got[1] < self.members[rid]:
            return None
        return got


class PsiPolicy:
    """Robust mode: per robot, the learner's Psi, else its last one up to max_age, else nominal (None)."""

    def __init__(self, robust: bool, max_age: float, dt: float, lockstep: bool):
        self.robust, self.max_age, self.dt, self.lockstep = robust, max_age, dt, lockstep
        self.last: dict[str, tuple[np.ndarray, int, float]] = {}  # rid -> (vertices, step, monotonic time)
        self.mode: dict[str, str] = {}  # rid -> "fresh" | "last" | "nominal"
        self.counts = {"psi_last_used": 0, "psi_nominal": 0}

    def choose(self, k: int, now: float, ids, fresh: dict) -> list | None:
        """fresh: {rid: (p, n) array} of this step's learner output. One entry (array or None) per robot."""
        if not self.robust:
            return None
        out = []
        for rid in ids:
            if rid in fresh:
                self.last[rid] = (fresh[rid], k, now)
                out.append(fresh[rid])
                self._say(rid, "fresh", k)
                continue
            last = self.last.get(rid)
            age = None if last is None else ((k - last[1]) * self.dt if self.lockstep else now - last[2])
            if age is not None and age <= self.max_age:
                out.append(last[0])
                self.counts["psi_last_used"] += 1
                self._say(rid, "last", k, age)
            else:
                out.append(None)
                self.counts["psi_nominal"] += 1
                self._say(rid, "nominal", k, age)
        return out

    def forget(self, rid: str) -> None:
        self.last.pop(rid, None)
        self.mode.pop(rid, None)

    def _say(self, rid: str, mode: str, k: int, age: float | None = None) -> None:
        before = self.mode.get(rid)
        if before == mode:
            return
        self.mode[rid] = mode
        if mode == "fresh":
            if before is not None:
                log.info("step %d: %s: Psi from the learner again", k, rid)
        elif mode == "last":
            log.warning("step %d: %s: no Psi from the learner: using its last Psi (for up to %.3g s)",
                        k, rid, self.max_age)
        else:
            why = "no Psi yet" if age is None else f"last Psi {age:.3g} s old > {self.max_age:.3g} s"
            log.warning("step %d: %s: %s: nominal model (no disturbance term) until the learner answers",
                        k, rid, why)


class LiveView:
    """Rerun logging of every step on its own thread (viz.log_step costs ~4 ms), fed by a bounded queue."""

    def __init__(self, scenario, recording_id: str | None, connect_url: str | None, record: str | None,
                 block: bool = True):
        from mrta import viz

        self.viz, self.scenario = viz, scenario
        self.rec = viz.open_recording(recording_id=recording_id, save_path=record, connect_url=connect_url,
                                      scenario=scenario)
        viz.log_static(self.rec, scenario)
        self.queue: queue.Queue = queue.Queue(maxsize=256)
        self.block = block  # lock-step: wait (up to 1 s) for the viewer thread rather than drop a step
        self.dropped = 0
        self.thread = threading.Thread(target=self._run, name="rerun", daemon=True)
        self.thread.start()

    def log(self, k: int, t: float, rows: list, solver: str) -> None:
        try:
            self.queue.put((k, t, rows, solver), block=self.block, timeout=1.0 if self.block else None)
        except queue.Full:
            self.dropped += 1

    def _run(self) -> None:
        sc = self.scenario
        task_ids, goals = list(sc.task_ids), sc.goals()
        while True:
            item = self.queue.get()
            if item is None:
                return
            k, t, rows, solver = item
            try:
                self.viz.log_step(self.rec, k, t, [r["robot"] for r in rows], [r["kind"] for r in rows],
                                  [r["px"] for r in rows], [r["py"] for r in rows], [r["theta"] for r in rows],
                                  [r["task"] for r in rows], [r["energy"] for r in rows],
                                  [[r[f"s_{tid}"] for tid in task_ids] for r in rows], task_ids, goals, solver)
            except Exception as exc:  # noqa: BLE001 - the viewer must never stop the team
                log.warning("rerun logging failed: %s", exc)

    def close(self, timeout: float = 1.0) -> None:
        try:
            self.queue.put(None, timeout=timeout)
        except queue.Full:
            pass
        self.thread.join(timeout)
        try:
            self.viz.close_recording(self.rec)
        except Exception as exc:  # noqa: BLE001
            log.warning("closing the rerun recording failed: %s", exc)


class AllocatorNode:
    """The allocator's state and loops; zenoh only through `session` (publishers) and `inbox` (callbacks)."""

    def __init__(self, session: zenoh.Session, scenario, mode: str, seed: int, team: str, realtime: bool,
                 steps: int | None, stop: threading.Event, state_timeout: float = STATE_TIMEOUT,
                 psi_timeout: float = PSI_TIMEOUT, psi_max_age: float = PSI_MAX_AGE,
                 state_max_age: float | None = None, start_timeout: float = START_TIMEOUT,
                 view: LiveView | None = None):
        from mrta.embedded import team_config

        self.session, self.mode, self.seed, self.realtime, self.stop = session, mode, seed, realtime, stop
        self.n_steps = int(steps) if steps is not None else scenario.steps
        self.scenario = scenario
        self.keys = Keys(team)
        self.drops = DropCounter()
        self.inbox = TeamInbox(scenario, self.drops)
        self.dt = scenario.dt
        self.kind = {r.id: r.kind for r in scenario.robots}
        self.model = dict(zip(scenario.robot_ids, scenario.models()))
        s0 = scenario.initial_specializations()
        self.allocator = AdaptiveAllocator(team_config(scenario, mode),
                                           {rid: s0[i] for i, rid in enumerate(scenario.robot_ids)})
        self.safety = create_safety_filter(safety_radius=scenario.safety_radius, barrier_gain=scenario.barrier_gain)
        self.monitor = SafetyMonitor()
        self.stats = RunStats()
        self.trace = Trace(list(scenario.task_ids))
        self.goals, self.task_ids = scenario.goals(), list(scenario.task_ids)
        self.psi_policy = PsiPolicy(mode == "robust", psi_max_age, self.dt, lockstep=not realtime)
        self.state_timeout, self.psi_timeout, self.start_timeout = state_timeout, psi_timeout, start_timeout
        self.state_max_age = max(0.5, 5 * self.dt) if state_max_age is None else state_max_age
        self.view = view
        # lock-step: rid -> (join time of the member, step of the state we wait for, None: its newest)
        self.expect: dict[str, tuple] = {}
        self.last_cmd: dict[str, tuple[int, tuple]] = {}  # rid -> (step, u) of the last command sent
        self.seq = 0
        self.k = 0
        self.events = {"state_timeouts": 0, "command_resends": 0, "psi_timeouts": 0, "overruns": 0}
        self.psi_degraded = False
        self._prev = None  # (ids, u_safe) of the previous step, for the safety monitor
        self._cmd_pubs: dict[str, zenoh.Publisher] = {}
        lockstep = not realtime
        self._alloc_pub = session.declare_publisher(self.keys.allocation, **put_options("allocation", lockstep))
        self._spec_pub = session.declare_publisher(self.keys.specialization,
                                                   **put_options("specialization", lockstep))
        self._lockstep = lockstep

    # --- wiring ------------------------------------------------------------------------------
    def subscribe(self) -> None:
        s, k, ib = self.session, self.keys, self.inbox
        s.declare_subscriber(k.all_states, ib.on_state)
        if self.mode == "robust":
            s.declare_subscriber(k.all_psi, ib.on_psi)
            s.liveliness().declare_subscriber(k.all_alive("learner"), ib.on_learner_alive, history=True)
        s.liveliness().declare_subscriber(k.all_alive("agent"), ib.on_agent_alive, history=True)

    def _cmd_pub(self, rid: str):
        if rid not in self._cmd_pubs:
            self._cmd_pubs[rid] = self.session.declare_publisher(self.keys.cmd(rid),
                                                                 **put_options("cmd", self._lockstep))
        return self._cmd_pubs[rid]

    def _send(self, rid: str, step: int, u) -> None:
        self._cmd_pub(rid).put(encode(Command(rid, step, [float(u[0]), float(u[1])], self.seq, time.time())))
        self.seq += 1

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
                    log.warning("start timeout: starting with %s%s", ", ".join(with_state),
                                "" if learner else " and no learner (nominal model)")
                    return True
                if not said and waited > 2.0:
                    said = True
                    log.info("waiting for the team: %d/%d robots%s", len(with_state), len(self.inbox.order),
                             "" if learner else ", no learner yet")
                self.inbox.cond.wait(0.1)
            if beats:
                beats.beat()
        return False

    # --- lock-step -----------------------------------------------------------------------------
    def _acceptable(self, rid: str):
        """The member's state usable now: the one of the step we expect, or (new, left out) its newest."""
        got = self.inbox.state_since_join(rid)
        if got is None:
            return None
        want = self.expect.get(rid)
        if want is None or want[0] != self.inbox.members.get(rid):  # a new member, or a new life of it
            return got[0]
        return got[0] if want[1] is None or got[0].step == want[1] else None

    def gather_lockstep(self, k: int, beats: Heartbeater | None = None):
        """Block until step k can be solved: (ids, states {rid: RobotState}, psis {rid: array}) or None (stop)."""
        ib = self.inbox
        t_begin = time.monotonic()
        psi_from = None
        next_resend = t_begin + RESEND
        said_empty = False
        left_out: set = set()
        while not self.stop.is_set():
            resend = []
            with ib.cond:
                now = time.monotonic()
                ids = ib.member_ids()
                for gone in [r for r in self.expect if r not in ib.members]:
                    del self.expect[gone]
                    self.psi_policy.forget(gone)
                if not ids:
                    if not said_empty:
                        said_empty = True
                        log.warning("step %d: no robots: waiting", k)
                    ib.cond.wait(0.1)
                    t_begin = time.monotonic()
                    continue
                have = {r: st for r in ids if (st := self._acceptable(r)) is not None}
                missing = [r for r in ids if r not in have and r not in left_out]
                if missing and now - t_begin < self.state_timeout:
                    if now >= next_resend:
                        resend = [r for r in missing if r in self.last_cmd and self.expect.get(r, (0, -1))[1] == k]
                        next_resend = now + RESEND
                    else:
                        ib.cond.wait(min(0.1, next_resend - now))
                else:
                    for r in missing:
                        log.warning("step %d: no state from %s within %.3g s: left out of this step", k, r,
                                    self.state_timeout)
                        self.events["state_timeouts"] += 1
                        self.expect[r] = (ib.members[r], None)  # from now on: its newest state, any step
                        left_out.add(r)
                    if missing:
                        continue  # a left-out robot's newest state may be usable at once
                    if not have:
                        t_begin, left_out = now, set()
                        ib.cond.wait(0.1)
                        continue
                    psis = {}
                    if self.mode == "robust":
                        for r, st in have.items():
                            p = ib.psis.get(r)
                            if p is not None and p[0].step == st.step and p[0].x == st.x:
                                psis[r] = np.array(p[0].vertices, dtype=float)
                        if ib.learners and len(psis) < len(have):
                            psi_from = now if psi_from is None else psi_from
                            limit = PSI_DEGRADED_WAIT if self.psi_degraded else self.psi_timeout
                            if now - psi_from < limit:
                                ib.cond.wait(min(0.1, limit - (now - psi_from)))
                                continue
                            if not self.psi_degraded:
                                log.warning("step %d: no Psi from the learner within %.3g s for %s", k,
                                            self.psi_timeout, ", ".join(r for r in have if r not in psis))
                                self.psi_degraded = True
                            self.events["psi_timeouts"] += 1
                        elif self.psi_degraded and psis:
                            self.psi_degraded = False
                            log.info("step %d: the learner answers again", k)
                    return [r for r in ids if r in have], have, psis
            for r in resend:  # outside the lock: a blocking put must not stall the callbacks
                step, u = self.last_cmd[r]
                self._send(r, step, u)
                self.events["command_resends"] += 1
            if beats:
                beats.beat()
        return None

    def run_lockstep(self, beats: Heartbeater | None = None) -> None:
        while self.k < self.n_steps and not self.stop.is_set():
            t0 = time.perf_counter()
            got = self.gather_lockstep(self.k, beats)
            if got is None:
                break
            ids, states, fresh = got
            self.stats.add_time("wait", time.perf_counter() - t0)
            self._monitor_previous(ids, states)
            self._solve_and_publish(self.k, self.k * self.dt, ids, [np.array(states[r].x) for r in ids], fresh)
            with self.inbox.cond:
                for r in ids:
                    self.expect[r] = (self.inbox.members.get(r), self.k + 1)
            self.k += 1
            if beats:
                beats.beat()
        if self.k >= self.n_steps and self._prev is not None:
            # the embedded run's monitor also sees the states after the last step
            got = self._final_states()
            if got:
                self._monitor_previous(list(got), got)

    def _final_states(self) -> dict:
        deadline = time.monotonic() + min(self.state_timeout, 2.0)
        ids = self._prev[0]
        with self.inbox.cond:
            while not self.stop.is_set():
                have = {r: st for r in ids if (st := self._acceptable(r)) is not None
                        and self.expect.get(r, (0, -1))[1] == self.k}
                if len(have) == len(ids) or time.monotonic() >= deadline:
                    return have
                self.inbox.cond.wait(0.05)
        return {}

    def _monitor_previous(self, ids, states: dict) -> None:
        if self._prev is None:
            return
        prev_ids, u_prev = self._prev
        both = [i for i, r in enumerate(prev_ids) if r in states]
        if both:
            self.monitor.update([self.model[prev_ids[i]] for i in both],
                                [np.array(states[prev_ids[i]].x) for i in both], u_prev[both])

    # --- the step --------------------------------------------------------------------------------
    def _solve_and_publish(self, k: int, t: float, ids: list, states: list, fresh: dict) -> None:
        psis = self.psi_policy.choose(k, time.monotonic(), ids, fresh)
        out = team_step(self.allocator, self.safety, k, t, ids, [self.kind[r] for r in ids],
                        [self.model[r] for r in ids], states, psis, self.task_ids, self.goals)
        self.stats.add(out)
        t1 = time.perf_counter()
        step = k if self._lockstep else -1
        for r, u in zip(ids, out.u_safe):
            self._send(r, step, u)
            self.last_cmd[r] = (step, (float(u[0]), float(u[1])))
        d = out.decision
        top = [self.task_ids[m] if m >= 0 else "" for m in d.top]
        obj = float(d.objective) if d.objective is not None and np.isfinite(d.objective) else None
        try:
            self._alloc_pub.put(encode(Allocation(step, t, ids, self.task_ids, top, _wire_status(d.status), obj)))
            self._spec_pub.put(encode(Specializations(step, t, ids, self.task_ids, np.clip(d.s, 0.0, 1.0))))
        except Exception as exc:  # noqa: BLE001 - never stop the team over a status message
            log.warning("step %d: allocation/specializations not published: %s", k, exc)
        self.stats.add_time("publish", time.perf_counter() - t1)
        for row in out.rows:
            self.trace.add(row)
        if self.view is not None:
            self.view.log(k, t, out.rows, d.status)
        self._prev = (ids, np.asarray(out.u_safe))

    # --- real time ---------------------------------------------------------------------------------
    def run_realtime(self, beats: Heartbeater | None = None) -> None:
        ib = self.inbox
        t0 = time.monotonic()
        nxt = t0
        fresh_window = max(3 * self.dt, 0.1)
        while self.k < self.n_steps and not self.stop.is_set():
            nxt += self.dt
            delay = nxt - time.monotonic()
            if delay > 0:
                self.stop.wait(delay)
            elif delay < -self.dt:
                self.events["overruns"] += 1
                nxt = time.monotonic()
            if self.stop.is_set():
                break
            now = time.monotonic()
            with ib.cond:
                ids, states, fresh = [], [], {}
                for r in ib.member_ids():
                    got = ib.state_since_join(r)
                    if got is None or now - got[1] > self.state_max_age:
                        continue
                    ids.append(r)
                    states.append(np.array(got[0].x))
                    p = ib.psis.get(r)
                    if p is not None and now - p[1] <= fresh_window:
                        fresh[r] = np.array(p[0].vertices, dtype=float)
            for gone in [r for r in list(self.psi_policy.mode) if r not in ib.members]:
                self.psi_policy.forget(gone)
            if beats:
                beats.beat()
            if not ids:
                continue
            t = now - t0
            self._solve_and_publish(self.k, t, ids, states, fresh)
            self.monitor.update([self.model[r] for r in ids], states, self._prev[1])
            self.k += 1
        if self._prev is not None:  # the run is over: stop the robots now, not after their watchdogs
            for r in self._prev[0]:
                self._send(r, -1, (0.0, 0.0))

    # --- the end ---------------------------------------------------------------------------------
    def result(self):
        sc = replace(self.scenario, duration=self.k * self.dt)
        events = dict(self.allocator.events)
        events.update(self.events)
        events.update(self.psi_policy.counts)
        events["robots_joined"], events["robots_left"] = self.inbox.joined, self.inbox.left
        events["dropped"] = {f"{t}/{r}": n for (t, r), n in sorted(self.drops.snapshot().items())}
        if self.view is not None:
            events["viewer_steps_dropped"] = self.view.dropped
        return self.stats.result(sc, self.mode, self.seed, self.trace, self.monitor.totals, events)


def write_outputs(result, out_dir: Path, wall: float, full: bool, record: str | None = None) -> dict:
    """trace.csv and summary.json first (fast); with `full`, then the plots and recording.rrd too.

    The fast part comes first so that a SIGKILL during the slow one (a Ctrl-C while the plots
    are drawn, then the launcher's grace period) still leaves the trace and the summary.
    """
    from mrta.summary import summarize

    out_dir.mkdir(parents=True, exist_ok=True)
    result.trace.write(out_dir / "trace.csv")
    summary = summarize(result, wall)
    summary["plots"] = []
    summary["recording"] = record
    summary["interrupted"] = not full
    with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
        json.dump(summary, fh, indent=2)
    if full:
        from mrta.commands import write_run

        summary = write_run(result, out_dir, wall)  # the same trace and summary, plus plots and .rrd
        summary["interrupted"] = False
        with open(out_dir / "summary.json", "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2)
    return summary


def main(conf: zenoh.Config, scenario, mode: str = "robust", seed: int = 0, team: str = "default",
         realtime: bool = False, steps: int | None = None, out: Path | None = None, name: str = "allocator",
         rerun_url: str | None = None, recording_id: str | None = None, record: str | None = None,
         stop: threading.Event | None = None, ready=say_ready, **options) -> int:
    """Run the allocator until the scenario's steps are done or SIGINT/SIGTERM; write the outputs."""
    stop = stop if stop is not None else stop_event()
    out = Path(out) if out is not None else Path("out") / scenario.name
    view = LiveView(scenario, recording_id, rerun_url, record, block=not realtime) if (rerun_url or record) else None
    wall0 = time.perf_counter()
    node = None
    try:
        with zenoh.open(conf) as session:
            node = AllocatorNode(session, scenario, mode, seed, team, realtime, steps, stop, view=view, **options)
            node.subscribe()
            beats = Heartbeater(session, node.keys, name, "allocator", lockstep=not realtime)
            with session.liveliness().declare_token(node.keys.alive("allocator", name)):
                log.info("%s, %s mode, %s, %d steps of %.4g s", scenario.name, mode,
                         "real time" if realtime else "lock-step", node.n_steps, scenario.dt)
                ready("allocator ready")
                if node.wait_for_team(beats):
                    wall0 = time.perf_counter()
                    if realtime:
                        node.run_realtime(beats)
                    else:
                        node.run_lockstep(beats)
    finally:
        if view is not None:
            view.close()
    wall = time.perf_counter() - wall0
    if node is None or node.k == 0:
        log.warning("no step was run: nothing written")
        return 0
    result = node.result()
    interrupted = node.k < node.n_steps
    summary = write_outputs(result, out, wall, full=not interrupted, record=record)
    dropped = result.events["dropped"]
    log.info("%s after %d steps (%.1f s); dropped messages: %s; outputs in %s/",
             "interrupted" if interrupted else "done", node.k, wall, dropped or "none", out)
    if not interrupted:
        from mrta.commands import summary_table

        print(f"{scenario.name} ({'real time' if realtime else 'lock-step'}, distributed)", flush=True)
        print(summary_table([summary]), flush=True)
    return 0


def cmd_allocator(args) -> int:
    """`mrta allocator` (registered in mrta/launch.py)."""
    from mrta.errors import UserError
    from mrta.scenario import ScenarioError, load_scenario
    from mrta.zenoh_config import config_from_args

    setup_logging("allocator", args.verbose)
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        raise UserError(str(exc)) from exc
    if args.steps is not None and args.steps <= 0:
        raise UserError("--steps must be > 0")
    for flag in ("state_timeout", "psi_timeout", "psi_max_age", "start_timeout", "state_max_age"):
        if getattr(args, flag) is not None and getattr(args, flag) < 0:
            raise UserError(f"--{flag.replace('_', '-')} must be >= 0")
    try:  # --mode is robust|baseline here; the session mode is --zenoh-mode
        zargs = argparse.Namespace(**{**vars(args), "mode": args.zenoh_mode})
        conf = config_from_args(default_router(zargs))
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    try:
        return main(conf, scenario, args.mode, args.seed, args.team, args.realtime, args.steps,
                    Path(args.out) if args.out else None, args.name, args.rerun_url, args.recording_id,
                    args.record, state_timeout=args.state_timeout, psi_timeout=args.psi_timeout,
                    psi_max_age=args.psi_max_age, start_timeout=args.start_timeout,
                    state_max_age=args.state_max_age)
    except zenoh.ZError as exc:
        raise UserError(f"zenoh: {str(exc).split(' at /')[0]}") from exc
