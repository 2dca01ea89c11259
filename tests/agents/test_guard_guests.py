"""A robot's own safety filter in an open team (docs/missions.md sec. 4): it hears a robot that joined beyond the
scenario (of the kind its first accepted state says) and keeps clear of it; a closed team's guard does not, counted
unknown_robot; at most MAX_GUESTS such robots, and a state the checks refuse spends no slot."""

from __future__ import annotations

from dataclasses import replace

from kit import FakeSample, ManualClock

from mrta.agents.guard import RobotGuard
from mrta.config import load_scenario
from mrta.config.guests import MAX_GUESTS
from mrta.wire import Keys, RobotState, encode

SC = load_scenario("exp1")
KEYS = Keys("default")


def _state(rid, x, seq=1, t=0.0):
    return FakeSample(
        KEYS.state(rid), encode(RobotState(rid, -1, seq, t, "single_integrator", x, (0.0, 0.0), (0.0, 0.0)))
    )


def _guard(scenario):
    return RobotGuard("r1", scenario, realtime=False, clock=ManualClock())


def test_an_open_teams_guard_keeps_clear_of_a_robot_that_joined():
    r1 = SC.robots[0]
    ahead = (r1.x - 0.12, r1.y)  # a guest just in front of r1 (r1 faces -x in exp1)
    closed, opened = _guard(SC), _guard(replace(SC, open=True))
    for g in (closed, opened):
        g.on_sample(_state("r9", ahead))
    assert "r9" not in closed.others and closed.drops.snapshot() == {("state", "unknown_robot"): 1}
    assert "r9" in opened.others and opened.kinds["r9"] == "single_integrator" and opened.drops.snapshot() == {}
    x = [r1.x, r1.y, r1.theta]
    u = (0.2, 0.0)  # full speed forward, into the guest
    assert closed(u, x) == u  # nobody it knows of is near
    assert opened(u, x)[0] < u[0] and opened.corrected == 1  # the guest is an obstacle to its own filter


def test_a_refused_state_spends_no_slot_and_the_slots_are_bounded():
    g = _guard(replace(SC, open=True))
    g.on_sample(_state("r9", (9.0, 0.0)))  # outside the arena: refused
    assert "r9" not in g.kinds and g.guest_slots == MAX_GUESTS
    for i in range(MAX_GUESTS + 5):
        g.on_sample(_state(f"g{i}", (-1.4 + 0.04 * (i % 60), -0.9 + 0.3 * (i // 60))))
    assert g.guest_slots == 0 and sum(r.startswith("g") for r in g.others) == MAX_GUESTS
    assert g.drops.snapshot()[("state", "unknown_robot")] == 5
