"""The allocator's inbox: what the zenoh callbacks deliver (membership, newest states and Psi), for its loops.

States arrive through one subscriber of robot/*/state whose direct callback, `on_state`, runs in zenoh's
receive thread and does O(1) work: an unknown key, an exact copy of a recent payload (a hash) or a key over
its budget (mrta.wire.bounds.Budget) is counted and dropped before any decode; the raw payload is queued
per robot (STATE_QUEUE, the oldest dropped and counted when full) and the main loop woken if it waits for
it. The loops decode and check the queue when they look (`take_in`), so a flood on one key fills only its
own queue (tests/allocator/test_state_flood.py). States and Psi pass mrta.wire.bounds' plausibility checks
(each failure counted under its reason), robot_info and Psi have budgets of their own, and every log line a
peer can cause is rate-limited. Membership is by instance: a robot is the one of its live liveliness tokens
(`alive/agent/<id>/<instance>`) first seen last, so a new instance takes over at once and an older one's
DELETE changes nothing. The rules: docs/protocol.md sec. 4.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict, deque
from typing import NamedTuple

from mrta.allocator.node.guests import Guests
from mrta.sim.kinds import make_model
from mrta.wire import (
    BAD_KEY,
    BAD_SHAPE,
    KINDS,
    OLD,
    OVER_BUDGET,
    UNKNOWN_ROBOT,
    DropCounter,
    Keys,
    Psi,
    RobotInfo,
    RobotState,
    is_delete,
    parse_key,
)
from mrta.wire.bounds import AHEAD_BASE, AHEAD_RATE_LOCKSTEP, Bounds, Budget, RateLog, ReplayFilter, StateTracks
from mrta.wire.session import keep_thread_state

PSI_KEPT = 8  # per robot, the Psi of its last few states (lock-step matches one by step and x)
# per robot, the states queued undecoded at most (~1 between two looks normally; beyond it the oldest go,
# counted as `state_queue_overflow`: a flood)
STATE_QUEUE = 256
# per robot, what the protocol lets it send (docs/protocol.md sec. 4.3): states at twice its period's rate (lock-step:
# as fast as steps go) after a burst of AHEAD_BASE; robot_info once a second, a few at once; Psi as states
INFO_RATE, INFO_BURST = 2.0, 4.0
INSTANCES_KEPT = 16  # per robot, the instances remembered (first seen), live or gone


class _Queued(NamedTuple):
    """A queued state as decode_sample reads a zenoh sample."""

    key_expr: str
    payload: bytes
    kind: str = "PUT"


def _payload_bytes(sample) -> bytes:
    """A sample's payload as bytes (b"" if it is none: the decoder then says why)."""
    p = getattr(sample, "payload", None)
    if hasattr(p, "to_bytes"):
        return p.to_bytes()
    return bytes(p) if isinstance(p, (bytes, bytearray, memoryview)) else b""


log = logging.getLogger("mrta.allocator")


class TeamInbox:
    """What the zenoh callbacks deliver, for the main loop: membership, newest states and Psi. Thread-safe."""

    def __init__(self, scenario, drops: DropCounter, realtime: bool = False, keys: Keys | None = None):
        self.order = list(scenario.robot_ids)
        self.kind = {r.id: r.kind for r in scenario.robots}
        self.drops = drops
        self.bounds = Bounds.from_scenario(scenario)
        self.tracks = StateTracks(self.bounds, realtime)
        self.replays = ReplayFilter()
        state_rate = 2.0 / scenario.dt if realtime else AHEAD_RATE_LOCKSTEP
        self.state_budget = Budget(state_rate, AHEAD_BASE)
        self.psi_budget = Budget(state_rate, AHEAD_BASE)
        self.info_budget = Budget(INFO_RATE, INFO_BURST)
        self.logs = RateLog(log)  # one line per reason per few seconds, never one per message
        self.clock = time.monotonic
        self.cond = threading.Condition()
        self.members: dict[str, float] = {}  # robot id -> monotonic join time of its current instance
        # robot id -> {instance: first seen} of its live tokens; the one first seen last is commanded (`current`)
        self.instances: dict[str, dict[str, float]] = {}
        # robot id -> {instance: first seen} of its last INSTANCES_KEPT instances, live or gone: an old life whose
        # token comes back (a hung process resumed, its session re-opened) keeps its place behind the newer one
        self.seen: dict[str, OrderedDict[str, float]] = {}
        self.current: dict[str, str] = {}
        self.learners: set[str] = set()
        self.states: dict[str, tuple[RobotState, float]] = {}  # rid -> (newest accepted, its receipt time)
        keys = keys if keys is not None else Keys()
        # state key -> (robot id, its queue of (payload, receipt time)): on_state appends, take_in empties
        self._queues = {keys.state(r): (r, deque(maxlen=STATE_QUEUE)) for r in self.order}
        self._queue_of = {r: (key, q) for key, (r, q) in self._queues.items()}
        self.overflow = 0  # states pushed out of a full queue before they were decoded (a flood)
        self._pinned: set = set()  # the threads on_state keeps a Python thread state on
        # which arriving states wake the loops' waits (`wait`): None, every one (lock-step, the start); else
        # only the last of these members' (the event loop: the members still without a fresh state), so at
        # 64 robots 1 wake-up a step instead of 64, and none while nobody waits (the empty set)
        self.awaiting: set | None = None
        self.awaiting_left = 0  # ...or once at most this many of them are still to come (their states taken in early)
        self.psis: dict[str, OrderedDict] = {}  # rid -> {answers: (Psi, receipt time)}, newest last
        self.joined = self.left = 0
        self._unknown_logged: set[str] = set()
        # robot id -> the model the allocator plans with: the scenario kind's, until the robot's body announces
        # its own (RobotInfo: its limits); the node reads this dict at every step
        self.models = dict(zip(scenario.robot_ids, scenario.models()))
        self.keys = keys
        self.guests = Guests(self, drops) if scenario.open else None  # robots beyond the list (docs/missions.md)

    # --- zenoh callbacks (zenoh threads) --------------------------------------------------
    def on_agent_alive(self, sample) -> None:
        try:
            info = parse_key(sample.key_expr)
        except Exception:
            self.drops.drop("alive", BAD_KEY, str(sample.key_expr)[:120])
            return
        rid, gone = info.id, is_delete(sample)
        if rid not in self.kind and self.guests is not None:  # an open team: kept until its robot_info admits it
            with self.cond:
                if rid not in self.kind:
                    self.guests.token(rid, info.instance, gone)
                    return
        if rid not in self.kind:
            self.drops.drop("alive", UNKNOWN_ROBOT, f"{rid} ({'DELETE' if gone else 'PUT'})")  # counted like a message
            if rid not in self._unknown_logged and len(self._unknown_logged) < 64:
                self._unknown_logged.add(rid)
                log.warning("robot %s is not in the scenario: ignored", rid)
            return
        with self.cond:
            self._membership(rid, info.instance, gone)
            self.cond.notify_all()

    def _membership(self, rid: str, instance: str, gone: bool) -> None:
        """A token of robot `rid`'s instance came (or went): the newest live instance is the member (hold cond).

        A new instance takes over at once (a replaced robot: its old process may hang with its token alive);
        the DELETE of an instance that is not the current one changes nothing, nor does its token coming back,
        and the old one's late states are not taken in: the track starts again from the new life's first state
        (its own random seq)."""
        lives = self.instances.setdefault(rid, {})
        if gone:
            lives.pop(instance, None)
            if self.current.get(rid) != instance:
                return  # an old life's token went away (or one never seen): the member is unchanged
            self.current.pop(rid, None)
            if lives:  # an older instance is still alive: it is the member again, from now on
                self._new_life(rid, max(lives, key=lives.get))
                return
            if self.members.pop(rid, None) is not None:
                self.left += 1
                self.logs.log(logging.INFO, f"left {rid}", "robot %s left (liveliness token gone)", rid)
            self._forget_life(rid)
            return
        if instance in lives:
            return  # a PUT again (history): nothing new
        seen = self.seen.setdefault(rid, OrderedDict())
        lives[instance] = seen.setdefault(instance, self.clock())
        while len(seen) > INSTANCES_KEPT:
            seen.popitem(last=False)
        current = self.current.get(rid)
        if current is not None and lives[current] >= lives[instance]:
            # an older life's token back: live again (the member should the current one go), not the member
            self.logs.log(logging.INFO, f"back {rid}", "robot %s: an older instance %s is back: ignored", rid, instance)
            return
        joined = rid not in self.members
        self._new_life(rid, instance)
        if joined:
            self.joined += 1
            self.logs.log(logging.INFO, f"joined {rid}", "robot %s joined", rid)
        else:
            self.logs.log(logging.INFO, f"replaced {rid}", "robot %s: a new instance %s takes over", rid, instance)

    def _new_life(self, rid: str, instance: str) -> None:
        self.current[rid] = instance
        self.members[rid] = self.clock()
        self._forget_life(rid)

    def _forget_life(self, rid: str) -> None:
        self.states.pop(rid, None)
        self._queue_of[rid][1].clear()  # its last life's
        self.psis.pop(rid, None)
        self.tracks.forget(rid)  # its next life counts from a new random seq

    def on_learner_alive(self, sample) -> None:
        try:
            name = parse_key(sample.key_expr).id
        except Exception:
            return
        with self.cond:
            if str(sample.kind).endswith("DELETE"):
                self.learners.discard(name)
                self.logs.log(logging.WARNING, "learner gone", "learner %s gone", name)
            else:
                self.learners.add(name)
                self.logs.log(logging.INFO, "learner alive", "learner %s alive", name)
            self.cond.notify_all()

    def on_state(self, sample) -> None:
        """zenoh's receive thread (a direct callback): queue the raw state, decoded later by `take_in`. O(1)."""
        keep_thread_state(self._pinned)
        key = str(sample.key_expr)
        got = self._queues.get(key)
        if got is None:
            self.drops.drop("state", UNKNOWN_ROBOT, key[:120])
            return
        rid, q = got
        payload = b"" if is_delete(sample) else self._replayed(sample, "state")
        if payload is None:
            return
        # beyond its rate: dropped before it is decoded. After the replay check: a flood of copies of a genuine
        # state (anyone's, where no ACL holds the key) then spends none of the robot's budget
        now = self.clock()
        if not self.state_budget.allow(rid, now):
            self.drops.drop("state", OVER_BUDGET, rid)
            return
        if len(q) == q.maxlen:
            self.overflow += 1
        q.append((payload, now))  # deque's append and popleft are atomic: no lock
        waited = self.awaiting
        if waited is None or rid in waited:
            with self.cond:
                waited = self.awaiting
                if waited is None or (rid in waited and (waited.discard(rid) or len(waited) <= self.awaiting_left)):
                    self.cond.notify_all()

    def take_in(self, rid: str | None = None) -> None:
        """Decode and check the states queued for `rid` (None: every robot), oldest first (hold self.cond).

        Each is checked as on arrival (its receipt time is the track's clock) and counted under its reason if
        dropped, so what the loops see and count is what taking each in at once would have given."""
        for r in self.order if rid is None else (rid,):
            key, q = self._queue_of[r]
            for _ in range(len(q)):  # only this thread pops, so these are there (an append may push one out)
                payload, rx = q.popleft()
                if payload and self.replays.seen(key, payload):  # a copy queued before its original was taken in
                    self.drops.drop("state", OLD, "a copy of a recent payload")
                    continue
                msg = self.drops.decode_sample(
                    _Queued(key, payload), RobotState, topic="state", known_robots=self.kind, kinds=self.kind
                )
                if msg is None:
                    continue
                reason = self.tracks.check(msg, rx)
                if reason is None:
                    self.states[r] = (msg, rx)
                    self.replays.accepted(key, payload)
                else:
                    self.drops.drop("state", reason, r)

    def wait(self, timeout: float, awaited=None, left: int = 0) -> None:
        """Wait (hold self.cond) up to `timeout` s for a join or leave, or until a state has come from all but
        `left` of `awaited` (None: any state), counting those queued already (not taken in yet): at once if that
        many have come. With `left` about half of them the loop takes most states in while it waits, not all at
        once after the last (log2 N wake-ups a step instead of one)."""
        before, before_left = self.awaiting, self.awaiting_left
        if awaited is None:
            self.awaiting = None
            come = any(self.queued(r) for r in self.order)
        else:  # on_state waits for self.cond: nothing arrives between these lines and the wait
            awaited = list(awaited)
            self.awaiting, self.awaiting_left = {r for r in awaited if not self.queued(r)}, left
            come = bool(awaited) and len(self.awaiting) <= left  # nobody awaited: the timeout (or a join/leave)
        try:
            if not come:
                self.cond.wait(timeout)
        finally:
            self.awaiting, self.awaiting_left = before, before_left

    def on_info(self, sample) -> None:
        """A robot's body announces its model: plan with it from the next step (the kind must be the scenario's,
        or, in an open team, a robot not in it asks to join: Guests)."""
        if not self._within(self.info_budget, "info", sample):
            return
        if self.guests is not None:
            parts = str(sample.key_expr).rsplit("/", 2)
            if len(parts) == 3 and parts[-1] == "info" and parts[-2] not in self.kind:
                self.guests.on_info(sample, parts[-2])
                return
        msg = self.drops.decode_sample(sample, RobotInfo, topic="info", known_robots=self.kind, kinds=self.kind)
        if msg is None:
            return
        model = make_model(msg.kind, dict(zip(msg.params, msg.values)))  # valid: RobotInfo checked it
        if model != self.models.get(msg.robot):
            self.models[msg.robot] = model  # one dict assignment: the step reads the old model or the new one
            with self.cond:
                self.tracks.set_speed(msg.robot, self.bounds.model_speed(model))
            self.logs.log(logging.INFO, f"body {msg.robot}", "%s announces its body: %s", msg.robot, model)

    def _within(self, budget: Budget, topic: str, sample) -> bool:
        """False (the sample dropped, counted) when its robot's key is over its budget; a key that names no robot
        of the scenario is left to the decoder (it counts it under its own reason)."""
        key = str(sample.key_expr)
        parts = key.rsplit("/", 2)
        rid = parts[-1] if topic == "psi" else parts[-2] if len(parts) == 3 else None
        if rid not in self.kind:
            return True
        if budget.allow(rid, self.clock()):
            return True
        self.drops.drop(topic, OVER_BUDGET, rid)
        return False

    def _replayed(self, sample, topic: str) -> bytes | None:
        """The payload, or None after dropping it as old: a copy of one accepted recently on its key."""
        payload = _payload_bytes(sample)
        if payload and self.replays.seen(str(sample.key_expr), payload):
            self.drops.drop(topic, OLD, "a copy of a recent payload")
            return None
        return payload

    def on_psi(self, sample) -> None:
        if not self._within(self.psi_budget, "psi", sample):
            return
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
                        kept[msg.answers] = (msg, self.clock())
                        self.replays.accepted(str(sample.key_expr), payload)
                        while len(kept) > PSI_KEPT:
                            kept.popitem(last=False)
                    self.cond.notify_all()
        if reason is not None:
            self.drops.drop("psi", reason, msg.robot)

    def admit(self, rid: str, kind: str, model, tokens: dict) -> None:
        """Robot `rid` (not in the scenario) is one of the team from now on, its `tokens` taken as just come
        (hold self.cond). Its queue first: on_state finds it by the key, and the loops by `order`."""
        q: deque = deque(maxlen=STATE_QUEUE)
        key = self.keys.state(rid)
        self._queue_of[rid] = (key, q)
        self._queues[key] = (rid, q)
        self.models[rid] = model
        self.kind[rid] = kind
        self.tracks.set_speed(rid, self.bounds.model_speed(model))
        self.order.append(rid)
        for instance in sorted(tokens, key=tokens.get):
            self._membership(rid, instance, False)
        self.cond.notify_all()

    # --- queries (hold self.cond) ---------------------------------------------------------
    def queued(self, rid: str) -> int:
        """How many of the robot's states wait to be taken in."""
        return len(self._queue_of[rid][1])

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
        """The newest state received after the robot's token appeared (older ones may be a past life's), its
        queued states taken in first."""
        self.take_in(rid)
        got = self.states.get(rid)
        if got is None or rid not in self.members or got[1] < self.members[rid]:
            return None
        return got
