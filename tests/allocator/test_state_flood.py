"""allocator/node/inbox.py: the allocator's state subscription queues each robot's states apart (the flood
attack), and delivers each state once.

A replay flood on one robot's state key must not hold the others' states back. The allocator's callback runs
in zenoh's receive thread and only queues the raw state on its robot's key; the loops decode when they look.
The test stands in for a flood the allocator cannot keep up with: a thousand r1 samples arrive while nothing
takes them in, then a state of r2 is put after them on the same link. r2's state is delivered while none of
r1's has been decoded (no decoding stands between them), r1's key holds at most STATE_QUEUE of its samples,
the rest pushed out oldest first and counted, and once taken in, the queued copies after the first are
dropped as old and r1's next genuine state is taken in; a copy of an accepted state is dropped on arrival
(a hash), never queued. No time is measured: the waits are hang guards. Nothing is put before the router
has told the putting session that the allocator subscribes (a put before that is dropped by the router).
"""

from __future__ import annotations

import threading

import zenoh
from kit import wait_matched

from mrta.allocator.node.inbox import STATE_QUEUE
from mrta.allocator.node.node import AllocatorNode
from mrta.config import load_scenario
from mrta.wire import Keys, RobotState, encode
from mrta.wire.bounds import Budget
from mrta.wire.session import zenoh_config

HANG_GUARD = 60.0  # s before a wait fails: a hang guard, never a speed bound


def _state(sc, robot: str, seq: int) -> bytes:
    """The robot's state at its initial pose (a plausible one, whatever came before it)."""
    i = sc.robot_ids.index(robot)
    x = tuple(float(v) for v in sc.initial_states()[i])
    return encode(RobotState(robot, -1, seq, 0.0, sc.robots[i].kind, x, (0.0,) * len(x), (0.0, 0.0)))


class _Node:
    """An allocator node subscribed through `router`, every state delivery to its callback recorded (key)."""

    def __init__(self, session, sc, team: str):
        self.node = AllocatorNode(session, sc, "baseline", 0, team, True, 10, threading.Event())
        self.inbox, self.delivered, self.arrived = self.node.inbox, [], threading.Condition()
        on_state = self.inbox.on_state

        def counted(sample) -> None:
            on_state(sample)
            with self.arrived:
                self.delivered.append(str(sample.key_expr))
                self.arrived.notify_all()

        self.inbox.on_state = counted
        self.node.subscribe()

    def wait_delivered(self, key: str, n: int = 1) -> None:
        with self.arrived:
            assert self.arrived.wait_for(lambda: self.delivered.count(key) >= n, HANG_GUARD), f"{key} not delivered"


def test_a_flood_on_one_state_key_holds_no_other_robot_s_state_back(router):
    ep, _ = router
    sc = load_scenario("team4")
    keys = Keys("flood")
    with zenoh.open(zenoh_config("client", [ep])) as s, zenoh.open(zenoh_config("client", [ep])) as attacker:
        n = _Node(s, sc, "flood")
        ib = n.inbox
        # the queues are what this test is about: without the budget, which takes a flood's excess out before
        # them (tests/allocator/test_inbox_peers.py), as a flood within a lock-step budget (1000/s) would be
        ib.state_budget = Budget(1e12, 1e12)
        pub = attacker.declare_publisher(keys.state("r1"), congestion_control=zenoh.CongestionControl.BLOCK)
        r2 = attacker.declare_publisher(keys.state("r2"), congestion_control=zenoh.CongestionControl.BLOCK)
        wait_matched(pub, r2)
        flood = _state(sc, "r1", 1000)
        for _ in range(1000):
            pub.put(flood)
        r2.put(_state(sc, "r2", 7))  # behind the flood on the same link
        n.wait_delivered(keys.state("r2"))
        flooded = n.delivered.count(keys.state("r1"))
        with ib.cond:
            assert ib.states == {} and ib.drops.count() == 0  # r2 came in with none of r1's decoded
            assert ib.queued("r1") == min(flooded, STATE_QUEUE) and ib.overflow == flooded - ib.queued("r1")
            assert ib.queued("r2") == 1
            ib.take_in()
            assert ib.states["r2"][0].seq == 7 and ib.states["r1"][0].seq == 1000
            assert ib.drops.count("state", "old") == ib.drops.count() == min(flooded, STATE_QUEUE) - 1
        for _ in range(10):
            pub.put(flood)  # copies of the state taken in: dropped on arrival
        pub.put(_state(sc, "r1", 1001))  # r1's next genuine state, after the flood
        n.wait_delivered(keys.state("r1"), flooded + 11)
        with ib.cond:
            assert ib.queued("r1") == 1 and ib.drops.count("state", "old") == min(flooded, STATE_QUEUE) - 1 + 10
            ib.take_in()
            assert ib.states["r1"][0].seq == 1001


def test_a_state_on_an_unknown_robot_s_key_is_counted_undecoded_and_each_state_delivered_once(router):
    ep, _ = router
    sc = load_scenario("team4")
    keys = Keys("strangers")
    with zenoh.open(zenoh_config("client", [ep])) as s, zenoh.open(zenoh_config("client", [ep])) as other:
        n = _Node(s, sc, "strangers")
        ib = n.inbox
        opts = dict(congestion_control=zenoh.CongestionControl.BLOCK)
        pubs = [other.declare_publisher(keys.state(r), **opts) for r in ("r2", "zz", "r3")]
        wait_matched(*pubs)
        pubs[0].put(_state(sc, "r2", 7))
        pubs[1].put(b"\x00garbage")  # not in the scenario: never decoded (not undecodable)
        pubs[2].put(_state(sc, "r3", 9))  # the last one, on the same link
        n.wait_delivered(keys.state("r3"))
        assert n.delivered == [keys.state("r2"), keys.state("zz"), keys.state("r3")]  # each once, in order
        assert ib.drops.snapshot() == {("state", "unknown_robot"): 1}
        with ib.cond:
            assert [ib.queued(r) for r in sc.robot_ids] == [0, 1, 1, 0]
            ib.take_in()
            assert {r: got[0].seq for r, got in ib.states.items()} == {"r2": 7, "r3": 9}
        assert ib.drops.snapshot() == {("state", "unknown_robot"): 1}
