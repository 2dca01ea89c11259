"""mrta.run.health: a share of bad steps is said once when it crosses its threshold, once when it recovers."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mrta.run.health import KINDS, LoopHealth

DT = 0.033


def _feed(health, t0, n, robot="r3", kind="late", every=None):
    """n robot-steps from t0, bad at every `every`-th step (never when None); returns the lines said."""
    said = []
    for k in range(n):
        health.add(t0 + k * DT, kind, robot, every is not None and k % every == 0)
        said += health.crossings()
    return said


def test_a_late_robot_is_said_once_with_its_share_and_window():
    h = LoopHealth()
    said = _feed(h, 0.0, 600, every=8)  # 12.5% late for 20 s
    assert said == ["r3: 13% of steps from a late state in the last 10 s"]


def test_recovery_is_said_once_below_half_the_threshold():
    h = LoopHealth()
    _feed(h, 0.0, 600, every=5)  # 20% late
    said = _feed(h, 600 * DT, 900)  # then none: the window empties of late steps
    (line,) = said
    assert line.startswith("r3: back to ") and line.endswith("% of steps from a late state in the last 10 s")
    assert int(line.split("back to ")[1].split("%")[0]) <= 5  # below half the 10% threshold
    assert h.summary()["warning_now"] == [] and h.summary()["totals"]["late"]["r3"] == 120


def test_a_healthy_loop_says_nothing():
    h = LoopHealth()
    assert _feed(h, 0.0, 900, every=20) == []  # 5% late: below 10%


def test_too_few_steps_are_not_judged():
    h = LoopHealth()
    assert _feed(h, 0.0, 10, every=1) == []  # 100% late, but 10 steps


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown health kind"):
        LoopHealth().add(0.0, "slow", "r1", True)


@given(st.lists(st.booleans(), min_size=1, max_size=400), st.sampled_from(sorted(KINDS)))
def test_warnings_alternate_and_never_repeat(marks, kind):
    h = LoopHealth(min_steps=5)
    said = []
    for k, bad in enumerate(marks):
        h.add(k * DT, kind, "r1", bad)
        said += h.crossings()
    assert all(("back to" in a) != ("back to" in b) for a, b in zip(said, said[1:]))
    assert not said or "back to" not in said[0]
