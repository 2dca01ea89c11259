"""Plausibility of well-formed messages: states a robot cannot have reached, Psi beyond d_max.

A message that decodes (mrta.wire) can still be impossible. Receivers run it through these checks before
using it and drop it under its own reason: `outside_arena` (beyond ARENA_MARGIN), `old` (a seq not above
the last accepted one), `implausible` (a seq far ahead, or a position further than the robot can go: per
state, and in real time against time on the receiver's clock), `beyond_d_max` (a Psi vertex beyond the
scenario's d_max). The rules and their constants, for any implementation: docs/protocol.md sec. 4.1.
A robot's track (its last accepted state) starts with the first state seen, is forgotten with its
liveliness token, and starts again from a state whose seq cannot continue it after TRACK_TIMEOUT s of
silence. `ReplayFilter` drops exact copies of a recently accepted payload before they are decoded;
`Budget` holds each peer's key to the rate the protocol allows (a token bucket: the excess is dropped
before it is decoded); `RateLog` writes at most one line per reason per few seconds, with a count.
Pure data, no numpy: no zenoh, no clocks of its own (the caller passes `now`).
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

from mrta.sim.dynamics import Arena
from mrta.sim.kinds import RobotModel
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
TRACK_TIMEOUT = 1.0  # s without an accepted state: the next state's seq re-anchors the track
# a track: (seq, x, y, receipt time, sender's t, date on the receiver's clock, credit m)
Track = tuple[int, float, float, float, float, float, float]
LAG_MAX = 1.0  # s: real time, a state is dated at most this long before its receipt (a batch held up that long)


def position_speed(model: RobotModel) -> float:
    """The top speed (m/s) of the state's position under the model's input limits."""
    u_max = model.input_limits
    # a unicycle's centre moves at |v|; a single integrator's at |(vx, vy)|
    return float(u_max[0]) if model.kind == "unicycle" else float(math.hypot(*u_max))


@dataclass(frozen=True)
class Bounds:
    """What the scenario says a robot can do: the arena, top speed per kind, the disturbance bound, d_max."""

    dt: float
    d_max: float
    speed: dict[str, float]  # kind -> top speed of the state's position (m/s), disturbance included
    arena: Arena = field(default_factory=Arena)
    disturbance: dict[str, float] = field(default_factory=dict)  # kind -> the scenario's disturbance bound (m/s)
    capacity: dict[str, float] = field(default_factory=dict)  # robot -> its battery's capacity (J), if it has one

    @classmethod
    def from_scenario(cls, scenario: Any) -> Bounds:  # a mrta.config Scenario (a layer above)
        from mrta.sim.dynamics import disturbance_bound

        regions = scenario.world_regions()
        dist = {kind: disturbance_bound(regions, kind) for kind in ROBOT_KINDS}
        speed = {kind: position_speed(model_cls()) + dist[kind] for kind, model_cls in ROBOT_KINDS.items()}
        capacity = {r.id: r.battery.capacity for r in scenario.robots if r.battery is not None}
        return cls(scenario.dt, float(scenario.learner.d_max), speed, disturbance=dist, capacity=capacity)

    def charge_implausible(self, msg: RobotState) -> bool:
        """A charge from a robot without a battery, or above its capacity (docs/protocol.md sec. 4.1)."""
        if msg.charge is None:
            return False
        cap = self.capacity.get(msg.robot)
        return cap is None or msg.charge > cap * (1.0 + 1e-9)

    def model_speed(self, model: RobotModel) -> float:
        """The top speed (m/s) of a robot with this model's own limits, the disturbance included."""
        return position_speed(model) + self.disturbance.get(model.kind, 0.0)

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
        self.realtime = realtime
        self.rate = 2.0 / bounds.dt if realtime else AHEAD_RATE_LOCKSTEP
        # rid -> (seq, x, y, receipt time, sender's t, date on the receiver's clock, credit m): the last accepted
        self._last: dict[str, Track] = {}
        self._speed: dict[str, float] = {}  # rid -> its own top speed (m/s), where it announced one

    def speed(self, robot: str, kind: str) -> float:
        return self._speed.get(robot, self.bounds.speed[kind])

    def set_speed(self, robot: str, speed: float) -> None:
        """The robot's top speed (m/s, disturbance included) from its announced model, instead of its kind's."""
        self._speed[robot] = float(speed)

    def check(self, msg: RobotState, now: float) -> str | None:
        b = self.bounds
        if b.outside(msg.x):
            return OUTSIDE_ARENA
        if b.charge_implausible(msg):
            return IMPLAUSIBLE
        last = self._last.get(msg.robot)
        speed = REACH_SLACK * self.speed(msg.robot, msg.kind)
        cap = speed * b.dt + REACH_MARGIN  # the credit a track holds at most: one period's reach
        date, credit = now - LAG_MAX, cap  # a first state may have been sent up to LAG_MAX before its receipt
        if last is not None and now - last[3] > TRACK_TIMEOUT and not self._continues(last, msg.seq, now):
            last = None  # a new life after silence (a restarted robot: its own random seq): anchored anew
        if last is not None:
            seq, x, y, rx, t, d, held = last
            moved = math.hypot(msg.x[0] - x, msg.x[1] - y)
            if now - rx <= TRACK_TIMEOUT:
                if msg.seq <= seq:
                    return OLD
                n = msg.seq - seq
                if n > AHEAD_BASE + self.rate * (now - rx):
                    return IMPLAUSIBLE
                if moved > speed * b.dt * n + REACH_MARGIN:
                    return IMPLAUSIBLE
            if self.realtime:  # no further than the time between the two dates on the receiver's clock allows
                date = max(d, min(now, max(now - LAG_MAX, d + max(msg.t - t, 0.0))))
                allowed = held + speed * (date - d)
                if not moved <= allowed:
                    return IMPLAUSIBLE
                credit = min(cap, allowed - moved)
        self._last[msg.robot] = (msg.seq, float(msg.x[0]), float(msg.x[1]), now, float(msg.t), date, credit)
        return None

    def _continues(self, last: Track, seq: int, now: float) -> bool:
        """Whether `seq` can be the same life's, after the last accepted one (its counter's reach since)."""
        return bool(last[0] < seq <= last[0] + AHEAD_BASE + self.rate * (now - last[3]))

    def answers_reason(self, robot: str, answers: int) -> str | None:
        """IMPLAUSIBLE for a psi (or command) naming a seq far from the robot's last accepted state."""
        last = self._last.get(robot)
        if last is not None and not last[0] - SEQ_BEHIND <= answers <= last[0] + AHEAD_BASE:
            return IMPLAUSIBLE
        return None

    def forget(self, robot: str) -> None:
        self._last.pop(robot, None)


class Budget:
    """Per key, a token bucket on the receiver's clock: `allow(key, now)` is False for a message beyond `rate` per
    second (after a burst of `burst`), which the caller drops before decoding it. O(1), no lock: one receive
    thread calls it per key (a lost update under a race admits one message more, never one fewer)."""

    def __init__(self, rate: float, burst: float) -> None:
        self.rate, self.burst = float(rate), float(burst)
        self._tokens: dict[str, list[float]] = {}  # key -> [tokens, time of the last refill]

    def allow(self, key: str, now: float) -> bool:
        got = self._tokens.get(key)
        if got is None:
            got = self._tokens[key] = [self.burst, now]
        tokens = min(self.burst, got[0] + (now - got[1]) * self.rate)
        got[1] = now
        if tokens < 1.0:
            got[0] = tokens
            return False
        got[0] = tokens - 1.0
        return True

    def forget(self, key: str) -> None:
        self._tokens.pop(key, None)


LOG_EVERY = 5.0  # s: RateLog's least interval between two lines of one reason


class ReasonGate:
    """The one home of "once per reason per `every` s": `admit(reason)` is None while that reason was let through
    less than `every` s ago (the call is counted), else how many it held back since. Thread-safe; `clock`
    is injectable. RateLog (explicit reasons) and the nodes' stderr handler (mrta.wire.process) use it."""

    def __init__(self, every: float = LOG_EVERY, clock: Callable[[], float] | None = None) -> None:
        import time

        self.every = float(every)
        self.clock = clock if clock is not None else time.monotonic
        self._lock = threading.Lock()
        self._last: dict[Hashable, list[float]] = {}  # reason -> [time let through, calls held back since]

    def admit(self, reason: Hashable) -> int | None:
        now = self.clock()
        with self._lock:
            got = self._last.get(reason)
            if got is not None and now - got[0] < self.every:
                got[1] += 1
                return None
            self._last[reason] = [now, 0]
            return int(got[1]) if got is not None else 0


class RateLog:
    """At most one log line per reason per `every` s, saying how many were held back since the last one: a flood
    of anything writes a line every few seconds, never one per message. Thread-safe; `clock` is injectable."""

    def __init__(
        self, logger: logging.Logger, every: float = LOG_EVERY, clock: Callable[[], float] | None = None
    ) -> None:
        self.logger, self.every = logger, float(every)
        self._gate = ReasonGate(every, clock)

    @property
    def clock(self) -> Callable[[], float]:
        """The gate's clock (replaceable: tests and benchmarks step it)."""
        return self._gate.clock

    @clock.setter
    def clock(self, clock: Callable[[], float]) -> None:
        self._gate.clock = clock

    def log(self, level: int, reason: str, fmt: str, *args: object) -> bool:
        """Log `fmt % args` at `level` unless `reason` was logged less than `every` s ago (then count it)."""
        held = self._gate.admit(reason)
        if held is None:
            return False
        if held:
            fmt, args = fmt + " (and %d more like it in %.0f s)", (*args, held, self.every)
        self.logger.log(level, fmt, *args)
        return True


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
