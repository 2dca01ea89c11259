"""The event schedule's gate: when real-time step k may start, and which members it steps late. Pure (no clock).

Step k has a grid point g_k = origin + k dt on the allocator's monotonic clock. It starts at the first
moment at or after g_k - early when every live member has a fresh state (another seq than the one step
k-1 used), and at the latest at g_k + deadline, stepping the members still without one from their last
state (counted as `late`). Agents that phase-align (agents/phase.py) aim their states just before g_k, so
a step starts as soon as the team's last state is in, not at the grid point: waiting for it would only add
the agents' lead to every command's latency. Never before g_k - early, so the agents' clocks cannot set
the rate: every step starts within [g_k - early, g_k + deadline], the rate is 1/dt with no drift, however
early or late the states come. A step that cannot start within a period of its grid point (the previous
one overran) moves the grid to now (counted as an overrun), rather than running a burst of steps to catch up.
"""

from __future__ import annotations

from collections import Counter


class EventGate:
    def __init__(self, dt: float, origin: float, deadline: float, early: float = 0.0):
        if not 0.0 <= deadline < dt:
            raise ValueError(f"the deadline must be in [0, dt), got {deadline} for dt {dt}")
        if not 0.0 <= early <= (dt - deadline) / 2:  # two starts at least as far apart as the window is long
            raise ValueError(f"early must be in [0, (dt - deadline) / 2], got {early} for dt {dt}")
        self.dt, self.origin, self.deadline, self.early = dt, origin, deadline, early
        self.used: dict = {}  # member -> seq of the state the previous step used
        self.late: Counter = Counter()  # member -> steps it was stepped from a state an earlier step had used
        self.overruns = 0

    def grid(self, k: int) -> float:
        return self.origin + k * self.dt

    def wait(self, k: int, now: float, newest: dict) -> float | None:
        """None: start step k now; else the time to wait until (and re-ask on every state that arrives).

        newest: live member -> seq of its newest usable state."""
        g = self.grid(k)
        if now - g > self.dt:  # a period behind its grid point: the grid moves to now
            self.restart(k, now)
            self.overruns += 1
            g = now
        if now < g - self.early:
            return g - self.early
        if now >= g + self.deadline or all(self.used.get(r) != s for r, s in newest.items()):
            return None
        return g + self.deadline

    def restart(self, k: int, now: float) -> None:
        """Step k's grid point is now (after an overrun, or a wait with no member to step)."""
        self.origin = now - k * self.dt

    def stale(self, newest: dict) -> list:
        """The members whose newest state (member -> seq) is the one the previous step used."""
        return [r for r, s in newest.items() if self.used.get(r) == s]

    def start(self, newest: dict) -> list:
        """Step starts from `newest` (member -> seq): remember what it used; returns the late members."""
        late = self.stale(newest)
        self.late.update(late)
        self.used = dict(newest)
        return late

    def ahead(self, k: int, received: float) -> float:
        """How long before step k's grid point a state received at `received` came (negative: after it)."""
        return self.grid(k) - received
