"""A robot_state's optional charge (docs/protocol.md sec. 3.2, 4.1): bounded, validated, an implausible one dropped."""

from __future__ import annotations

import math

import pytest

from mrta.config import load_scenario
from mrta.wire import IMPLAUSIBLE, RobotState, WireError, decode, encode
from mrta.wire.bounds import Bounds, StateTracks


def state(rid="r1", charge=None, seq=1):
    return RobotState(rid, 0, seq, 0.0, "unicycle", (-0.9, 0.3, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0), charge)


def test_the_charge_travels_and_a_state_without_it_is_the_old_bytes():
    assert decode(encode(state(charge=42.5)), RobotState).charge == 42.5
    plain = encode(state())
    assert b"charge" not in plain and decode(plain, RobotState).charge is None


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, 1e12, "full", True])
def test_a_malformed_charge_is_refused(bad):
    with pytest.raises(WireError):
        state(charge=bad)


def test_an_implausible_charge_is_counted_as_such():
    """Above the robot's capacity, or from a robot the scenario gives no battery: dropped (implausible)."""
    sc = load_scenario("persistent")
    tracks = StateTracks(Bounds.from_scenario(sc), realtime=False)
    assert tracks.check(state(charge=100.0), 0.0) is None
    assert tracks.check(state(charge=100.5, seq=2), 0.0) == IMPLAUSIBLE
    none = StateTracks(Bounds.from_scenario(load_scenario("exp1")), realtime=False)
    assert none.check(state(charge=1.0), 0.0) == IMPLAUSIBLE and none.check(state(seq=2), 0.0) is None
