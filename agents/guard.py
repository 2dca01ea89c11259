"""The robot's own safety filter: every command's input passes it before the body gets it, whoever sent it.

`RobotGuard(u, x)` runs sim.safety.create_robot_filter with the scenario's safety
parameters (the allocator's radius and gain, the walls robust to the regions'
disturbance bound) on the robot's state and the other robots it hears on
mrta/<team>/robot/*/state: a command that would collide or leave the arena is
corrected at the robot, and one that satisfies the team filter's rows (what the
allocator sends) comes back unchanged, bit for bit (docs/protocol.md sec. 3.9).

The states come through a zenoh ring channel that the agent drains when it needs
them (`poll`), never through a callback: a flood on any state key is absorbed by
the ring inside zenoh and costs this process nothing; the newest states win.
Each one is decoded, checked (mrta.wire.bounds: outside the arena, old,
implausible) and, if good, kept for OTHERS_MAX_AGE seconds; drops are counted in
the guard's own DropCounter (reported in the agent's stats as `state_dropped`).
"""
from __future__ import annotations

import time

import numpy as np

from mrta.wire import OUT_OF_RANGE, DropCounter, RobotState
from mrta.wire.bounds import Bounds, StateTracks
from sim.robots import ROBOT_KINDS
from sim.safety import create_robot_filter

OTHERS_MAX_AGE = 1.0  # s: a robot not heard for this long is not taken into account (gone, or starved by a flood)
RING = 256  # states buffered between two polls (a period of a 32-robot team, several times over)


class RobotGuard:
    """Callable `guard(u, x) -> u_safe` for agents.agent.Agent, fed by `offer(RobotState)` or `poll()`."""

    def __init__(self, robot_id: str, scenario, realtime: bool, drops: DropCounter | None = None,
                 clock=time.monotonic):
        self.id = robot_id
        self.kinds = {r.id: r.kind for r in scenario.robots}
        self.model = ROBOT_KINDS[self.kinds[robot_id]]()
        self.models = {k: cls() for k, cls in ROBOT_KINDS.items()}
        self.filter = create_robot_filter(**scenario.safety_options())
        self.tracks = StateTracks(Bounds.from_scenario(scenario), realtime)
        self.drops = drops if drops is not None else DropCounter()
        self.clock = clock
        self.others: dict[str, tuple[RobotState, float]] = {}
        self.corrected = self.stopped = 0
        self._sub = None

    # --- inputs -----------------------------------------------------------------------------
    def subscribe(self, session, keys) -> None:
        import zenoh

        self._sub = session.declare_subscriber(keys.all_states, zenoh.handlers.RingChannel(RING))
        self._own_key = keys.state(self.id)

    def poll(self) -> None:
        """Take in what the ring holds (at most RING samples)."""
        if self._sub is None:
            return
        for _ in range(RING):
            sample = self._sub.try_recv()
            if sample is None:
                return
            if str(sample.key_expr) != self._own_key:
                self.on_sample(sample)

    def on_sample(self, sample) -> None:
        msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kinds, kinds=self.kinds)
        if msg is not None:
            self.offer(msg)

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
        self.others[msg.robot] = (msg, now)
        return True

    # --- the filter ---------------------------------------------------------------------------
    def neighbours(self, now: float) -> list:
        """(model, x, output-point velocity) of every robot heard within OTHERS_MAX_AGE."""
        out = []
        for rid, (msg, rx) in sorted(self.others.items()):
            if now - rx > OTHERS_MAX_AGE:
                continue
            m = self.models[msg.kind]
            x = np.array(msg.x, dtype=float)
            out.append((m, x, m.output_jacobian(x) @ np.array(msg.xdot, dtype=float)))
        return out

    def __call__(self, u: np.ndarray, x: np.ndarray) -> np.ndarray:
        self.poll()
        safe, info = self.filter(self.model, x, u, self.neighbours(self.clock()))
        if info["corrected"]:
            self.corrected += 1
            self.stopped += info["status"] != "ok"
        return safe

    def stats(self) -> dict:
        return {"corrected": self.corrected, "stopped": self.stopped,
                "state_dropped": {f"{t}/{r}": n for (t, r), n in sorted(self.drops.snapshot().items())}}
