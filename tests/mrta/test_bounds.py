"""mrta.wire.bounds: what a robot cannot have done is dropped under its own reason, and nothing locks a track."""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.config import load_scenario
from mrta.wire import Psi, RobotState
from mrta.wire.bounds import AHEAD_BASE, ARENA_MARGIN, LAG_MAX, REACH_SLACK, TRACK_TIMEOUT, Bounds, StateTracks

SC = load_scenario("exp2")  # a slope of a = 0.2 for the unicycle: its speed bound is 0.2 + 0.2


def _st(seq, x=0.0, y=0.0, robot="ground", t=0.0):
    return RobotState(robot, -1, seq, t, "unicycle", [x, y, 0.0], [0.0] * 3, [0.0, 0.0])


def test_bounds_from_the_scenario():
    b = Bounds.from_scenario(SC)
    assert b.d_max == SC.learner.d_max and b.dt == SC.dt
    assert b.speed["unicycle"] == pytest.approx(0.2 + 0.2)  # v_max + the slope
    assert b.speed["single_integrator"] == pytest.approx(0.2 * 2**0.5)  # no region affects it
    assert b.reach("unicycle", 1) < 0.04 and b.reach("unicycle", 10) > 10 * 0.4 * SC.dt


@pytest.mark.parametrize("realtime", [True, False])
def test_states_the_robot_cannot_have_reached_are_dropped_each_under_its_reason(realtime):
    tr = StateTracks(Bounds.from_scenario(SC), realtime)
    assert tr.check(_st(100), 0.0) is None  # the first state anchors the track
    assert tr.check(_st(101, x=0.01), 0.033) is None  # a plausible step
    assert tr.check(_st(101, x=0.01), 0.034) == "old"  # the same state again: a copy or a replay
    assert tr.check(_st(90), 0.035) == "old"
    assert tr.check(_st(2**53, x=0.01), 0.036) == "implausible"  # counter pushed to the maximum
    assert tr.check(_st(102, x=0.5), 0.066) == "implausible"  # 0.49 m in one period at <= 0.4 m/s
    assert tr.check(_st(103, x=1.6 + ARENA_MARGIN + 0.01), 0.07) == "outside_arena"
    assert tr.check(_st(103, x=1.5, y=1.5), 0.07) == "outside_arena"
    assert tr.check(_st(102, x=0.02), 0.07) is None  # the genuine stream goes on, never locked out
    assert tr.check(_st(102 + AHEAD_BASE, x=0.03), 0.08) is None  # a burst of losses is fine
    if realtime:  # a teleport in the same life after silence: believed once the time since could carry it there
        after = 103 + AHEAD_BASE
        assert tr.check(_st(after, x=0.9), 0.09 + TRACK_TIMEOUT) == "implausible"
        far = 0.08 + LAG_MAX + 0.9 / (REACH_SLACK * 0.4)
        assert tr.check(_st(after, x=0.9), far) is None
        assert tr.check(_st(2**40, x=-0.9), far + TRACK_TIMEOUT + 0.01) is None  # a new life after silence: anywhere
    else:  # lock-step: wall time says nothing of motion; after silence the track re-anchors
        assert tr.check(_st(2**40, x=0.9), 0.09 + TRACK_TIMEOUT) is None
    tr.forget("ground")  # its token went away: a new life, a new random seq
    assert tr.check(_st(5, x=-1.0), 2.0) is None


def test_psi_beyond_d_max_and_answers_far_from_the_track():
    b = Bounds.from_scenario(SC)
    ok = Psi("ground", -1, 7, [0.0, 0.0, 0.0], [[b.d_max, -b.d_max, 0.0]] * 8, 1, 10)
    assert b.psi_reason(ok) is None
    assert b.psi_reason(replace(ok, vertices=[[50.0, 0.0, 0.0]] * 8)) == "beyond_d_max"
    tr = StateTracks(b, realtime=True)
    assert tr.answers_reason("ground", 7) is None  # no track yet
    tr.check(_st(7), 0.0)
    assert tr.answers_reason("ground", 7) is None and tr.answers_reason("ground", 2**53) == "implausible"


SPEED = REACH_SLACK * 0.4  # exp2's unicycle: what its track believes of its speed
CAP = SPEED * SC.dt + 0.02  # the most credit a track holds


def _walk(tr, rate, step, seconds, t_step):
    """An attacker on its own key: `rate` states a second (receiver clock), each `step` m further along x, its
    own t advanced by `t_step` a state. Returns the furthest accepted x."""
    best, x, k = 0.0, 0.0, 0
    tr.check(_st(1, t=0.0), 0.0)
    while k < rate * seconds:
        k += 1
        x += step
        if tr.check(_st(1 + k, x=x, t=k * t_step), k / rate) is None:
            best = x
    return best


@pytest.mark.parametrize("t_step", [1 / 600, SC.dt, 1.0])
def test_a_fast_walk_of_small_steps_moves_a_robot_no_faster_than_its_speed(t_step):
    """600 states/s, 2.5 cm apart (a reach-per-state bound lets each through: 14 m/s): on the receiver's clock the
    accepted positions advance at most at the track's speed, whatever the sender's t says."""
    tr = StateTracks(Bounds.from_scenario(SC), realtime=True)
    got = _walk(tr, 600, 0.025, 2.0, t_step)
    assert got <= SPEED * (2.0 + LAG_MAX) + CAP  # the lag a sender's t may claim, once
    # the same flood walking at 0.9 x the track's speed is believed to the end: the bound is the speed, not the rate
    slow = StateTracks(Bounds.from_scenario(SC), realtime=True)
    assert _walk(slow, 600, 0.9 * SPEED / 600, 2.0, t_step) == pytest.approx(0.9 * SPEED * 2.0)


def test_a_ghost_teleported_in_front_of_a_neighbour_is_used_only_once_plausible():
    """r3 stops its genuine stream and announces itself 0.5 m away, parked, 30 times a second: refused until the
    time since its last believed state could have carried it there."""
    tr = StateTracks(Bounds.from_scenario(SC), realtime=True)
    for k in range(30):  # its genuine states, at rest
        assert tr.check(_st(1 + k, t=k * SC.dt), k * SC.dt) is None
    last = 29 * SC.dt
    first = None
    for k in range(1, 300):
        now = last + k * SC.dt
        if tr.check(_st(30 + k, x=0.5, t=now), now) is None:
            first = now
            break
    assert first is not None
    assert SPEED * (first - last) + CAP >= 0.5  # not before it could have driven there


@pytest.mark.parametrize("held", [0.2, 0.5, 0.9])
def test_a_delayed_batch_of_genuine_states_is_all_believed(held):
    """A robot at full speed whose states are held up (a frozen router) for `held` s and then delivered at once,
    then live again: no state is refused (each keeps its spacing on the sender's clock)."""
    v = 0.4  # m/s: exp2's unicycle with the slope
    tr = StateTracks(Bounds.from_scenario(SC), realtime=True)
    n_held = round(held / SC.dt)
    for k in range(200):
        t = k * SC.dt
        rx = t + 0.002 if not 50 <= k < 50 + n_held else (50 + n_held) * SC.dt + 0.001 * (k - 50)
        assert tr.check(_st(1 + k, x=-1.0 + v * t, t=t), rx) is None, k


@settings(max_examples=60, deadline=None)
@given(
    speeds=st.lists(st.floats(0.0, 0.4), min_size=50, max_size=120),
    delays=st.lists(st.floats(0.0, 0.3), min_size=50, max_size=120),
    jitter=st.floats(-0.003, 0.003),
)
def test_a_genuine_robot_is_never_refused_whatever_the_delivery_delays(speeds, delays, jitter):
    """A robot moving at any speed up to its bound, its states delivered in order after delays of up to 0.3 s and a
    clock period a little off the receiver's: every state is believed."""
    tr = StateTracks(Bounds.from_scenario(SC), realtime=True)
    x, rx_prev = -1.2, 0.0
    for k, v in enumerate(speeds):
        t = k * (SC.dt + jitter)
        x += v * (SC.dt + jitter) if k else 0.0
        rx = max(rx_prev, k * SC.dt + delays[k % len(delays)])  # in order: never before the previous one
        rx_prev = rx
        assert tr.check(_st(1 + k, x=x, t=t), rx) is None, k
