"""allocator/node/inbox.py: while the event loop waits for the members still without a fresh state, a state
wakes it only when it is the last of them, or the last but `left` (a few wake-ups a step, not one per robot);
otherwise every state does. States queued already (not taken in yet) count as come: no wake-up is lost."""

from __future__ import annotations

import threading

from kit import FakeSample

from mrta.allocator.node.inbox import TeamInbox
from mrta.config import load_scenario
from mrta.wire import DropCounter, Keys, RobotState, encode


class CountingCondition(type(threading.Condition())):
    def __init__(self):
        super().__init__()
        self.notified = 0

        self.waits = 0

    def notify_all(self):
        self.notified += 1
        super().notify_all()

    def wait(self, timeout=None):
        self.waits += 1
        return super().wait(timeout)


def test_a_state_wakes_the_event_wait_only_when_it_is_the_last_awaited():
    sc = load_scenario("team4")
    ib = TeamInbox(sc, DropCounter(), realtime=True)
    ib.cond = CountingCondition()
    keys, seq = Keys("default"), {r.id: 100 for r in sc.robots}

    def state(robot):
        r = next(s for s in sc.robots if s.id == robot)
        seq[robot] += 1
        x = (r.x, r.y, r.theta) if r.kind == "unicycle" else (r.x, r.y)
        ib.on_state(
            FakeSample(
                keys.state(robot),
                encode(RobotState(robot, -1, seq[robot], 0.0, r.kind, x, (0.0,) * len(x), (0.0, 0.0))),
            )
        )

    ids = sc.robot_ids
    for r in ids:
        state(r)
    assert ib.cond.notified == len(ids)  # nobody waiting on a set: every state wakes
    ib.awaiting = set(ids[:2])
    state(ids[3])  # not awaited
    state(ids[0])  # awaited, not the last
    state(ids[0])  # again
    assert ib.cond.notified == len(ids) and ib.awaiting == {ids[1]}
    state(ids[1])  # the last awaited one
    assert ib.cond.notified == len(ids) + 1 and not ib.awaiting
    with ib.cond:
        ib.take_in()
    assert all(ib.states[r][0].seq == seq[r] for r in ids)  # every state was taken in all the same

    ib.awaiting = set()  # the real-time loop between its waits: no state wakes anyone
    state(ids[2])
    assert ib.cond.notified == len(ids) + 1
    with ib.cond:
        ib.wait(0.0, [ids[1]])  # another member's state is queued: it waits
        assert ib.cond.waits == 1
        ib.wait(0.0, ids[2:3])  # this one's is: it returns at once
        assert ib.cond.waits == 1 and ib.awaiting == set()
        ib.wait(0.0, ids[1:3])  # one of the two is still to come: it waits
        assert ib.cond.waits == 2
        ib.wait(0.0, ids[1:3], left=1)  # all but one have come: at once
        assert ib.cond.waits == 2 and ib.awaiting == set() and ib.awaiting_left == 0
        ib.wait(0.0, [])  # nobody awaited: it waits out its timeout, it does not spin
        assert ib.cond.waits == 3


def test_with_left_the_wait_wakes_once_all_but_that_many_have_come():
    """Four members awaited, left 2: the second state wakes it; the others no longer count once it is awake."""
    sc = load_scenario("team4")
    ib = TeamInbox(sc, DropCounter(), realtime=True)
    ib.cond = CountingCondition()
    keys, ids = Keys("default"), sc.robot_ids

    def state(robot, seq):
        r = next(s for s in sc.robots if s.id == robot)
        x = (r.x, r.y, r.theta) if r.kind == "unicycle" else (r.x, r.y)
        msg = RobotState(robot, -1, seq, 0.0, r.kind, x, (0.0,) * len(x), (0.0, 0.0))
        ib.on_state(FakeSample(keys.state(robot), encode(msg)))

    ib.awaiting, ib.awaiting_left = set(ids), 2
    state(ids[0], 1)
    assert ib.cond.notified == 0 and ib.awaiting == set(ids[1:])
    state(ids[2], 1)
    assert ib.cond.notified == 1 and ib.awaiting == {ids[1], ids[3]}
