"""A scenario's [[events]] (mrta/config/events.py): checked when read, naming the key; applied at the step rule."""

import copy

import numpy as np
import pytest

from mrta.config import ScenarioError, load_scenario, parse_scenario
from mrta.config.events import EventSpec, Timeline
from mrta.config.scenario import SCENARIO_DIR, read_toml
from mrta.config.team import scenario_allocator

BASE = read_toml(SCENARIO_DIR / "mission.toml")


def _with_events(events):
    data = copy.deepcopy(BASE)
    data["events"] = events
    return parse_scenario(data)


@pytest.mark.parametrize(
    "events, match",
    [
        ([{"at": 1.0}], r"events\[0\]\.add_task: an event is exactly one of"),
        ([{"at": 1.0, "cancel_task": "t1", "remove_robot": "r1"}], r"events\[0\]\.remove_robot: an event is exactly"),
        ([{"at": -1.0, "cancel_task": "t1"}], r"events\[0\]\.at"),
        ([{"at": 1e6, "cancel_task": "t1"}], r"events\[0\]\.at"),
        ([{"at": 1.0, "cancel_task": "nope"}], r"events\[0\]\.cancel_task: id: no task 'nope' \(unknown_task\)"),
        ([{"at": 1.0, "remove_robot": "r9"}], r"events\[0\]\.remove_robot: 'r9' is not a robot"),
        ([{"at": 1.0, "add_task": {"id": "t1", "goal": [0, 0], "pi_star": 0.1}}], r"duplicate_task"),
        ([{"at": 1.0, "add_task": {"id": "x", "goal": [9, 0], "pi_star": 0.1}}], r"events\[0\]\.add_task\.goal"),
        ([{"at": 1.0, "update_task": {"id": "t1", "goal": [0, 0], "speed": 1}}], r"speed"),
        (  # the world charges at the file's stations only
            [{"at": 1.0, "add_task": {"id": "dock", "kind": "charge", "station": [0, 0]}}],
            r"events\[0\]\.add_task: dock: a station \(kind charge\) is a \[\[tasks\]\] entry",
        ),
        ([{"at": 1.0, "update_task": {"goal": [0, 0]}}], r"events\[0\]\.update_task\.id: missing"),
        ([{"at": 1.0, "when": 2}], r"events\[0\]\.when"),
        (
            [{"at": 2.0, "cancel_task": "t1"}, {"at": 1.0, "add_task": {"id": "t1b", "goal": [0, 0], "pi_star": 1}}]
            + [{"at": 3.0, "cancel_task": t} for t in ("t2", "t3", "t4", "t1b")],
            r"events\[5\]\.cancel_task: .*last active task .*\(no_task_left\)",
        ),  # in time order: events[1] (at 1 s) comes first
    ],
)
def test_a_bad_timeline_is_refused_when_read_naming_the_event_and_key(events, match):
    with pytest.raises(ScenarioError, match=match):
        _with_events(events)


def test_the_shipped_mission_has_its_three_events_in_time_order():
    sc = load_scenario("mission")
    assert [(e.at, e.op) for e in sc.events] == [(20.0, "add_task"), (40.0, "cancel_task"), (60.0, "remove_robot")]
    assert sc.leaves_at("r4") == 60.0 and sc.leaves_at("r1") is None
    assert [e.step(sc.dt) for e in sc.events] == [607, 1213, 1819]  # the first k with k dt >= at


@pytest.mark.parametrize("at", [0.0, 0.033, 0.05, 0.066, 1.0, 19.99, 20.0])
def test_an_event_is_taken_at_the_first_step_at_or_after_its_time(at):
    dt = 0.033
    ev = EventSpec(at, "remove_robot", "r1")
    k = next(k for k in range(10_000) if k * dt >= at - 1e-12)  # an independent reading of the rule
    assert ev.step(dt) == k
    tl = Timeline([ev], dt)
    taken = [j for j in range(k + 3) if tl.take(j * dt, None)]
    assert taken == [k]


def test_a_runtime_refusal_is_recorded_and_changes_nothing():
    """An update of a task its rule marked done meanwhile: refused with its reason, the rest applied."""
    sc = _with_events([{"at": 0.0, "update_task": {"id": "t1", "pi_star": 0.5}}, {"at": 0.0, "cancel_task": "t2"}])
    alloc = scenario_allocator(sc, "baseline")
    alloc.mission.complete("t1", 0.0)  # as if its completion rule had held
    alloc._sync()
    tl = Timeline(sc.events, sc.dt)
    assert tl.take(0.0, alloc) == []
    assert tl.refused == [(0.0, "update_task", "t1", "not_active")] and tl.applied == [(0.0, "cancel_task", "t2")]
    assert alloc.config.task_ids == ("t3", "t4") and np.allclose(alloc.config.pi_star, [0.5, 0.5])
