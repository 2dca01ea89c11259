"""agents/phase.py: a real-time agent's ticks aligned to the allocator's step grid, with a simulated clock.

`_simulate` plays one agent against an event-scheduled allocator (one member: its state is used by
the first step whose deadline it makes, at the opening of that step's early window or on arrival if later) in exact
simulated time, the agent's loop as agents/node/loop.py runs it: tick, publish, hear the newest applied
command, schedule the next tick.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrta.agents.phase import PHASE_LEAD, PHASE_MAX_SHIFT, PhaseAligner
from mrta.wire.timing import Timing

DT = 0.033
DEADLINE = Timing.of(DT).event_deadline
EARLY = Timing.of(DT).event_early
WINDOW = 3 * DT  # the agent's default watchdog: its freshness window


def _simulate(offset: float, periods: int, cost=0.0012, transit=0.0004, reaction=0.006, forge=None):
    """Tick times and each state's `ahead` (grid point of its step minus its arrival) over `periods`."""
    phase = PhaseAligner(DT, WINDOW)
    cmds = []  # (arrival at the agent, answers, ahead, seq)
    ticks, aheads = [], []
    tick = offset
    for seq in range(periods):
        ticks.append(tick)
        rx = tick + cost + transit  # the state at the allocator
        k = math.ceil((rx - DEADLINE) / DT)  # the first step whose deadline it makes (grid at 0)
        g = k * DT
        aheads.append(g - rx)
        cmds.append((max(g - EARLY, rx) + reaction, seq, g - rx, seq))
        hear_at = tick + cost
        applied = [c for c in cmds if c[0] <= hear_at]
        if applied:
            c = max(applied, key=lambda c: c[1])
            phase.hear("inst", c[3], c[1], c[2] if forge is None else forge)
        tick = phase.next_tick(tick, seq + 1)
    return np.array(ticks), np.array(aheads), phase


@pytest.mark.parametrize("offset", [0.0, 0.004, 0.0125, 0.02, 0.031])
def test_the_agent_s_states_converge_to_lead_seconds_before_the_grid_point(offset):
    ticks, aheads, phase = _simulate(offset, 120)
    np.testing.assert_allclose(aheads[-20:], PHASE_LEAD, atol=2e-4)
    periods = np.diff(ticks)
    assert np.all(periods >= (1 - PHASE_MAX_SHIFT) * DT - 1e-12)
    assert np.all(periods <= (1 + PHASE_MAX_SHIFT) * DT + 1e-12)
    assert phase.ignored == 0 and phase.moves > 0


def test_without_hints_the_agent_keeps_its_own_period():
    phase = PhaseAligner(DT, WINDOW)
    phase.hear("inst", 1, 1, None)  # a free-schedule command: no `ahead`
    assert phase.next_tick(10.0, 2) == 10.0 + DT and phase.heard == 0


@pytest.mark.parametrize("forged", [1e3, -1e3, WINDOW + EARLY + 1e-3, -DT - 1e-3, float("nan")])
def test_an_absurd_ahead_is_ignored_and_counted(forged):
    ticks, _, phase = _simulate(0.01, 60, forge=forged)
    np.testing.assert_allclose(np.diff(ticks), DT, rtol=0, atol=1e-12)
    assert phase.ignored > 0 and phase.moves == 0


# WINDOW + EARLY: a state the agent sent a freshness window before a step that started early (an honest hint)
@pytest.mark.parametrize("forged", [WINDOW, WINDOW + EARLY, -DT, DT / 2 + PHASE_LEAD - 1e-4])
def test_a_plausible_forged_ahead_moves_the_clock_by_at_most_the_bound_per_period(forged):
    ticks, _, phase = _simulate(0.01, 200, forge=forged)
    periods = np.diff(ticks)
    assert phase.moves > 0
    assert np.all(periods >= (1 - PHASE_MAX_SHIFT) * DT - 1e-12)
    assert np.all(periods <= (1 + PHASE_MAX_SHIFT) * DT + 1e-12)


def test_after_a_move_commands_answering_states_of_the_old_phase_are_not_heard():
    phase = PhaseAligner(DT, WINDOW)
    phase.hear("inst", 1, 10, 0.010)
    t = phase.next_tick(0.0, 12)  # moved: states from seq 12 on are of the new phase
    assert t > DT and phase.moves == 1
    phase.hear("inst", 2, 11, 0.010)  # answers seq 11: sent before the move
    assert phase.next_tick(t, 13) == t + DT
    phase.hear("inst", 3, 12, 0.010)
    assert phase.next_tick(t + DT, 14) > t + 2 * DT


def test_the_same_command_is_heard_once():
    phase = PhaseAligner(DT, WINDOW)
    phase.hear("inst", 1, 10, 0.010)
    phase.hear("inst", 1, 10, 0.010)  # held over the next period: not a new hint
    assert phase.heard == 1
    phase.hear("inst", 2, 11, 0.010)
    assert phase.heard == 2


def test_the_bounds_of_the_settings():
    with pytest.raises(ValueError):
        PhaseAligner(DT, WINDOW, max_shift=1.0)
    with pytest.raises(ValueError):
        PhaseAligner(DT, WINDOW, lead=DT)
