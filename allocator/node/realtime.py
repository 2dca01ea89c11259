"""The real-time loops: a step every dt on the wall clock, each from every member's newest state.

Two schedules (`mrta allocator --realtime --schedule event|free`):
- event (the default): steps on a grid of period dt, each starting as soon as every live member has sent
  a fresh state since the previous step (from a little before its grid point on), at the latest a deadline
  after its grid point (the rule: allocator/node/event_gate.py); each command tells its robot how long
  before the grid point its state came (`ahead`), so agents can align their clocks to arrive just before it
  (agents/phase.py);
- free: steps at every grid point from whatever states are in, so a state waits up to a period.

Composed into AllocatorNode (allocator/node/node.py) as its loop; it calls the node's `solve_and_publish`.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from mrta.allocator.node.event_gate import EventGate
from mrta.allocator.specialization import judged_input
from mrta.wire import MAX_AHEAD
from mrta.wire.process import Heartbeater

if TYPE_CHECKING:
    from mrta.allocator.node.node import AllocatorNode

log = logging.getLogger("mrta.allocator")


class RealtimeLoop:
    """A step every dt on the wall clock, on the event or the free schedule."""

    def __init__(self, node: AllocatorNode, schedule: str, state_max_age: float):
        self.node = node
        self.schedule = schedule
        self.state_max_age = state_max_age  # s: a member whose newest state is older is left out of a step
        self.gate: EventGate | None = None  # the event schedule's, while it runs
        self.judged: dict[str, int] = {}  # robot -> the seq of the state its last step used
        self.told: dict[str, int] = {}  # removed robot -> the seq of its state last answered with `leave`

    def run(self, beats: Heartbeater | None = None) -> None:
        with self.node.inbox.cond:
            self.node.inbox.awaiting = set()  # no state wakes the loop but in its waits (TeamInbox.wait)
        if self.schedule == "event":
            self._run_event(beats)
        else:
            self._run_free(beats)
        if self.node.prev is not None:  # the run is over: stop the robots now, not after their watchdogs
            ib = self.node.inbox
            with ib.cond:
                last = {r: ib.states[r][0].seq for r in self.node.prev[0] if r in ib.states}
            for r, seq in last.items():
                self.node.send(r, -1, (0.0, 0.0), seq)

    def _run_free(self, beats: Heartbeater | None) -> None:
        t0 = time.monotonic()
        nxt = t0
        while self.node.k < self.node.n_steps and not self.node.stop.is_set():
            nxt += self.node.dt
            delay = nxt - time.monotonic()
            if delay > 0:
                self.node.stop.wait(delay)
            elif delay < -self.node.dt:
                self.node.events["overruns"] += 1
                nxt = time.monotonic()
            if self.node.stop.is_set():
                break
            now = time.monotonic()
            with self.node.inbox.cond:
                newest = self._usable_states(now)
                chosen = self._gather(newest, now)
            self._realtime_step(now - t0, chosen, beats, grid=nxt)

    def _run_event(self, beats: Heartbeater | None) -> None:
        ib = self.node.inbox
        t0 = time.monotonic()
        timing = self.node.timing
        gate = self.gate = EventGate(self.node.dt, t0 + self.node.dt, timing.event_deadline, timing.event_early)
        while self.node.k < self.node.n_steps and not self.node.stop.is_set():
            delay = gate.grid(self.node.k) - gate.early - time.monotonic()
            if delay > 0:  # before the window nothing can start: sleep, not woken by every state
                self.node.stop.wait(delay)
            with ib.cond:
                while not self.node.stop.is_set():
                    now = time.monotonic()
                    newest = self._usable_states(now)
                    if not newest:  # nobody to step: wait a period for a state, then beat and start again
                        ib.wait(self.node.dt)
                        now = time.monotonic()
                        newest = self._usable_states(now)
                        if not newest:
                            gate.restart(self.node.k, now)
                            break
                    seqs = {r: got[0].seq for r, got in newest.items()}
                    until = gate.wait(self.node.k, now, seqs)
                    if until is None:
                        break
                    stale = gate.stale(seqs)  # woken when half of them have come, and so on (or on a join/leave)
                    ib.wait(until - now, stale, len(stale) // 2)
                if self.node.stop.is_set():
                    break
                gate.start({r: got[0].seq for r, got in newest.items()})
                chosen = self._gather(newest, now)
            ahead = [min(max(gate.ahead(self.node.k, rx), -MAX_AHEAD), MAX_AHEAD) for _, _, rx in chosen[3]]
            self._realtime_step(now - t0, chosen, beats, ahead, gate.grid(self.node.k))
        self.node.events["overruns"] += gate.overruns
        self.node.events["late"] = dict(sorted(gate.late.items()))

    # --- the parts (the two loops') -------------------------------------------------------------------
    def _usable_states(self, now: float) -> dict:
        """Member -> (newest state, receipt time), each no older than state_max_age, the states queued taken in
        (hold inbox.cond)."""
        ib = self.node.inbox
        out = {}
        for r in ib.member_ids():
            if r in self.node.removed:
                continue
            got = ib.state_since_join(r)
            if got is not None and now - got[1] <= self.state_max_age:
                out[r] = got
        return out

    def _gather(self, newest: dict, now: float) -> tuple:
        """(ids, states, fresh Psi, used, applied inputs) of a step from these states (hold inbox.cond)."""
        ib = self.node.inbox
        fresh_window = self.node.timing.psi_fresh
        ids, states, fresh, used, applied = [], [], {}, [], []
        for r, (msg, rx) in newest.items():
            ids.append(r)
            states.append(np.array(msg.x))
            used.append((msg.seq, msg.t, rx))
            applied.append(msg.u)
            p = ib.newest_psi(r)
            if p is not None and now - p[1] <= fresh_window:
                fresh[r] = np.array(p[0].vertices, dtype=float)
        return ids, states, fresh, used, applied

    def _judge(self, ids: list, used: list, applied: list) -> list:
        """Judge each robot's last interval with the input it applied, or leave it out of this step's
        specialization update when it did not execute the allocator's commands (docs/method.md sec. 6);
        returns (robot, late, unjudged) for the loop's health (`_health`, once the commands are out)."""
        alloc = self.node.allocator
        skip, judged, inputs, marks = [], [], [], []
        for r, (seq, _, _), u in zip(ids, used, applied):
            prev = self.judged.get(r)
            mem = alloc.memory.get(r)
            if prev is not None:
                u_judged = judged_input(prev, seq, None if mem is None else mem.u, u)
                if u_judged is None:
                    skip.append(r)
                else:
                    judged.append(r)
                    inputs.append(u_judged)
                marks.append((r, seq == prev, u_judged is None))
            self.judged[r] = seq
        if judged:
            alloc.commit(judged, inputs)
        alloc.skip_update(skip)
        return marks

    def _health(self, t: float, marks: list) -> None:
        health = self.node.health
        for r, late, unjudged in marks:
            health.add(t, "late", r, late)
            health.add(t, "unjudged", r, unjudged)
        for line in health.crossings():
            log.warning("health: %s", line)

    def _tell_removed(self) -> None:
        """Each robot a remove_robot event took out that still sends states gets, once per state, a command
        answering it with u = 0 and `leave` (docs/protocol.md sec. 3.3): its agent stops and exits."""
        ib = self.node.inbox
        with ib.cond:
            newest = {r: ib.state_since_join(r) for r in self.node.removed if r in ib.members}
        for r, got in newest.items():
            if got is not None and self.told.get(r) != got[0].seq:
                self.told[r] = got[0].seq
                self.node.send(r, -1, (0.0, 0.0), got[0].seq, leave=True)

    def _realtime_step(
        self, t: float, chosen: tuple, beats: Heartbeater | None, ahead: list | None = None, grid: float = float("nan")
    ) -> None:
        self.node.apply_events(t)
        removed = self.node.removed
        if removed:
            self._tell_removed()
        keep = [i for i, r in enumerate(chosen[0]) if r not in removed]
        ids, states, used, applied = ([part[i] for i in keep] for part in (chosen[0], chosen[1], chosen[3], chosen[4]))
        fresh = {r: p for r, p in chosen[2].items() if r not in removed}
        ahead = None if ahead is None else [ahead[i] for i in keep]
        for gone in [r for r in list(self.node.psi_policy.mode) if r not in self.node.inbox.members]:
            self.node.psi_policy.forget(gone)
        if beats:
            beats.beat()
        if not ids:
            return
        marks = self._judge(ids, used, applied)
        self.node.solve_and_publish(self.node.k, t, ids, states, fresh, used, ahead, grid)
        self._health(t, marks)
        prev = self.node.prev
        assert prev is not None  # solve_and_publish has just set it
        self.node.monitor.update([self.node.model[r] for r in ids], states, prev[1])
        self.node.k += 1
