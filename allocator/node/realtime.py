"""The real-time loop: a fixed rate of 1/dt on the wall clock, each step from every member's newest state.

A mixin of AllocatorNode (allocator/node/node.py).
"""
from __future__ import annotations

import time

import numpy as np

from mrta.wire.process import Heartbeater


class RealtimeLoop:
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
                ids, states, fresh, used = [], [], {}, []
                for r in ib.member_ids():
                    got = ib.state_since_join(r)
                    if got is None or now - got[1] > self.state_max_age:
                        continue
                    ids.append(r)
                    states.append(np.array(got[0].x))
                    used.append((got[0].seq, got[0].t, got[1]))
                    p = ib.newest_psi(r)
                    if p is not None and now - p[1] <= fresh_window:
                        fresh[r] = np.array(p[0].vertices, dtype=float)
            for gone in [r for r in list(self.psi_policy.mode) if r not in ib.members]:
                self.psi_policy.forget(gone)
            if beats:
                beats.beat()
            if not ids:
                continue
            t = now - t0
            self._solve_and_publish(self.k, t, ids, states, fresh, used)
            self.monitor.update([self.model[r] for r in ids], states, self._prev[1])
            self.k += 1
        if self._prev is not None:  # the run is over: stop the robots now, not after their watchdogs
            with ib.cond:
                last = {r: ib.states[r][0].seq for r in self._prev[0] if r in ib.states}
            for r, seq in last.items():
                self._send(r, -1, (0.0, 0.0), seq)

    # --- the end ---------------------------------------------------------------------------------
