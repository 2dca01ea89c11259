"""Log lines are throttled per reason: a line repeated every step is said every few seconds, with a count."""

from __future__ import annotations

import logging

from mrta.wire.process import ReasonThrottle


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _said(throttle, records) -> list[str]:
    return [r.getMessage() for r in records if throttle.filter(r)]


def _record(msg: str, *args, name: str = "mrta.allocator") -> logging.LogRecord:
    return logging.LogRecord(name, logging.WARNING, __file__, 1, msg, args, None)


def test_a_line_every_step_is_said_once_per_period_with_the_count_held_back():
    clock = Clock()
    throttle = ReasonThrottle(period=5.0, clock=clock)
    said = []
    for k in range(400):  # 13.2 s of steps, one line for each of two robots
        clock.now = k * 0.033
        said += _said(throttle, [_record("step %d: %s: no Psi from the learner", k, r) for r in ("r1", "r2")])
    assert said[:2] == ["step 0: r1: no Psi from the learner", "step 0: r2: no Psi from the learner"]
    assert len(said) == 6  # each robot's at 0 s, ~5 s and ~10 s
    assert said[2].endswith("(151 more like this in the last 5 s)") and said[2].startswith("step 152: r1:")


def test_different_reasons_are_throttled_apart():
    clock = Clock()
    throttle = ReasonThrottle(period=5.0, clock=clock)
    records = [
        _record("robot %s left", "r4"),
        _record("robot %s joined", "r4"),
        _record("robot %s left", "r3"),
        _record("robot %s left", "r4", name="mrta.learner"),
    ]
    assert _said(throttle, records) == ["robot r4 left", "robot r4 joined", "robot r3 left", "robot r4 left"]
    assert _said(throttle, [_record("robot %s left", "r4")]) == []  # r4 again, within the period
