"""Real time: progress is judged only over intervals in which the robot executed its committed input."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator.specialization import judged_input
from mrta.sim import Unicycle

U = (0.1, -0.4)


def test_consecutive_states_are_judged_with_the_input_the_robot_applied():
    assert judged_input(41, 42, U, U) == U
    assert judged_input(41, 42, U, (0.1, -0.39)) == (0.1, -0.39)  # the previous command it held, or its guard's


def test_a_skipped_or_reused_state_is_not_judged():
    assert judged_input(41, 43, U, U) is None  # a state skipped: two periods
    assert judged_input(41, 41, U, U) is None  # the same state again (late)


def test_a_robot_its_watchdog_stopped_is_not_judged():
    assert judged_input(41, 42, U, (0.0, 0.0)) is None
    assert judged_input(41, 42, (0.0, 0.0), (0.0, 0.0)) == (0.0, 0.0)  # told to stand still, it did
    assert judged_input(41, 42, U, None) is None


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.integers(0, 2**40))
def test_whatever_the_robot_applied_is_what_is_judged(a, b, seq):
    got = judged_input(seq, seq + 1, U, (a, b))
    assert got == ((a, b) if (a, b) != (0.0, 0.0) else None)


def _stuck_allocator():
    """One unicycle far from its goal, commanded forward, that does not move (as a robot stopped by its watchdog)."""
    model = Unicycle()
    alloc = AdaptiveAllocator(TeamConfig(tasks=np.array([[1.0, 0.0]]), pi_star=[1.0], mode="baseline"))
    x = np.array([-1.0, 0.0, 0.0])
    return alloc, model, x


def test_a_robot_that_did_not_execute_keeps_its_specialization():
    alloc, model, x = _stuck_allocator()
    for _ in range(30):
        d = alloc.step(["r"], [model], [x])
        alloc.commit(["r"], d.u)
        alloc.skip_update(["r"])  # it did not execute: x does not move
    assert alloc.specializations(["r"])[0, 0] == 1.0
    assert alloc.events["unjudged"] == 30


def test_without_the_skip_the_same_robot_loses_its_specialization():
    """The check above can fail: the same stuck robot judged every step loses s."""
    alloc, model, x = _stuck_allocator()
    for _ in range(30):
        d = alloc.step(["r"], [model], [x])
        alloc.commit(["r"], d.u)
    assert alloc.specializations(["r"])[0, 0] < 0.999  # ~0.0045 lost in 30 steps of 0.033 s


def test_the_realtime_loop_judges_with_the_applied_input_and_skips_the_rest():
    """RealtimeLoop._judge on a two-robot team: a to judge with what it applied, b stopped by its watchdog."""
    from types import SimpleNamespace

    from mrta.allocator.node.realtime import RealtimeLoop
    from mrta.run.health import LoopHealth

    alloc, model, x = _stuck_allocator()
    d = alloc.step(["a", "b"], [model, model], [x, x + 0.1])
    alloc.commit(["a", "b"], d.u)
    loop = RealtimeLoop(SimpleNamespace(allocator=alloc, health=LoopHealth()), "event", 1.0)
    loop.judged = {"a": 7, "b": 9}
    marks = loop._judge(["a", "b"], [(8, 0.0, 0.0), (10, 0.0, 0.0)], [(0.05, 0.2), (0.0, 0.0)])
    assert marks == [("a", False, False), ("b", False, True)]  # for the loop's health, once the commands are out
    assert tuple(alloc.memory["a"].u) == (0.05, 0.2)  # judged with the input it applied
    assert alloc.memory["b"].u is None and alloc.events["unjudged"] == 1  # left out of the next update
    assert loop.judged == {"a": 8, "b": 10}
    loop._health(0.0, marks)
    assert loop.node.health.totals == {"unjudged": {"b": 1}}
