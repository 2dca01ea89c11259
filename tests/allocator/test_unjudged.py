"""Real time: progress is judged only over intervals in which the robot executed its committed input."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator.specialization import executed_committed_input
from mrta.sim import Unicycle

U = (0.1, -0.4)


def test_consecutive_states_that_applied_the_committed_input_are_judged():
    assert executed_committed_input(41, 42, U, U)


def test_a_skipped_or_reused_state_is_not_judged():
    assert not executed_committed_input(41, 43, U, U)  # a state skipped: two periods
    assert not executed_committed_input(41, 41, U, U)  # the same state again (late)


def test_a_stopped_held_or_corrected_robot_is_not_judged():
    assert not executed_committed_input(41, 42, U, (0.0, 0.0))  # its watchdog stopped it
    assert not executed_committed_input(41, 42, U, (0.1, -0.39))  # an older command, or its guard's correction
    assert not executed_committed_input(41, 42, None, U)  # nothing committed


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.integers(0, 2**40))
def test_the_same_input_is_executed_whatever_its_scale(a, b, seq):
    assert executed_committed_input(seq, seq + 1, (a, b), (a, b))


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
