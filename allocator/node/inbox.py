"""The allocator's inbox: what the zenoh callbacks deliver (membership, newest states and Psi), for its loops.

States and Psi pass the plausibility checks of mrta.wire.bounds first (outside
the arena, old, implausible jumps or seqs, Psi beyond d_max: each dropped and
counted under its reason), so a forged copy of a genuine message with its
counters pushed up, or a state the robot cannot have reached, never replaces
what the robot really sent.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict

from mrta.wire import (
    BAD_KEY, BAD_SHAPE, KINDS, OLD, UNKNOWN_ROBOT, DropCounter, Psi, RobotInfo, RobotState, is_delete, parse_key,
)
from mrta.wire.bounds import Bounds, ReplayFilter, StateTracks
from sim.kinds import make_model

PSI_KEPT = 8  # per robot, the Psi of its last few states (lock-step matches one by step and x)


def _payload_bytes(sample) -> bytes:
    """A sample's payload as bytes (b"" if it is none: the decoder then says why)."""
    p = getattr(sample, "payload", None)
    if hasattr(p, "to_bytes"):
        return p.to_bytes()
    return bytes(p) if isinstance(p, (bytes, bytearray, memoryview)) else b""

log = logging.getLogger("mrta.allocator")


class TeamInbox:
    """What the zenoh callbacks deliver, for the main loop: membership, newest states and Psi. Thread-safe."""

    def __init__(self, scenario, drops: DropCounter, realtime: bool = False):
        self.order = list(scenario.robot_ids)
        self.kind = {r.id: r.kind for r in scenario.robots}
        self.drops = drops
        self.bounds = Bounds.from_scenario(scenario)
        self.tracks = StateTracks(self.bounds, realtime)
        self.replays = ReplayFilter()
        self.cond = threading.Condition()
        self.members: dict[str, float] = {}  # robot id -> monotonic join time
        self.learners: set[str] = set()
        self.states: dict[str, tuple[RobotState, float]] = {}
        # the event loop's wait (allocator/node/realtime.py): the members still without a fresh state; a state
        # wakes the loop only when it is the last of them (None: every accepted state wakes every waiter). At 64
        # robots that is 1 wake-up a step instead of 64, each of which re-read the whole team under the lock.
        self.awaiting: set | None = None
        self.psis: dict[str, OrderedDict] = {}  # rid -> {answers: (Psi, receipt time)}, newest last
        self.joined = self.left = 0
        self._unknown_logged: set[str] = set()
        # robot id -> the model the allocator plans with: the scenario kind's, until the robot's body announces
        # its own (RobotInfo: its limits); the node reads this dict at every step
        self.models = dict(zip(scenario.robot_ids, scenario.models()))

    # --- zenoh callbacks (zenoh threads) --------------------------------------------------
    def on_agent_alive(self, sample) -> None:
        try:
            info = parse_key(sample.key_expr)
        except Exception:  # noqa: BLE001 - a bad key is dropped, never raised into zenoh
            self.drops.drop("alive", BAD_KEY, str(sample.key_expr)[:120])
            return
        rid, gone = info.id, is_delete(sample)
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
                self.tracks.forget(rid)  # its next life counts from a new random seq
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
        payload = self._replayed(sample, "state")
        if payload is None:
            return
        msg = self.drops.decode_sample(sample, RobotState, topic="state", known_robots=self.kind, kinds=self.kind)
        if msg is None:
            return
        with self.cond:
            now = time.monotonic()
            reason = self.tracks.check(msg, now)
            if reason is None:
                self.states[msg.robot] = (msg, now)
                self.replays.accepted(str(sample.key_expr), payload)
                waited = self.awaiting
                if waited is None or (msg.robot in waited and (waited.discard(msg.robot) or not waited)):
                    self.cond.notify_all()
        if reason is not None:
            self.drops.drop("state", reason, msg.robot)

    def on_info(self, sample) -> None:
        """A robot's body announces its model: plan with it from the next step (the kind must be the scenario's)."""
        msg = self.drops.decode_sample(sample, RobotInfo, topic="info", known_robots=self.kind, kinds=self.kind)
        if msg is None:
            return
        model = make_model(msg.kind, dict(zip(msg.params, msg.values)))  # valid: RobotInfo checked it
        if model != self.models.get(msg.robot):
            self.models[msg.robot] = model  # one dict assignment: the step reads the old model or the new one
            log.info("%s announces its body: %s", msg.robot, model)

    def _replayed(self, sample, topic: str) -> bytes | None:
        """The payload, or None after dropping it as old: a copy of one accepted recently on its key."""
        payload = _payload_bytes(sample)
        if payload and self.replays.seen(str(sample.key_expr), payload):
            self.drops.drop(topic, OLD, "a copy of a recent payload")
            return None
        return payload

    def on_psi(self, sample) -> None:
        payload = self._replayed(sample, "psi")
        if payload is None:
            return
        msg = self.drops.decode_sample(sample, Psi, topic="psi", known_robots=self.kind)
        if msg is None:
            return
        if len(msg.x) != KINDS[self.kind[msg.robot]]:
            self.drops.drop("psi", BAD_SHAPE, f"{msg.robot}: x of length {len(msg.x)}")
            return
        reason = self.bounds.psi_reason(msg)
        if reason is None:
            with self.cond:
                reason = self.tracks.answers_reason(msg.robot, msg.answers)
                if reason is None:
                    kept = self.psis.setdefault(msg.robot, OrderedDict())
                    if msg.answers not in kept:  # the first Psi of a state stands (a copy comes later)
                        kept[msg.answers] = (msg, time.monotonic())
                        self.replays.accepted(str(sample.key_expr), payload)
                        while len(kept) > PSI_KEPT:
                            kept.popitem(last=False)
                    self.cond.notify_all()
        if reason is not None:
            self.drops.drop("psi", reason, msg.robot)

    # --- queries (hold self.cond) ---------------------------------------------------------
    def member_ids(self) -> list:
        return [r for r in self.order if r in self.members]

    def newest_psi(self, rid: str) -> tuple[Psi, float] | None:
        kept = self.psis.get(rid)
        return next(reversed(kept.values())) if kept else None

    def psi_for(self, rid: str, state: RobotState) -> Psi | None:
        """The Psi evaluated at this state (same step and x: any of its re-publications), or None."""
        for msg, _ in reversed((self.psis.get(rid) or {}).values()):
            if msg.step == state.step and msg.x == state.x:
                return msg
        return None

    def state_since_join(self, rid: str) -> tuple[RobotState, float] | None:
        """The newest state received after the robot's token appeared (older ones may be a past life's)."""
        got = self.states.get(rid)
        if got is None or rid not in self.members or got[1] < self.members[rid]:
            return None
        return got
