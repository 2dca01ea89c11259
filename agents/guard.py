"""The robot's own safety filter: every command's input passes it before the body gets it, whoever sent it.

`RobotGuard(u, x)` runs sim.robot_filter.create_robot_filter (plain floats, an exact
closed-form QP; sim.safety.create_robot_filter is its PIQP reference) with the
scenario's safety parameters (the allocator's radius and gain, the walls robust to the
regions' disturbance bound) on the robot's state and the other robots it hears on
mrta/<team>/robot/*/state: a command that would collide or leave the arena is
corrected at the robot, and one that satisfies the team filter's rows (what the
allocator sends) comes back unchanged, bit for bit (docs/protocol.md sec. 4.2).

The states come through a zenoh ring channel, never through a callback: a flood on
any state key is absorbed by the ring inside zenoh and costs this process nothing;
the newest states win. The agent empties it every period (`drain`: per key the newest
sample's bytes, copied, since a queued sample holds on to a zenoh receive buffer) and
takes the states in when it filters a command (`poll`). Decoding is what costs
(~30-80 us a state: a 64-robot team would cost every agent 63 decodes a period), so
`poll` decodes only what can change the filter's answer:

- per key only the newest sample (an older one is superseded before use);
- in real time, not a robot that cannot be within the filter's pair radius: one whose last decoded
  output point, moved as far as its kind can go since (top output-point speed plus
  the disturbance bound, over the state's age plus STALE_SLACK), is still beyond the
  radius from this robot. The filter gives such a robot no row with its last state,
  and would give it none with the skipped newer one either, so the answer is the one
  decoding everything would give (tests/agents/test_guard.py checks that, bit for bit).
  Such a robot is still decoded every FAR_REFRESH seconds, which keeps its plausibility
  track (mrta.wire.bounds, TRACK_TIMEOUT) and its entry here (OTHERS_MAX_AGE) alive.

A decoded state is checked (mrta.wire.bounds: outside the arena, old, implausible) and,
if good, kept for OTHERS_MAX_AGE seconds; drops are counted in the guard's own
DropCounter (reported in the agent's stats as `state_dropped`); a skipped sample is not
decoded, so not counted either.
"""
from __future__ import annotations

import math
import time
from typing import NamedTuple

from mrta.wire import OUT_OF_RANGE, DropCounter, RobotState
from mrta.wire.bounds import TRACK_TIMEOUT, Bounds, StateTracks
from sim.dynamics import disturbance_bound
from sim.kinds import ROBOT_KINDS
from sim.robot_filter import create_robot_filter

OTHERS_MAX_AGE = 1.0  # s: a robot not heard for this long is not taken into account (gone, or starved by a flood)
# States buffered between two drains (the agent drains every period: a 64-robot team's period twice over). Each
# sample queued holds on to the zenoh receive buffer it arrived in (measured ~50 KB), so a full ring costs RING x that.
RING = 128
FAR_REFRESH = 0.5  # s: a robot out of the pair radius is decoded at least this often (< TRACK_TIMEOUT, OTHERS_MAX_AGE)
STALE_SLACK = 0.1  # s added to a state's age: the skipped newer state may have been measured this much later
PAIR_RADIUS = 1.0  # m: the filter's (sim.robot_filter.create_robot_filter's default), which the skipping relies on
assert FAR_REFRESH < min(TRACK_TIMEOUT, OTHERS_MAX_AGE)


def point_speed(model, regions) -> float:
    """A bound (m/s) on how fast a robot's output point moves: sum_k |J e_k| u_max_k, plus the regions' push.

    J = dp/dx g is R(theta) diag(1, l_p) for a unicycle and I for a single integrator, so the bound does not
    depend on the state, and it holds for an Euler step too (the unicycle's centre moves v dt, its look-ahead
    point turns l_p omega dt at most); a push of size a on the input moves the point by at most |a| (J's first
    column is a unit vector for both)."""
    J, _ = model.point_map(model.pose_state(0.0, 0.0, 0.0))
    lim = model.input_limits
    return math.hypot(J[0], J[2]) * lim[0] + math.hypot(J[1], J[3]) * lim[1] + disturbance_bound(regions, model.kind)


class _Held(NamedTuple):
    """A sample's key, kind and payload bytes, copied out of zenoh's receive buffer (decoded like a sample)."""

    key_expr: str
    kind: str
    payload: bytes


class RobotGuard:
    """Callable `guard(u, x) -> u_safe` for agents.agent.Agent, fed by `offer(RobotState)` or `poll(x)`."""

    def __init__(self, robot_id: str, scenario, realtime: bool, drops: DropCounter | None = None,
                 clock=time.monotonic):
        self.id = robot_id
        self.kinds = {r.id: r.kind for r in scenario.robots}
        self.model = ROBOT_KINDS[self.kinds[robot_id]]()
        self.models = {k: cls() for k, cls in ROBOT_KINDS.items()}
        regions = scenario.world_regions()
        self.speed = {k: point_speed(m, regions) for k, m in self.models.items()}
        self.filter = create_robot_filter(pair_radius=PAIR_RADIUS, **scenario.safety_options())
        self.realtime = realtime  # skipping states out of reach needs motion bounded by wall time: real time only
        self.tracks = StateTracks(Bounds.from_scenario(scenario), realtime)
        self.drops = drops if drops is not None else DropCounter()
        self.clock = clock
        self.others: dict[str, tuple[RobotState, float, tuple]] = {}  # id -> (state, receipt time, output point)
        self.corrected = self.stopped = 0
        self.decoded = self.skipped = 0  # states decoded, and newest states not decoded (out of reach)
        self._sub = None
        self._robot_of: dict[str, str | None] = {}  # state key -> robot id (None: not a robot of the scenario)
        self._pending: dict[str, tuple] = {}  # state key -> (its newest _Held sample, time taken in), undecoded

    # --- inputs -----------------------------------------------------------------------------
    def subscribe(self, session, keys) -> None:
        import zenoh

        self._sub = session.declare_subscriber(keys.all_states, zenoh.handlers.RingChannel(RING))
        self._own_key = keys.state(self.id)
        self._robot_of = {keys.state(rid): rid for rid in self.kinds}

    def drain(self) -> None:
        """Empty the ring (at most RING samples), keeping per key the newest sample's bytes and the time it was
        taken in, undecoded: cheap enough for every period (the agent drains in periods without a command), and
        a copy, so no sample holds on to zenoh's receive buffer. Beyond RING keys, a sample is decoded at once."""
        if self._sub is None:
            return
        now = self.clock()
        for _ in range(RING):
            sample = self._sub.try_recv()
            if sample is None:
                break
            key = str(sample.key_expr)
            if key == self._own_key:
                continue
            payload = sample.payload
            held = _Held(key, str(sample.kind), payload.to_bytes() if hasattr(payload, "to_bytes") else payload)
            if key in self._pending or len(self._pending) < RING:
                self._pending[key] = (held, now)
            else:
                self.on_sample(held, now)

    def poll(self, x=None) -> None:
        """drain(), then take in the newest sample of every key, decoded unless that robot is out of reach of
        this one at state x (see the module doc; real time only: in lock-step a robot's motion is not bounded
        by the wall time; x None: decode every newest sample)."""
        self.drain()
        if not self._pending:
            return
        pending, self._pending = self._pending, {}
        now = self.clock()
        p = self.model.point(x) if x is not None and self.realtime else None
        for key, (held, rx) in pending.items():
            rid = self._robot_of.get(key)
            if p is not None and rid is not None and self._out_of_reach(rid, p, now):
                self.skipped += 1
                continue
            self.on_sample(held, rx)

    def _out_of_reach(self, rid: str, p: tuple, now: float) -> bool:
        known = self.others.get(rid)
        if known is None:
            return False
        msg, rx, q = known
        age = now - rx
        if age >= FAR_REFRESH:
            return False
        reach = self.speed[msg.kind] * (age + STALE_SLACK)
        return math.hypot(p[0] - q[0], p[1] - q[1]) - reach > PAIR_RADIUS

    def on_sample(self, sample, now: float | None = None) -> None:
        """Decode a sample (or a _Held copy) taken in at monotonic time `now` (default now) and offer it."""
        self.decoded += 1
        msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kinds, kinds=self.kinds)
        if msg is not None:
            self.offer(msg, now)

    def offer(self, msg: RobotState, now: float | None = None) -> bool:
        if msg.robot == self.id:
            return False
        if msg.kind != self.kinds[msg.robot]:
            self.drops.drop("state", OUT_OF_RANGE, f"{msg.robot}: wrong kind")
            return False
        now = self.clock() if now is None else now
        reason = self.tracks.check(msg, now)
        if reason is not None:
            self.drops.drop("state", reason, msg.robot)
            return False
        self.others[msg.robot] = (msg, now, self.models[msg.kind].point(msg.x))
        return True

    # --- the filter ---------------------------------------------------------------------------
    def neighbours(self, now: float) -> list:
        """(model, x, output-point velocity) of every robot heard within OTHERS_MAX_AGE."""
        out = []
        for rid, (msg, rx, _) in sorted(self.others.items()):
            if now - rx > OTHERS_MAX_AGE:
                continue
            m = self.models[msg.kind]
            out.append((m, msg.x, m.point_velocity(msg.x, msg.xdot)))
        return out

    def __call__(self, u, x):
        self.poll(x)
        safe, info = self.filter(self.model, x, u, self.neighbours(self.clock()))
        if info["corrected"]:
            self.corrected += 1
            self.stopped += info["status"] != "ok"
        return safe

    def stats(self) -> dict:
        return {"corrected": self.corrected, "stopped": self.stopped, "states_decoded": self.decoded,
                "states_skipped": self.skipped,
                "state_dropped": {f"{t}/{r}": n for (t, r), n in sorted(self.drops.snapshot().items())}}
