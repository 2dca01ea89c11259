"""The robot's own safety filter: every command's input passes it before the body gets it, whoever sent it.

`RobotGuard(u, x)` runs mrta.sim.robot_filter.create_robot_filter (plain floats, an exact closed-form QP)
with the scenario's safety parameters on the robot's state and the other robots it hears: a command that
would collide or leave the arena is corrected at the robot, and one that satisfies the team filter's rows
(what the allocator sends) comes back unchanged, bit for bit. The rules, which docs/protocol.md sec. 4.2
states for any implementation: in lock-step it hears every robot's state key; in real time only the cell
keys near its output point (`near_radius`, re-subscribing after HOP, old cells kept SETUP longer), one
ring per cell so a flood on one cell evicts no other cell's states; per key it decodes only the newest
sample, and not that of a robot that cannot be within the row radius (`row_radius`: beyond it no input
inside the box can violate the pair's rows (on the output points and on the body centres), so the answer is the one decoding everything would give,
tests/agents/test_guard.py), yet every robot at least every FAR_REFRESH s. States come through zenoh ring
channels, never a callback: a flood costs this process nothing, the newest states win. A decoded state
is checked (mrta.wire.bounds) and kept OTHERS_MAX_AGE s; drops are counted (`state_dropped` in the stats).
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

from mrta.agents.cells import cell_of, cells_within
from mrta.agents.clear import clear_test
from mrta.agents.reach import PAIR_RADIUS, PDOT_CAP, point_speed, row_radius
from mrta.config.guests import MAX_GUESTS
from mrta.sim.filter_rows import FilterRows
from mrta.sim.kinds import ROBOT_KINDS
from mrta.sim.robot_filter import create_robot_filter
from mrta.wire import BAD_KEY, OUT_OF_RANGE, DropCounter, RobotState, WireError, is_delete, parse_key
from mrta.wire.bounds import ARENA_MARGIN, TRACK_TIMEOUT, Bounds, StateTracks
from mrta.wire.codec import decode_state

OTHERS_MAX_AGE = 1.0  # s: a robot not heard for this long is not taken into account (gone, or starved by a flood)
# States buffered between two drains (the agent drains every period: a 64-robot team's period twice over). Each
# sample queued holds on to the zenoh receive buffer it arrived in, so a full ring costs RING of them
# (docs/performance.md sec. 2).
RING = 128
FAR_REFRESH = 0.5  # s: a robot out of the pair radius is decoded at least this often (< TRACK_TIMEOUT, OTHERS_MAX_AGE)
STALE_SLACK = 0.1  # s added to a state's age: the skipped newer state may have been measured this much later
assert FAR_REFRESH < min(TRACK_TIMEOUT, OTHERS_MAX_AGE)
# Neighbourhood delivery (real time; module doc): a subscription takes up to SETUP to reach the router (assumed:
# 3 periods at 30 Hz, well above what was measured, docs/performance.md sec. 2; the old cells stay subscribed that
# long), the guard re-subscribes once its output point is HOP from its cells' centre, and each cell's ring holds
# CELL_RING samples (a cell of 0.25 m holds ~4 robots).
SETUP = 0.1  # s
HOP = 0.1  # m
CELL_RING = 16


def _capped(v: tuple, cap: float) -> tuple:
    """v scaled down to length cap (direction kept) if longer."""
    size = math.hypot(v[0], v[1])
    return v if size <= cap else (v[0] * cap / size, v[1] * cap / size)


class _Held(NamedTuple):
    """A sample's key, kind and payload bytes, copied out of zenoh's receive buffer (decoded like a sample)."""

    key_expr: str
    kind: str
    payload: bytes


class RobotGuard:
    """Callable `guard(u, x) -> u_safe` for mrta.agents.node.Agent, fed by `offer(RobotState)` or `poll(x)`."""

    def __init__(self, robot_id: str, scenario, realtime: bool, drops: DropCounter | None = None, clock=time.monotonic):
        self.id = robot_id
        self.kinds = {r.id: r.kind for r in scenario.robots}
        # an open team (docs/missions.md sec. 4): up to this many robots not in the scenario are heard too (their
        # kind from their first valid state), as the allocator admits them; a closed team's guard hears none
        self.guest_slots = MAX_GUESTS if getattr(scenario, "open", False) else 0
        self.model = ROBOT_KINDS[self.kinds[robot_id]]()
        self.models = {k: cls() for k, cls in ROBOT_KINDS.items()}
        regions = scenario.world_regions()
        self.speed = {k: point_speed(m, regions) for k, m in self.models.items()}
        self.cspeed = {k: point_speed(m, regions, "centre_map") for k, m in self.models.items()}
        options = scenario.safety_options()
        self.filter = create_robot_filter(pair_radius=PAIR_RADIUS, **options)
        # tried first: True only where the filter would return the command itself (agents/clear.py), cheaper
        self.clear = clear_test(FilterRows(pair_radius=PAIR_RADIUS, **options), self.model, self.models)
        self.row_radius = row_radius(
            self.model, self.models, (self.speed, self.cspeed), options["safety_radius"], options["barrier_gain"]
        )
        self.realtime = realtime  # skipping states out of reach needs motion bounded by wall time: real time only
        # real time: the cells within near_radius of the cells' centre are subscribed (module doc)
        self.near_radius = (
            self.row_radius + HOP + SETUP * (self.speed[self.model.kind] + PDOT_CAP * max(self.speed.values()))
        )
        bounds = Bounds.from_scenario(scenario)
        self.tracks = StateTracks(bounds, realtime)
        # where a believed robot's output point can be: the arena grown by the bounds' margin (a state's position
        # beyond it is dropped) and the farthest output point from a position; no cell beyond it is subscribed
        a = bounds.arena
        grow = ARENA_MARGIN + max(math.hypot(*m.point(m.pose_state(0.0, 0.0, 0.0))) for m in self.models.values())
        self.near_box = (a.x_min - grow, a.x_max + grow, a.y_min - grow, a.y_max + grow)
        self.drops = drops if drops is not None else DropCounter()
        self.clock = clock
        self.others: dict[str, tuple[RobotState, float, tuple]] = {}  # id -> (state, receipt time, output point)
        self.corrected = self.stopped = 0
        self.cleared = 0  # commands the clear test passed (the filter's rows not built)
        self.clipped = 0  # commands beyond the robot's limits, clipped to them before the filter
        self.decoded = self.skipped = 0  # states decoded, and newest states not decoded (out of reach)
        self.received = self.resubscribed = 0  # samples taken from the rings; re-subscriptions to cells
        self._sub: Any = None  # lock-step: the ring of every robot's state key
        self._session: Any = None  # real time: where the cells are subscribed and this robot's copy put
        self._keys: Any = None
        self._cells: dict[tuple[int, int], Any] = {}  # cell -> its subscriber (a ring): the cells near this robot
        self._retiring: dict[tuple[int, int], tuple[Any, float]] = {}  # cell -> (its subscriber, when it is undeclared)
        self._rings: list[tuple[Any, int]] | None = None  # [(try_recv, ring size)] of the rings above (drain)
        self._centre: tuple[float, ...] | None = None  # the output point the cells were chosen around
        self._near_pub: tuple[tuple[int, int], Any] | None = None  # (cell, publisher of its copy on that cell's key)
        self._own_key, self._own_tail = None, "/" + robot_id  # own samples (a cell's ring has them too): skipped
        self._robot_of: dict[str, str | None] = {}  # state key -> robot id (None: not a robot of the scenario)
        self._pending: dict[str, tuple] = {}  # state key -> (its newest sample's kind, bytes, time taken in)

    # --- inputs -----------------------------------------------------------------------------
    def subscribe(self, session, keys) -> None:
        """Lock-step: every robot's state key. Real time: the cells near this robot, from its first put_near on
        (the agent calls it after each state put)."""
        self._own_key = keys.state(self.id)
        self._robot_of = {keys.state(rid): rid for rid in self.kinds}
        if self.realtime:
            self._session, self._keys = session, keys
            return
        import zenoh

        self._sub = session.declare_subscriber(keys.all_states, zenoh.handlers.RingChannel(RING))
        self._rings = None

    def put_near(self, x, payload: bytes) -> None:
        """Real time (else nothing): put this robot's state at x (its encoded `payload`, just put on its state
        key) on the key of its output point's cell, and keep the cells near that point subscribed."""
        if self._session is None:
            return
        p = self.model.point(x)
        cell = cell_of(p)
        if self._near_pub is None or self._near_pub[0] != cell:
            import zenoh

            from mrta.wire.session import put_options

            if self._near_pub is not None:
                self._near_pub[1].undeclare()
            self._near_pub = (
                cell,
                self._session.declare_publisher(  # not to its own rings: no local delivery
                    self._keys.near(self.id, cell),
                    allowed_destination=zenoh.Locality.REMOTE,
                    **put_options("state", False),
                ),
            )
        self._near_pub[1].put(payload)
        self.follow(p, self.clock())

    def follow(self, p: tuple, now: float) -> None:
        """Subscribe the cells within near_radius of output point p once p is HOP from the last centre (and at
        the first call); a cell left is undeclared SETUP later (the new ones may not be routed before)."""
        for cell, (sub, until) in list(self._retiring.items()) if self._retiring else ():
            if now >= until:
                sub.undeclare()
                del self._retiring[cell]
                self._rings = None
        c = self._centre
        if c is not None and math.hypot(p[0] - c[0], p[1] - c[1]) <= HOP:
            return
        import zenoh

        self._centre, self.resubscribed, self._rings = p, self.resubscribed + 1, None
        want = cells_within(p, self.near_radius, box=self.near_box)
        for cell in [k for k in self._cells if k not in want]:
            self._retiring[cell] = (self._cells.pop(cell), now + SETUP)
        for cell in sorted(want - self._cells.keys()):
            back = self._retiring.pop(cell, None)
            self._cells[cell] = (
                back[0]
                if back is not None
                else self._session.declare_subscriber(self._keys.near_cell(cell), zenoh.handlers.RingChannel(CELL_RING))
            )

    def drain(self) -> None:
        """Empty the ring (at most RING samples), keeping per key the newest sample's bytes and the time it was
        taken in, undecoded: cheap enough for every period (the agent drains in periods without a command), and
        a copy, so no sample holds on to zenoh's receive buffer. Beyond RING keys, a sample is decoded at once."""
        rings = self._rings
        if rings is None:  # made once per change of the subscriptions, not every period (~30 rings)
            rings = [(s.try_recv, CELL_RING) for s in (*self._cells.values(), *(s for s, _ in self._retiring.values()))]
            if self._sub is not None:
                rings.append((self._sub.try_recv, RING))
            self._rings = rings
        now, own, tail, pending = self.clock(), self._own_key, self._own_tail, self._pending
        for recv, size in rings:
            for _ in range(size):
                sample = recv()
                if sample is None:
                    break
                self.received += 1
                key = str(sample.key_expr)
                if key == own or key.endswith(tail):  # its own state key, or its own copy on a cell key
                    continue
                payload = sample.payload
                payload = payload.to_bytes() if hasattr(payload, "to_bytes") else payload
                if key in pending or len(pending) < RING:
                    pending[key] = (sample.kind, payload, now)  # a _Held only if it is decoded (~1 in 8 at 64)
                else:
                    self.on_sample(_Held(key, str(sample.kind), payload), now)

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
        for key, (kind, payload, rx) in pending.items():
            rid = self._robot_of.get(key) if key in self._robot_of else self._near_robot(key)
            if p is not None and rid is not None and self._out_of_reach(rid, p, now):
                self.skipped += 1
                continue
            self.on_sample(_Held(key, str(kind), payload), rx)

    def _out_of_reach(self, rid: str, p: tuple, now: float) -> bool:
        known = self.others.get(rid)
        if known is None:
            return False
        msg, rx, q = known
        age = now - rx
        if age >= FAR_REFRESH:
            return False
        reach = self.speed[msg.kind] * (age + STALE_SLACK)
        return math.hypot(p[0] - q[0], p[1] - q[1]) - reach > self.row_radius

    def _near_robot(self, key: str) -> str | None:
        """The robot a cell key names (remembered if it is one of the team's: a bounded number of keys, those of
        the cells this guard subscribes to), else None."""
        try:
            info = parse_key(key)
        except ValueError:
            return None
        rid = info.id if info.topic == "near" and info.id in self.kinds else None
        if rid is not None:
            self._robot_of[key] = rid
        return rid

    def on_sample(self, sample, now: float | None = None) -> None:
        """Decode a sample (or a _Held copy) taken in at monotonic time `now` (default now) and offer it. A state
        on a cell key must come from the robot the key names (as on its state key) and lie in that cell."""
        self.decoded += 1
        if self.guest_slots or is_delete(sample):
            known = None if self.guest_slots else self.kinds
            msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=known, kinds=self.kinds)
        else:  # a closed team: decode_state, decode's answer for less (every neighbour's, every period)
            try:
                msg = decode_state(sample.payload, str(sample.key_expr), self.kinds)
            except WireError as e:
                self.drops.drop("state", e.reason, e.detail)
                return
        if not isinstance(msg, RobotState):  # None: dropped and counted
            return
        guest = msg.robot not in self.kinds  # open, a slot left: a robot beyond the list, of the kind it says
        if guest:
            self.kinds[msg.robot] = msg.kind
        cell = parse_key(sample.key_expr).cell  # a cell key's (the key parsed and checked by the decode)
        p = self.models[msg.kind].point(msg.x)
        if cell is not None and cell != cell_of(p):
            self.drops.drop("state", BAD_KEY, f"{msg.robot}: a state outside the cell its key names")
            ok = False
        else:
            ok = self.offer(msg, now, p)
        if guest and ok:
            self.guest_slots -= 1  # a slot spent only on a state the checks accepted
        elif guest:
            del self.kinds[msg.robot]

    def offer(self, msg: RobotState, now: float | None = None, p: tuple | None = None) -> bool:
        """Keep `msg` (received at `now`; p: its output point, if known) if it passes the checks."""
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
        self.others[msg.robot] = (msg, now, self.models[msg.kind].point(msg.x) if p is None else p)
        return True

    # --- the filter ---------------------------------------------------------------------------
    def neighbours(self, now: float, p: tuple | None = None) -> list:
        """(model, x, output-point velocity capped at PDOT_CAP x its top speed) of every robot heard within
        OTHERS_MAX_AGE; with p (this robot's output point) only those within the row radius of it: the
        others' rows cannot be violated, so the filter answers the same without them, cheaper (a 64-robot
        team's guard passes ~6 robots, not 63)."""
        out = []
        heard = [
            (rid, msg)
            for rid, (msg, rx, q) in self.others.items()
            if now - rx <= OTHERS_MAX_AGE and (p is None or math.hypot(p[0] - q[0], p[1] - q[1]) <= self.row_radius)
        ]
        for _rid, msg in sorted(heard):  # in id order: the filter's answer does not depend on arrival order
            m = self.models[msg.kind]
            v, vc = m.point_velocity(msg.x, msg.xdot), m.centre_velocity(msg.x, msg.xdot)
            out.append(
                (m, msg.x, _capped(v, PDOT_CAP * self.speed[msg.kind]), _capped(vc, PDOT_CAP * self.cspeed[msg.kind]))
            )
        return out

    def __call__(self, u, x):
        self.poll(x)
        lim = self.model.input_limits
        if not (abs(u[0]) <= lim[0] and abs(u[1]) <= lim[1]):  # checked before any arithmetic (decoded: finite)
            self.clipped += 1
            u = (min(max(u[0], -lim[0]), lim[0]), min(max(u[1], -lim[1]), lim[1]))
        others = self.neighbours(self.clock(), self.model.point(x))
        if self.clear(x, u, others):
            self.cleared += 1
            return u
        safe, info = self.filter(self.model, x, u, others)
        if info["corrected"]:
            self.corrected += 1
            self.stopped += info["status"] != "ok"
        return safe

    def stats(self) -> dict:
        return {
            "corrected": self.corrected,
            "stopped": self.stopped,
            "clipped": self.clipped,
            "cleared": self.cleared,
            "states_decoded": self.decoded,
            "states_skipped": self.skipped,
            "states_received": self.received,
            "near_cells": len(self._cells),
            "resubscribed": self.resubscribed,
            "state_dropped": {f"{t}/{r}": n for (t, r), n in sorted(self.drops.snapshot().items())},
        }
