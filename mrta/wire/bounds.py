"""Plausibility of well-formed messages: states a robot cannot have reached, Psi beyond d_max.

A message that decodes (mrta.wire) can still be impossible. Receivers run it
through these checks before using it and drop it under its own reason
(docs/protocol.md sec. 4.1):

- `outside_arena`: a robot_state whose position lies outside the arena by more
  than ARENA_MARGIN (the boundary filter keeps real robots inside);
- `old`: a robot_state whose seq is not above the last one accepted from that
  robot (a duplicate, a replay, a reordered copy);
- `implausible`: a robot_state whose seq is far ahead of the last accepted
  (more than AHEAD_BASE, plus 2/dt states per second since it in real time,
  AHEAD_RATE_LOCKSTEP in lock-step), or whose
  position moved further than the robot can go in the states between:
  (v_max + disturbance bound) * dt per state, plus REACH_MARGIN;
- `beyond_d_max`: a psi with a vertex component beyond the scenario's d_max
  (the learner clips every vertex to it).

`ReplayFilter` drops exact copies of a recently accepted payload on the same key
(`old`) before they are decoded: a replayed or flooded copy costs a hash, not a decode.

A robot's track (its last accepted state) starts with the first state seen,
is forgotten when the robot's liveliness token goes away (a new life counts
from a new random seq), and re-anchors on any in-arena state once nothing was
accepted for TRACK_TIMEOUT seconds, so a forged state that won the race for
the first place holds the track for at most that long. Pure data, no numpy:
no zenoh, no clocks of its own (the caller passes `now`).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mrta.sim.dynamics import Arena
from mrta.sim.robots import ROBOT_KINDS
from mrta.wire import BEYOND_D_MAX, IMPLAUSIBLE, OLD, OUTSIDE_ARENA, Psi, RobotState

ARENA_MARGIN = 0.1  # m: a state this far outside the arena is still believed (sensing, a push at a wall)
REACH_MARGIN = 0.02  # m on top of the reach per state (rounding, a late sensor reading)
REACH_SLACK = 1.1  # x the speed bound
AHEAD_BASE = 16  # states a seq may jump at any time (losses, a re-publication burst)
# states per second of receiver time a seq may advance beyond that: a real-time robot publishes
# 1/dt; a lock-step one once per step, and lock-step runs as fast as the allocator solves
AHEAD_RATE_LOCKSTEP = 1000.0
SEQ_BEHIND = 1024  # a psi may answer a state this many states older than the newest accepted
TRACK_TIMEOUT = 1.0  # s without an accepted state: the next in-arena state re-anchors the track


@dataclass(frozen=True)
class Bounds:
    """What the scenario says a robot can do: the arena, top speed per kind, the disturbance bound, d_max."""

    dt: float
    d_max: float
    speed: dict[str, float]  # kind -> top speed of the state's position (m/s), disturbance included
    arena: Arena = field(default_factory=Arena)

    @classmethod
    def from_scenario(cls, scenario: Any) -> Bounds:  # a mrta.config Scenario (a layer above)
        from mrta.sim.dynamics import disturbance_bound

        regions = scenario.world_regions()
        speed = {}
        for kind, model_cls in ROBOT_KINDS.items():
            u_max = model_cls().input_limits
            # a unicycle's centre moves at |v|; a single integrator's at |(vx, vy)|
            top = float(u_max[0]) if kind == "unicycle" else math.hypot(*u_max)
            speed[kind] = top + disturbance_bound(regions, kind)
        return cls(scenario.dt, float(scenario.learner.d_max), speed)

    def outside(self, x: Sequence[float]) -> bool:
        a, m = self.arena, ARENA_MARGIN
        return not (a.x_min - m <= x[0] <= a.x_max + m and a.y_min - m <= x[1] <= a.y_max + m)

    def reach(self, kind: str, states: int) -> float:
        """The furthest (m) a robot of `kind` can move over `states` published states."""
        return REACH_SLACK * self.speed[kind] * self.dt * states + REACH_MARGIN

    def psi_reason(self, msg: Psi) -> str | None:
        """BEYOND_D_MAX if a vertex leaves the cube |d|_inf <= d_max, else None."""
        cap = self.d_max * (1.0 + 1e-12)
        if any(abs(v) > cap for row in msg.vertices for v in row):
            return BEYOND_D_MAX
        return None


class StateTracks:
    """Per robot, the last accepted state; `check` says why a new one cannot be true (or None and keeps it).

    Not thread-safe: call it under the receiver's lock.
    """

    def __init__(self, bounds: Bounds, realtime: bool):
        self.bounds = bounds
        self.rate = 2.0 / bounds.dt if realtime else AHEAD_RATE_LOCKSTEP
        self._last: dict[str, tuple[int, float, float, float]] = {}  # rid -> (seq, x, y, receipt time)

    def check(self, msg: RobotState, now: float) -> str | None:
        b = self.bounds
        if b.outside(msg.x):
            return OUTSIDE_ARENA
        last = self._last.get(msg.robot)
        if last is not None and now - last[3] <= TRACK_TIMEOUT:
            seq, x, y, t = last
            if msg.seq <= seq:
                return OLD
            n = msg.seq - seq
            if n > AHEAD_BASE + self.rate * (now - t):
                return IMPLAUSIBLE
            if math.hypot(msg.x[0] - x, msg.x[1] - y) > b.reach(msg.kind, n):
                return IMPLAUSIBLE
        self._last[msg.robot] = (msg.seq, float(msg.x[0]), float(msg.x[1]), now)
        return None

    def answers_reason(self, robot: str, answers: int) -> str | None:
        """IMPLAUSIBLE for a psi (or command) naming a seq far from the robot's last accepted state."""
        last = self._last.get(robot)
        if last is not None and not last[0] - SEQ_BEHIND <= answers <= last[0] + AHEAD_BASE:
            return IMPLAUSIBLE
        return None

    def forget(self, robot: str) -> None:
        self._last.pop(robot, None)


class ReplayFilter:
    """Exact copies of one of the last `per_key` payloads accepted on a key: a replay, dropped before decoding.

    Every genuine robot_state differs from the ones before (its seq), so a copy is never one;
    only accepted payloads are remembered, so junk is always decoded and counted under its own
    reason. Thread-safe (zenoh may call back on several threads); at most `max_keys` keys.
    """

    def __init__(self, per_key: int = 64, max_keys: int = 4096):
        self.per_key, self.max_keys = per_key, max_keys
        self._lock = threading.Lock()
        self._seen: dict[str, tuple[deque[int], set[int]]] = {}  # key -> the payloads' hashes, oldest first

    def seen(self, key: str, payload: bytes) -> bool:
        got = self._seen.get(key)
        return got is not None and hash(payload) in got[1]

    def accepted(self, key: str, payload: bytes) -> None:
        h = hash(payload)
        with self._lock:
            got = self._seen.get(key)
            if got is None:
                if len(self._seen) >= self.max_keys:
                    self._seen.clear()
                got = self._seen[key] = (deque(), set())
            order, hashes = got
            if h not in hashes:
                order.append(h)
                hashes.add(h)
                if len(order) > self.per_key:
                    hashes.discard(order.popleft())
