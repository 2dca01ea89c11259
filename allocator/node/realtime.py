"""The real-time loops: a step every dt on the wall clock, each from every member's newest state.

Two schedules (`mrta allocator --realtime --schedule event|free`):
- event (the default): steps on a grid of period dt, each starting as soon as every live member has sent
  a fresh state since the previous step, at the latest a deadline after its grid point (the rule:
  allocator/node/event_gate.py); each command tells its robot how long before the grid point its state
  came (`ahead`), so agents can align their clocks to arrive just before it (agents/phase.py);
- free: steps at every grid point from whatever states are in, so a state waits up to a period.

A mixin of AllocatorNode (allocator/node/node.py).
"""

from __future__ import annotations

import time

import numpy as np

from mrta.allocator.node.defaults import EVENT_DEADLINE
from mrta.allocator.node.event_gate import EventGate
from mrta.wire import MAX_AHEAD
from mrta.wire.process import Heartbeater


class RealtimeLoop:
    # --- real time ---------------------------------------------------------------------------------
    def run_realtime(self, beats: Heartbeater | None = None) -> None:
        with self.inbox.cond:
            self.inbox.awaiting = set()  # no state wakes the loop but in its waits (TeamInbox.wait)
        if self.schedule == "event":
            self._run_event(beats)
        else:
            self._run_free(beats)
        if self._prev is not None:  # the run is over: stop the robots now, not after their watchdogs
            ib = self.inbox
            with ib.cond:
                last = {r: ib.states[r][0].seq for r in self._prev[0] if r in ib.states}
            for r, seq in last.items():
                self._send(r, -1, (0.0, 0.0), seq)

    def _run_free(self, beats: Heartbeater | None) -> None:
        t0 = time.monotonic()
        nxt = t0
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
            with self.inbox.cond:
                newest = self._usable_states(now)
                chosen = self._gather(newest, now)
            self._realtime_step(now - t0, chosen, beats, grid=nxt)

    def _run_event(self, beats: Heartbeater | None) -> None:
        ib = self.inbox
        t0 = time.monotonic()
        gate = self.gate = EventGate(self.dt, t0 + self.dt, EVENT_DEADLINE * self.dt)
        while self.k < self.n_steps and not self.stop.is_set():
            delay = gate.grid(self.k) - time.monotonic()
            if delay > 0:  # before the grid point nothing can start: sleep, not woken by every state
                self.stop.wait(delay)
            with ib.cond:
                while not self.stop.is_set():
                    now = time.monotonic()
                    newest = self._usable_states(now)
                    if not newest:  # nobody to step: wait a period for a state, then beat and start again
                        ib.wait(self.dt)
                        now = time.monotonic()
                        newest = self._usable_states(now)
                        if not newest:
                            gate.restart(self.k, now)
                            break
                    seqs = {r: got[0].seq for r, got in newest.items()}
                    until = gate.wait(self.k, now, seqs)
                    if until is None:
                        break
                    ib.wait(until - now, gate.stale(seqs))  # woken by the last of their states (or a join/leave)
                if self.stop.is_set():
                    break
                gate.start({r: got[0].seq for r, got in newest.items()})
                chosen = self._gather(newest, now)
            ahead = [min(max(gate.ahead(self.k, rx), -MAX_AHEAD), MAX_AHEAD) for _, _, rx in chosen[3]]
            self._realtime_step(now - t0, chosen, beats, ahead, gate.grid(self.k))
        self.events["overruns"] += gate.overruns
        self.events["late"] = dict(sorted(gate.late.items()))

    # --- the parts (the two loops') -------------------------------------------------------------------
    def _usable_states(self, now: float) -> dict:
        """Member -> (newest state, receipt time), each no older than state_max_age, the states queued taken in
        (hold inbox.cond)."""
        ib = self.inbox
        out = {}
        for r in ib.member_ids():
            got = ib.state_since_join(r)
            if got is not None and now - got[1] <= self.state_max_age:
                out[r] = got
        return out

    def _gather(self, newest: dict, now: float) -> tuple:
        """(ids, states, fresh Psi, used) of a step from these states (hold inbox.cond)."""
        ib = self.inbox
        fresh_window = max(3 * self.dt, 0.1)
        ids, states, fresh, used = [], [], {}, []
        for r, (msg, rx) in newest.items():
            ids.append(r)
            states.append(np.array(msg.x))
            used.append((msg.seq, msg.t, rx))
            p = ib.newest_psi(r)
            if p is not None and now - p[1] <= fresh_window:
                fresh[r] = np.array(p[0].vertices, dtype=float)
        return ids, states, fresh, used

    def _realtime_step(
        self, t: float, chosen: tuple, beats: Heartbeater | None, ahead: list | None = None, grid: float = float("nan")
    ) -> None:
        ids, states, fresh, used = chosen
        for gone in [r for r in list(self.psi_policy.mode) if r not in self.inbox.members]:
            self.psi_policy.forget(gone)
        if beats:
            beats.beat()
        if not ids:
            return
        self._solve_and_publish(self.k, t, ids, states, fresh, used, ahead, grid)
        self.monitor.update([self.model[r] for r in ids], states, self._prev[1])
        self.k += 1
