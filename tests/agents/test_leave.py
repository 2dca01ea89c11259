"""A robot a remove_robot event takes out of a real-time team (docs/missions.md sec. 2): the allocator's command with
`leave` (docs/protocol.md sec. 3.3) stops it and ends its loop; a stale or unbound one is ignored like any command.
The loops are driven by hand (a manual clock, commands offered by the test): no timing luck."""

from __future__ import annotations

import threading

import msgpack
import pytest
from kit import FakeSample, ManualClock

from mrta.agents.body import SimBody
from mrta.agents.node.inbox import CommandInbox
from mrta.agents.node.loop import Agent, run_realtime
from mrta.agents.phase import PhaseAligner
from mrta.sim.robots import Unicycle
from mrta.wire import BAD_FIELD, Command, DropCounter, Keys, WireError, decode, encode

DT = 0.033
INST = "a11ce"
HANG_GUARD = 30.0
pytestmark = pytest.mark.timeout(4 * HANG_GUARD)


def _leave(answers: int, seq: int = 0, instance: str = INST) -> Command:
    return Command("r1", -1, [0.0, 0.0], instance, seq, answers, 0.0, None, True)


def _agent(clock=None):
    sent: list = []
    box = CommandInbox("r1", DropCounter(), window=0.1)
    box.on_allocator_alive(FakeSample(Keys().alive("allocator", "allocator", INST), b""))
    body = SimBody(Unicycle(), (0.0, 0.0, 0.0))
    kw = {} if clock is None else {"clock": clock}
    ag = Agent("r1", body, DT, box, sent.append, watchdog=0.1, realtime=True, seq0=100, **kw)
    if clock is not None:
        box.clock = clock
    return ag, box, sent


def test_leave_travels_only_as_true_and_is_left_out_otherwise():
    plain = Command("r1", -1, [0.1, 0.0], INST, 3, 7, 1.0)
    assert "leave" not in msgpack.unpackb(encode(plain))  # byte for byte the command from before the field
    assert decode(encode(_leave(7)), Command).leave is True
    for bad in (False, 1, "yes"):
        with pytest.raises(WireError) as err:
            Command("r1", -1, [0.0, 0.0], INST, 0, 7, 0.0, None, bad)
        assert err.value.reason == BAD_FIELD
        body = msgpack.unpackb(encode(plain))
        body["leave"] = bad
        with pytest.raises(WireError):
            decode(msgpack.packb(body), Command)


def test_a_fresh_leave_stops_the_robot_and_publishes_nothing_more():
    clock = ManualClock(50.0)
    ag, box, sent = _agent(clock)
    ag.publish(0.0)  # seq 100
    box.offer(Command("r1", -1, [0.2, 0.0], INST, 0, 100, 0.0))
    ag.realtime_tick(clock.advance(0.03))
    assert sent[-1].u == (0.2, 0.0) and not ag.left
    n, x = len(sent), ag.body.state()
    assert box.offer(_leave(sent[-1].seq, seq=1))
    ag.realtime_tick(clock.advance(0.03))
    assert ag.left and len(sent) == n and list(ag.body.state()) == list(x)  # not moved, no state after it


def test_a_stale_or_unbound_leave_is_ignored_like_any_command():
    clock = ManualClock(50.0)
    ag, box, sent = _agent(clock)
    ag.publish(0.0)  # seq 100 at 50.0
    clock.advance(0.2)  # that state is 0.2 s old now: beyond the window
    assert not box.offer(_leave(100)) and box.stale == 1
    assert not box.offer(_leave(100, instance="0ther"))  # another allocator instance's (a forgery or a stray)
    ag.publish(0.2)  # seq 101
    assert not box.offer(_leave(101, instance="0ther")) and box.unbound == 1
    ag.realtime_tick(clock.advance(0.03))
    assert not ag.left and sent[-1].u == (0.0, 0.0)  # ticking on, at rest (no command)
    assert box.offer(_leave(sent[-1].seq, seq=5))  # the control: the bound instance's, fresh
    ag.realtime_tick(clock.advance(0.03))
    assert ag.left


def test_the_real_time_loop_ends_on_a_leave():
    """run_realtime returns (the agent then exits 0, docs/missions.md) once a fresh leave reaches a tick; each
    period the test answers the newest state with a leave, so a late tick on a loaded machine only retries."""
    ag, box, sent = _agent()
    stop = threading.Event()
    answered: list = []

    def each_period() -> None:
        if sent and (not answered or answered[-1] != sent[-1].seq):
            answered.append(sent[-1].seq)
            box.offer(_leave(sent[-1].seq, seq=len(answered)))

    done = threading.Event()

    def run() -> None:
        run_realtime(ag, PhaseAligner(DT, ag.watchdog), stop, each_period, each_period)
        done.set()

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        assert done.wait(HANG_GUARD), "the loop did not end on a leave"
    finally:
        stop.set()
        th.join(HANG_GUARD)
    assert ag.left and ag.applied == 0  # left at the first tick it reached, never moved by a leave
