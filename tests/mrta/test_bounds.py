"""mrta.wire.bounds: what a robot cannot have done is dropped under its own reason, and nothing locks a track."""

from __future__ import annotations

from dataclasses import replace

import pytest

from mrta.config import load_scenario
from mrta.wire import Psi, RobotState
from mrta.wire.bounds import AHEAD_BASE, ARENA_MARGIN, TRACK_TIMEOUT, Bounds, StateTracks

SC = load_scenario("exp2")  # a slope of a = 0.2 for the unicycle: its speed bound is 0.2 + 0.2


def _st(seq, x=0.0, y=0.0, robot="ground"):
    return RobotState(robot, -1, seq, 0.0, "unicycle", [x, y, 0.0], [0.0] * 3, [0.0, 0.0])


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
    assert tr.check(_st(2**40, x=0.9), 0.09 + TRACK_TIMEOUT) is None  # silence: the track re-anchors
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
