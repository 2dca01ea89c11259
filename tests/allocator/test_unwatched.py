"""The allocator's allocation and specializations in real time: put while a subscriber matches, not otherwise
(an unwatched put costs its encoding and the router's forwarding every period); lock-step puts them always."""

from __future__ import annotations

import threading

from mrta.allocator.node.node import AllocatorNode
from mrta.allocator.node.realtime import RealtimeLoop
from mrta.config import load_scenario
from mrta.wire import Allocation, Command, Keys, RobotState, Specializations, decode, encode

SC = load_scenario("exp1")
KEYS = Keys("default")


class Sample:
    def __init__(self, key, payload=b"", kind="SampleKind.PUT"):
        self.key_expr, self.payload, self.kind = key, payload, kind


class Matching:
    def __init__(self):
        self.matching = False


class Publisher:
    """A zenoh publisher's put and matching status (whether a subscriber matches its key)."""

    def __init__(self, key, sent):
        self.key, self.sent, self.matching_status = key, sent, Matching()

    def put(self, payload):
        self.sent.append((self.key, payload))


class Session:
    def __init__(self):
        self.sent, self.pubs = [], {}

    def declare_publisher(self, key, **_):
        self.pubs[str(key)] = Publisher(str(key), self.sent)
        return self.pubs[str(key)]

    def put(self, key, payload, **_):
        self.sent.append((str(key), payload))


def _realtime_node():
    node = AllocatorNode(Session(), SC, "baseline", 0, "default", True, 10_000, threading.Event())
    t = 1000.0
    node.inbox.clock = lambda: t
    for rid in SC.robot_ids:
        node.inbox.on_agent_alive(Sample(f"mrta/default/alive/agent/{rid}/{'a' * 16}"))
    return node


def _step(node, seq: int) -> dict:
    """One real-time step from fresh states: {"cmd": commands, "allocation": [...], "specialization": [...]}."""
    for i, (rid, x) in enumerate(zip(SC.robot_ids, SC.initial_states())):
        msg = RobotState(rid, -1, seq, 1000.0, SC.robots[i].kind, tuple(map(float, x)), (0.0,) * len(x), (0.0, 0.0))
        node.inbox.on_state(Sample(KEYS.state(rid), encode(msg)))
    before = len(node.session.sent)
    loop = RealtimeLoop(node, "free", 10.0)
    with node.inbox.cond:
        chosen = loop._gather(loop._usable_states(1000.0), 1000.0)
    loop._realtime_step(seq * SC.dt, chosen, None)
    out: dict = {"cmd": [], "allocation": [], "specialization": []}
    for key, payload in node.session.sent[before:]:
        for name, cls in (("cmd", Command), ("allocation", Allocation), ("specialization", Specializations)):
            if key.endswith("/" + name):
                out[name].append(decode(payload, cls))
    return out


def test_unwatched_allocation_and_specializations_are_not_put_and_the_commands_still_are():
    node = _realtime_node()
    got = _step(node, 100)
    assert sorted(c.robot for c in got["cmd"]) == sorted(SC.robot_ids)
    assert got["allocation"] == [] and got["specialization"] == []


def test_each_goes_out_from_the_step_its_subscriber_matches():
    node = _realtime_node()
    node.session.pubs[KEYS.allocation].matching_status.matching = True
    got = _step(node, 100)
    assert [list(a.robots) for a in got["allocation"]] == [list(SC.robot_ids)] and got["specialization"] == []
    node.session.pubs[KEYS.specialization].matching_status.matching = True
    got = _step(node, 101)
    assert len(got["allocation"]) == 1 and len(got["specialization"]) == 1
    assert list(got["specialization"][0].robots) == list(SC.robot_ids)
    node.session.pubs[KEYS.allocation].matching_status.matching = False
    got = _step(node, 102)
    assert got["allocation"] == [] and len(got["specialization"]) == 1


def test_lock_step_puts_them_whether_or_not_a_subscriber_matches():
    node = AllocatorNode(Session(), SC, "baseline", 0, "default", False, 10, threading.Event())
    assert node._watched(node.session.pubs[KEYS.allocation]) and node._watched(node.session.pubs[KEYS.specialization])
