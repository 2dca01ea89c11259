"""The allocator's inbox against its own team's members (authenticated peers), lock-step with an injected clock.

- membership by instance: a hung r4 (its token alive, its states stopped) replaced by a new r4 process is
  commanded from the new one's states within a second of allocator steps, and stays commanded after the old
  token's DELETE arrives (before: "robot r4 left" and 0 commands for the rest of the run);
- per-peer budgets: a robot flooding its own state, info or Psi key gets at most its budget through, the rest
  dropped before decoding and counted once each; the others' states are all taken in;
- logs: an alternating robot_info flood writes a line per few seconds, not one per message (97,130 INFO lines
  before).
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from mrta.allocator.node.inbox import INFO_BURST, INFO_RATE, INSTANCES_KEPT, TeamInbox
from mrta.allocator.node.node import AllocatorNode
from mrta.allocator.node.realtime import RealtimeLoop
from mrta.config import load_scenario
from mrta.wire import Command, DropCounter, Keys, RobotInfo, RobotState, decode, encode
from mrta.wire.bounds import AHEAD_BASE, LOG_EVERY

SC = load_scenario("exp1")
KEYS = Keys("default")
DT = SC.dt


class Clock:
    def __init__(self, t=1000.0):
        self.t = t

    def __call__(self):
        return self.t


class Sample:
    def __init__(self, key, payload=b"", kind="SampleKind.PUT"):
        self.key_expr, self.payload, self.kind = key, payload, kind


class Publisher:
    def __init__(self, key, sent):
        self.key, self.sent = key, sent

    def put(self, payload):
        self.sent.append((self.key, payload))


class Session:
    """What AllocatorNode needs of a zenoh session to publish: every put recorded as (key, payload)."""

    def __init__(self):
        self.sent = []

    def declare_publisher(self, key, **_):
        return Publisher(str(key), self.sent)


def _state(rid, seq, t, x=None):
    i = SC.robot_ids.index(rid)
    x = tuple(float(v) for v in SC.initial_states()[i]) if x is None else x
    return Sample(KEYS.state(rid), encode(RobotState(rid, -1, seq, t, SC.robots[i].kind, x, (0.0,) * 3, (0.0, 0.0))))


def _alive(rid, instance, gone=False):
    return Sample(f"mrta/default/alive/agent/{rid}/{instance}", kind="SampleKind.DELETE" if gone else "SampleKind.PUT")


def _node(clock):
    session = Session()
    node = AllocatorNode(session, SC, "baseline", 0, "default", True, 10_000, threading.Event())
    node.inbox.clock = clock
    return node, session


def _step(node, clock) -> dict:
    """One real-time step at the clock's time, as the free schedule takes it: {robot: the seq its command answers}."""
    sent = len(node.session.sent)
    loop = RealtimeLoop(node, "free", 0.5)
    with node.inbox.cond:
        newest = loop._usable_states(clock())
        chosen = loop._gather(newest, clock())
    loop._realtime_step(clock(), chosen, None)
    cmds = [decode(p, Command) for k, p in node.session.sent[sent:] if k.endswith("/cmd")]
    return {c.robot: c.answers for c in cmds}


def test_a_hung_robot_replaced_by_a_new_instance_is_commanded_within_a_second_and_stays_so():
    clock = Clock()
    node, _ = _node(clock)
    ib = node.inbox
    for rid in SC.robot_ids:
        ib.on_agent_alive(_alive(rid, "a" * 16))
    seq = dict.fromkeys(SC.robot_ids, 100)
    new_seq, new_from, commanded_new, deleted_at = 7_000_000, None, None, None
    for k in range(190):
        clock.t += DT
        for rid in SC.robot_ids:
            if rid == "r4" and k >= 30:
                continue  # the old r4 hangs (SIGSTOP): its token stays, its states stop
            seq[rid] += 1
            ib.on_state(_state(rid, seq[rid], clock.t))
        if k == 60:  # a new r4 process: its token and, from now on, its states
            ib.on_agent_alive(_alive("r4", "b" * 16))
            new_from = k
        if new_from is not None:
            new_seq += 1
            ib.on_state(_state("r4", new_seq, clock.t))
        if k == 150:  # the old token's DELETE, ~3 s later (the zenoh lease)
            ib.on_agent_alive(_alive("r4", "a" * 16, gone=True))
            deleted_at = k
        answered = _step(node, clock)
        if new_from is not None and answered.get("r4", -1) > 7_000_000:
            commanded_new = k if commanded_new is None else commanded_new
            assert answered["r4"] == new_seq  # the new life's newest state
        if deleted_at is not None:
            assert answered.get("r4") == new_seq, k  # still a member after the old DELETE
    assert commanded_new is not None and commanded_new - new_from <= round(1.0 / DT)
    assert ib.members.keys() == set(SC.robot_ids) and ib.left == 0
    ib.on_agent_alive(_alive("r4", "b" * 16, gone=True))  # the new one's own DELETE: now it left
    assert "r4" not in ib.members and ib.left == 1


def test_the_old_instances_late_states_are_not_taken_in():
    clock = Clock()
    ib = TeamInbox(SC, DropCounter(), realtime=True)
    ib.clock = clock
    ib.on_agent_alive(_alive("r1", "a" * 16))
    ib.on_state(_state("r1", 500, clock.t))
    clock.t += 0.5
    ib.on_agent_alive(_alive("r1", "b" * 16))  # replaced
    clock.t += DT
    ib.on_state(_state("r1", 9_000, clock.t))  # the new life
    clock.t += DT
    ib.on_state(_state("r1", 501, clock.t))  # the old process wakes up and sends one more
    with ib.cond:
        assert ib.state_since_join("r1")[0].seq == 9_000
    assert ib.drops.count("state", "old") == 1


def test_an_old_instance_whose_token_comes_back_does_not_take_over_again():
    """The hung r4 resumed after its lease ran out: its session re-opens and declares its token again (a PUT after
    its DELETE). The new r4 stays the member; the old one is only a fallback should the new one go."""
    clock = Clock()
    ib = TeamInbox(SC, DropCounter(), realtime=True)
    ib.clock = clock
    old, new = "a" * 16, "b" * 16
    ib.on_agent_alive(_alive("r4", old))
    clock.t += 1.0
    ib.on_agent_alive(_alive("r4", new))  # replaced
    clock.t += 3.0
    ib.on_agent_alive(_alive("r4", old, gone=True))  # the old lease ran out
    clock.t += 1.0
    ib.on_agent_alive(_alive("r4", old))  # ... and the old process is back
    assert ib.current["r4"] == new and ib.left == 0 and ib.joined == 1
    ib.on_state(_state("r4", 9_000, clock.t))  # the new life's state is the one taken in
    with ib.cond:
        assert ib.state_since_join("r4")[0].seq == 9_000
    ib.on_agent_alive(_alive("r4", new, gone=True))  # the new one goes: the old one, live, is the member again
    assert ib.current["r4"] == old and "r4" in ib.members and ib.left == 0
    ib.on_agent_alive(_alive("r4", old, gone=True))
    assert "r4" not in ib.members and ib.left == 1


def test_instances_remembered_per_robot_are_bounded():
    ib = TeamInbox(SC, DropCounter(), realtime=True)
    for k in range(5 * INSTANCES_KEPT):
        ib.on_agent_alive(_alive("r1", f"{k:016x}"))
        ib.on_agent_alive(_alive("r1", f"{k:016x}", gone=True))
    assert len(ib.seen["r1"]) == INSTANCES_KEPT and ib.instances["r1"] == {}


def test_a_robot_flooding_its_own_keys_gets_its_budget_through_and_the_others_all_theirs():
    clock = Clock()
    drops = DropCounter()
    ib = TeamInbox(SC, drops, realtime=True)
    ib.clock = clock
    for rid in SC.robot_ids:
        ib.on_agent_alive(_alive(rid, "a" * 16))
    seq = dict.fromkeys(SC.robot_ids, 100)
    taken = dict.fromkeys(SC.robot_ids, 0)
    for _ in range(90):  # 3 s; r3 floods 600 states a period (20k/s)
        clock.t += DT
        for rid in SC.robot_ids:
            for _ in range(600 if rid == "r3" else 1):
                seq[rid] += 1
                ib.on_state(_state(rid, seq[rid], clock.t))
        with ib.cond:
            for rid in SC.robot_ids:
                before = ib.states.get(rid)
                ib.take_in(rid)
                taken[rid] += ib.states.get(rid) is not before
    flooded = 90 * 600
    budget = AHEAD_BASE + 2.0 / DT * 90 * DT
    assert drops.count("state", "over_budget") >= flooded - budget - 1
    assert ib.overflow == 0  # nothing of it reached the queue beyond the budget
    assert all(taken[r] == 90 for r in SC.robot_ids if r != "r3")  # every other state, every period
    n_info = 0
    for k in range(600):  # an info flood: 200 a second for 3 s
        clock.t += 0.005
        ib.on_info(_info("r2", v_max=0.1 if k % 2 else 0.15))
        n_info += 1
    assert drops.count("info", "over_budget") >= n_info - (INFO_BURST + INFO_RATE * 3.0) - 1


def _info(rid, **params):
    return Sample(KEYS.info(rid), encode(RobotInfo(rid, "unicycle", tuple(params), tuple(params.values()))))


def test_an_info_flood_writes_a_line_per_few_seconds_not_one_per_message(caplog):
    clock = Clock()
    ib = TeamInbox(SC, DropCounter(), realtime=True)
    ib.clock = ib.logs.clock = clock
    ib.info_budget.rate = ib.info_budget.burst = 1e9  # even with no budget at all
    with caplog.at_level(logging.INFO, logger="mrta.allocator"):
        for k in range(20_000):  # 100 s at 200/s, alternating models: every one a change
            clock.t += 0.005
            ib.on_info(_info("r2", v_max=0.1 if k % 2 else 0.15))
    lines = [r for r in caplog.records if "announces its body" in r.getMessage()]
    assert len(lines) <= 100.0 / LOG_EVERY + 1
    assert "more like it" in lines[-1].getMessage()
    assert np.isclose(ib.models["r2"].v_max, 0.1)  # the newest announcement holds
