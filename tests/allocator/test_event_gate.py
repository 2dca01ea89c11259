"""allocator/node/event_gate.py: when an event-scheduled real-time step starts, driven by a fake clock.

`_drive` plays the allocator's loop against scripted state arrivals (time, member) exactly as
allocator/node/realtime.py calls the gate: ask `wait`, sleep until its answer or the next arrival,
ask again; no thread, no wall clock, so every start time is exact.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrta.allocator.node.event_gate import EventGate
from mrta.wire.timing import Timing

DT = 0.033
DEADLINE = Timing.of(DT).event_deadline
EARLY = Timing.of(DT).event_early


def _drive(gate: EventGate, arrivals: list, steps: int, compute: float = 0.002):
    """Step start times and late lists of `steps` steps; arrivals: (time, member), any order."""
    arrivals = sorted(arrivals)
    seqs: dict = {}
    starts, lates = [], []
    now, i = gate.grid(0) - DT, 0
    for k in range(steps):
        while True:
            while i < len(arrivals) and arrivals[i][0] <= now:
                m = arrivals[i][1]
                seqs[m] = seqs.get(m, 0) + 1
                i += 1
            if not seqs:  # nobody to step yet: the loop waits for a state
                now = arrivals[i][0]
                continue
            until = gate.wait(k, now, dict(seqs))
            if until is None:
                break
            now = min(until, arrivals[i][0] if i < len(arrivals) else math.inf)
        lates.append(gate.start(dict(seqs)))
        starts.append(now)
        now += compute
    return np.array(starts), lates


def _periodic(member: str, phase: float, period: float, n: int, t0: float = 0.0) -> list:
    return [(t0 + phase + j * period, member) for j in range(n)]


def test_a_step_starts_at_its_grid_point_once_every_member_is_fresh():
    gate = EventGate(DT, 1.0, DEADLINE)
    assert gate.wait(0, 0.99, {"a": 1, "b": 1}) == 1.0  # before the grid point: wait for it
    assert gate.wait(0, 1.0, {"a": 1, "b": 1}) is None  # every state fresh (none used yet)
    assert gate.start({"a": 1, "b": 1}) == []
    assert gate.wait(1, 1.0 + DT, {"a": 2, "b": 1}) == pytest.approx(1.0 + DT + DEADLINE)  # b not fresh yet
    assert gate.wait(1, 1.0 + DT + 0.001, {"a": 2, "b": 2}) is None  # b's state came: start at once


def test_at_the_deadline_late_members_are_stepped_from_their_last_state_and_counted():
    gate = EventGate(DT, 0.0, DEADLINE)
    gate.start({"a": 1, "b": 7})
    assert gate.wait(1, DT + DEADLINE - 1e-6, {"a": 2, "b": 7}) == pytest.approx(DT + DEADLINE)
    assert gate.wait(1, DT + DEADLINE, {"a": 2, "b": 7}) is None
    assert gate.start({"a": 2, "b": 7}) == ["b"]
    assert gate.used == {"a": 2, "b": 7}  # b stepped from its last state
    assert gate.wait(2, 2 * DT + DEADLINE, {"a": 2, "b": 7, "c": 1}) is None
    assert gate.start({"a": 2, "b": 7, "c": 1}) == ["a", "b"]  # a newcomer is fresh
    assert gate.late == {"a": 1, "b": 2}


def test_a_new_seq_counts_as_fresh_even_if_lower_a_restarted_robot():
    gate = EventGate(DT, 0.0, DEADLINE)
    gate.start({"a": 1000})
    assert gate.wait(1, DT, {"a": 3}) is None


@pytest.mark.parametrize("early", [0.0, EARLY])
@pytest.mark.parametrize("period", [DT, 0.9 * DT, 1.1 * DT])
def test_the_rate_is_held_without_drift_whatever_the_members_clocks(period, early):
    """Agents with fast, exact and slow clocks, one at the worst phase: every step k starts within
    [g_k - early, g_k + deadline], so over 3000 steps the rate is 1/dt with no drift and no speed-up."""
    steps = 3000
    rng = np.random.default_rng(1)
    arrivals = []
    for m, phase in zip("abcd", rng.uniform(0, DT, 4)):
        arrivals += _periodic(m, phase, period, int(steps * DT / period) + 5)
    gate = EventGate(DT, DT, DEADLINE, early)
    starts, lates = _drive(gate, arrivals, steps)
    g = DT + DT * np.arange(steps)
    assert np.all(starts >= g - early - 1e-12) and np.all(starts <= g + DEADLINE + 1e-12)
    assert gate.overruns == 0
    assert (starts[-1] - starts[0]) / (steps - 1) == pytest.approx(DT, abs=(DEADLINE + early) / steps)
    if period > DT:  # a slow clock cannot be fresh at every step: it is stepped late, the rate is not
        assert sum(gate.late.values()) > 0.05 * steps


def test_early_states_do_not_pull_steps_ahead_of_the_grid():
    """States 10 ms before every grid point: each step starts exactly at its grid point, never late."""
    arrivals = _periodic("a", DT - 0.010, DT, 200) + _periodic("b", DT - 0.004, DT, 200)
    gate = EventGate(DT, DT, DEADLINE)
    starts, lates = _drive(gate, arrivals, 150)
    np.testing.assert_allclose(starts, DT + DT * np.arange(150), rtol=0, atol=1e-12)
    assert not any(lates) and gate.late == {}


def test_with_an_early_window_a_step_starts_as_soon_as_the_team_s_last_state_comes():
    """States 4 and 2 ms before every grid point, inside the window: each step starts at the later one,
    not at the grid point (which would add 2 ms to every command's latency)."""
    first = [(0.0, "a"), (0.0, "b")]  # the team's first states, in before step 0's window opens
    arrivals = first + _periodic("a", 3 * DT - 0.004, DT, 200) + _periodic("b", 3 * DT - 0.002, DT, 200)
    gate = EventGate(DT, 2 * DT, DEADLINE, EARLY)
    starts, lates = _drive(gate, arrivals, 150)
    assert starts[0] == 2 * DT - EARLY
    np.testing.assert_allclose(starts[1:], 3 * DT - 0.002 + DT * np.arange(149), rtol=0, atol=1e-12)
    assert not any(lates) and gate.late == {}


def test_states_before_the_early_window_do_not_pull_steps_ahead_of_it():
    """States 12 and 10 ms before every grid point, the window 8.25 ms: each step starts at its opening."""
    arrivals = _periodic("a", DT - 0.012, DT, 200) + _periodic("b", DT - 0.010, DT, 200)
    gate = EventGate(DT, DT, DEADLINE, EARLY)
    starts, lates = _drive(gate, arrivals, 150)
    np.testing.assert_allclose(starts, DT - EARLY + DT * np.arange(150), rtol=0, atol=1e-12)
    assert not any(lates)


def test_in_the_early_window_a_step_waits_for_a_member_still_without_a_fresh_state():
    gate = EventGate(DT, 1.0, DEADLINE, EARLY)
    assert gate.wait(0, 1.0 - EARLY - 1e-6, {"a": 1, "b": 1}) == pytest.approx(1.0 - EARLY)
    gate.start({"a": 1, "b": 1})
    assert gate.wait(1, 1.0 + DT - EARLY / 2, {"a": 2, "b": 1}) == pytest.approx(1.0 + DT + DEADLINE)
    assert gate.wait(1, 1.0 + DT - EARLY / 4, {"a": 2, "b": 2}) is None


def test_states_just_after_the_grid_point_start_the_step_when_the_last_comes():
    """From step 1 on the last member's state comes 3 ms after each grid point (inside the deadline):
    the step waits exactly for it."""
    arrivals = _periodic("a", DT - 0.002, DT, 200) + [(DT - 0.005, "b")] + _periodic("b", 2 * DT + 0.003, DT, 200)
    gate = EventGate(DT, DT, DEADLINE)
    starts, lates = _drive(gate, arrivals, 150)
    assert starts[0] == DT
    np.testing.assert_allclose(starts[1:], 2 * DT + 0.003 + DT * np.arange(149), rtol=0, atol=1e-12)
    assert gate.late == {}


def test_an_overrun_moves_the_grid_instead_of_a_burst_of_catch_up_steps():
    arrivals = _periodic("a", 0.0, DT / 4, 4000)
    gate = EventGate(DT, DT, DEADLINE)
    starts, _ = _drive(gate, arrivals, 20, compute=2.5 * DT)
    assert gate.overruns > 0
    assert np.all(np.diff(starts) >= 2.5 * DT - 1e-12)  # no two steps within a period: no burst


def test_the_early_window_leaves_two_starts_at_least_its_length_apart():
    EventGate(DT, 0.0, DEADLINE, (DT - DEADLINE) / 2)
    for early in (-1e-6, (DT - DEADLINE) / 2 + 1e-6):
        with pytest.raises(ValueError):
            EventGate(DT, 0.0, DEADLINE, early)


def test_the_deadline_must_be_inside_the_period():
    with pytest.raises(ValueError, match="deadline"):
        EventGate(DT, 0.0, DT)


def test_ahead_is_the_time_from_a_state_s_receipt_to_its_step_s_grid_point():
    gate = EventGate(DT, 1.0, DEADLINE)
    assert gate.ahead(2, 1.0 + 2 * DT - 0.004) == pytest.approx(0.004)
    assert gate.ahead(2, 1.0 + 2 * DT + 0.001) == pytest.approx(-0.001)
