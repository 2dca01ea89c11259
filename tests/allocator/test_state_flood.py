"""allocator/node/node.py: the allocator's state subscriptions isolate each robot's key (the flood attack).

A replay flood on one robot's state key must not hold the others' states back. The test stands in for a
flood the allocator cannot keep up with: the handling of robot r1's key is blocked outright while a
thousand r1 samples arrive, then a state of r2 is put after them on the same link. r2's state is taken in
while r1's handling is still blocked (through one subscriber of every state key, a zenoh callback whose
queue is full blocks the session's receive thread: r2 would wait for r1); once released, r1's key has
queued at most STATE_RING of its samples, the rest dropped, oldest first, and its newest state is taken in.
No time is measured: the waits are hang guards.
"""
from __future__ import annotations

import threading

import zenoh

from allocator.node.node import STATE_RING, AllocatorNode
from mrta.config import load_scenario
from mrta.wire import Keys, RobotState, encode
from mrta.wire.session import zenoh_config

HANG_GUARD = 60.0  # s before a wait fails: a hang guard, never a speed bound


def _state(sc, robot: str, seq: int) -> bytes:
    """The robot's state at its initial pose (a plausible one, whatever came before it)."""
    i = sc.robot_ids.index(robot)
    x = tuple(float(v) for v in sc.initial_states()[i])
    return encode(RobotState(robot, -1, seq, 0.0, sc.robots[i].kind, x, (0.0,) * len(x), (0.0, 0.0)))


def test_a_flood_on_one_state_key_holds_no_other_robot_s_state_back(router):
    ep, _ = router
    sc = load_scenario("team4")
    keys = Keys("flood")
    release, handled, arrived = threading.Event(), [], threading.Condition()
    with zenoh.open(zenoh_config("client", [ep])) as s, zenoh.open(zenoh_config("client", [ep])) as attacker:
        node = AllocatorNode(s, sc, "baseline", 0, "flood", True, 10, threading.Event())
        ib = node.inbox
        take_in = ib.on_state

        def on_state(sample) -> None:
            if str(sample.key_expr) == keys.state("r1"):
                release.wait(HANG_GUARD)  # r1's handling stalls: the allocator falls behind on its key
                handled.append(1)
            take_in(sample)
            with arrived:
                arrived.notify_all()

        ib.on_state = on_state
        node.subscribe()
        pub = attacker.declare_publisher(keys.state("r1"), congestion_control=zenoh.CongestionControl.BLOCK)
        r2 = attacker.declare_publisher(keys.state("r2"), congestion_control=zenoh.CongestionControl.BLOCK)
        flood = _state(sc, "r1", 1000)
        for _ in range(1000):
            pub.put(flood)
        r2.put(_state(sc, "r2", 7))  # behind the flood on the same link
        with arrived:
            assert arrived.wait_for(lambda: "r2" in ib.states, HANG_GUARD), "r2's state waited for r1's key"
        assert not release.is_set() and handled == []  # r1's handling is still stalled on its first sample
        release.set()
        pub.put(_state(sc, "r1", 1001))  # r1's next genuine state, after the flood
        with arrived:
            assert arrived.wait_for(lambda: "r1" in ib.states and ib.states["r1"][0].seq == 1001, HANG_GUARD)
        assert len(handled) <= STATE_RING + 2  # the stalled one, what its ring kept, the new one
        assert ib.drops.count("state", "old") == len(handled) - 2  # the replays that got through: dropped as old
