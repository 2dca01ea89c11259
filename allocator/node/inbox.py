"""The allocator's inbox: what the zenoh callbacks deliver (membership, newest states and Psi), for its loops."""
from __future__ import annotations

import logging
import threading
import time

from mrta.wire import BAD_KEY, BAD_SHAPE, KINDS, UNKNOWN_ROBOT, DropCounter, Psi, RobotState, parse_key

log = logging.getLogger("mrta.allocator")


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
        msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kind, kinds=self.kind)
        if msg is None:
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
