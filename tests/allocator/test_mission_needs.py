"""An operator's head counts and requirements at run time (docs/missions.md, docs/method.md sec. 12).

Found by an outside sweep: an operation's n_min/n_max travel as floats, so every one was refused ("expected an
integer"); an update dropped the task's head counts and requirements; and an n_min no team can meet would
have been acknowledged, making every later step infeasible, where a scenario file saying it is refused.
"""

import copy

import numpy as np
import pytest
from kit import FakeSample, FakeSession, ManualClock

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator.mission import BAD_PARAMETERS, MissionError
from mrta.allocator.node.operators import OperatorDesk
from mrta.sim import SingleIntegrator, Unicycle
from mrta.wire import DropCounter, Keys, decode, encode
from mrta.wire.tasks import TaskOp, TaskReply, op_values

KEYS = Keys()
TEAM = [Unicycle(), Unicycle(), SingleIntegrator()]
IDS = ["a", "b", "c"]
STATES = [np.array([0.0, 0.6, 0.0]), np.array([0.4, -0.6, 0.0]), np.array([-0.4, 0.0])]


def _stepped():
    alloc = AdaptiveAllocator(TeamConfig.go_to_goal([[1.0, 0.5], [-1.0, -0.5]], task_ids=["ne", "sw"]))
    d = alloc.step(IDS, TEAM, STATES, None, 0.0)  # the allocator now knows its 3 robots
    alloc.commit(IDS, d.u)
    return alloc


def _snapshot(alloc):
    return copy.deepcopy(alloc.tasks()), alloc.config.task_ids, alloc.config.pi_star.tolist(), alloc.mission.version


def _over_the_wire(alloc, op, task, table, kind=""):
    clock = ManualClock()
    desk = OperatorDesk(FakeSession(), KEYS, DropCounter(), clock=clock)
    params, values = op_values(table)
    desk.on_op(FakeSample(KEYS.task_op("op1"), encode(TaskOp("op1", 1, op, task, kind, params, values))))
    desk.apply(alloc, 0.1)
    (reply,) = [decode(p, TaskReply, k) for k, p in desk.session.puts if "/task/reply/" in k]
    return reply


def test_an_operators_head_count_travels_as_a_float_and_is_applied():
    alloc = _stepped()
    reply = _over_the_wire(
        alloc, "add", "t5", {"goal": [0.3, 0.0], "pi_star": 1.0, "n_min": 1, "n_max": 2}, "go_to_goal"
    )
    assert (reply.result, reply.detail) == ("ack", "")
    spec = alloc.mission.entries["t5"].spec
    assert (spec.n_min, spec.n_max) == (1, 2)
    assert _over_the_wire(alloc, "update", "t5", {"n_min": 1.5}).result == "bad_parameters"  # not an integer


@pytest.mark.parametrize(
    "op, task, table",
    [
        ("add", "t6", {"goal": [0.3, 0.0], "pi_star": 1.0, "n_min": 10}),  # 3 robots
        ("update", "sw", {"n_min": 4}),
        ("update", "ne", {"requires": {"laser": 1.0}}),  # no robot has a laser
    ],
)
def test_an_operation_that_no_team_allocation_can_meet_is_refused_and_changes_nothing(op, task, table):
    alloc = _stepped()
    before = _snapshot(alloc)
    with pytest.raises(MissionError) as exc:
        if op == "add":
            alloc.add_task(task, **table)
        else:
            alloc.update_task(task, **table)
    assert exc.value.reason == "bad_parameters" and ("n_min" in str(exc.value) or "laser" in str(exc.value))
    assert _snapshot(alloc) == before
    d = alloc.step(IDS, TEAM, STATES, None, 0.033)
    assert d.status == "optimal"  # the team is still allocated


def test_an_update_keeps_the_tasks_head_counts_and_requirements():
    alloc = _stepped()
    alloc.add_task("t5", goal=[0.3, 0.0], pi_star=1.0, n_min=1, n_max=1)
    alloc.update_task("t5", goal=[0.2, 0.1])
    spec = alloc.mission.entries["t5"].spec
    assert (spec.n_min, spec.n_max, spec.table["goal"]) == (1, 1, [0.2, 0.1])


def test_a_station_added_at_run_time_is_refused_and_changes_nothing():
    alloc = _stepped()
    before = (alloc.mission.version, [i.id for i in alloc.tasks()])
    with pytest.raises(MissionError) as exc:
        alloc.add_task("dock", "charge", station=[0.0, 0.0], radius=0.1)
    assert exc.value.reason == BAD_PARAMETERS and "dock" in str(exc.value)
    assert (alloc.mission.version, [i.id for i in alloc.tasks()]) == before
