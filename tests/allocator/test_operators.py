"""The allocator's operator desk (allocator/node/operators.py): operations from the wire applied between steps and
answered; malformed, replayed and flooding operations dropped and counted, never applied."""

import numpy as np
from kit import FakeSample, FakeSession, ManualClock

from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator.node.operators import BURST, QUEUE, RATE, OperatorDesk
from mrta.wire import DropCounter, Keys, decode, encode
from mrta.wire.tasks import TaskList, TaskOp, TaskReply, op_values

KEYS = Keys()


def _desk():
    session, clock, drops = FakeSession(), ManualClock(), DropCounter()
    return OperatorDesk(session, KEYS, drops, clock=clock), session, clock, drops


def _alloc():
    return AdaptiveAllocator(TeamConfig.go_to_goal([[1.0, 0.5], [-1.0, -0.5]], task_ids=["ne", "sw"]))


def _op(op_id, op="add", task="t5", table=None, operator="op1"):
    params, values = op_values(table if table is not None else {"goal": [0.3, 0.0], "pi_star": 1.0})
    return TaskOp(operator, op_id, op, task, "go_to_goal" if op == "add" else "", params, values)


def _sample(op, key=None):
    return FakeSample(key or KEYS.task_op(op.operator), encode(op))


def _replies(session):
    return [decode(p, TaskReply, k) for k, p in session.puts if k.startswith(f"{KEYS.root}/task/reply/")]


def test_an_operation_is_applied_between_steps_and_acknowledged():
    desk, session, _, _ = _desk()
    alloc = _alloc()
    desk.on_op(_sample(_op(1)))
    assert alloc.config.task_ids == ("ne", "sw")  # queued, not applied on zenoh's thread
    assert desk.apply(alloc, 1.5) == 1
    assert alloc.config.task_ids == ("ne", "sw", "t5") and np.allclose(alloc.config.pi_star, [0.25, 0.25, 0.5])
    (reply,) = _replies(session)
    assert (reply.op_id, reply.result, reply.detail, reply.version) == (1, "ack", "", 1)
    desk.list_tasks(alloc, -1, 1.5)
    (key, payload) = session.puts[-1]
    listed = decode(payload, TaskList, key)
    assert listed.tasks == ("ne", "sw", "t5") and listed.states == ("active",) * 3 and listed.points[2] == (0.3, 0.0)


def test_refusals_are_answered_with_their_reason_and_change_nothing():
    desk, session, _, _ = _desk()
    alloc = _alloc()
    cases = [
        (_op(1, "cancel", "nope"), "unknown_task"),
        (_op(2, "add", "ne"), "duplicate_task"),
        (_op(3, table={"goal": [5.0, 0.0]}), "bad_parameters"),
        (_op(4, table={"goal": [0.0, 0.0], "colour": 1.0}), "bad_parameters"),
        (TaskOp("op1", 5, "add", "t6", "", ("id", "goal"), ((7.0,), (0.0, 0.0))), "bad_parameters"),
        (_op(6, table={"s": 2.0, "goal": [0.0, 0.0]}), "bad_parameters"),
        (_op(7, table={"goal": [0.0, 0.0, 1.0, 1.0, 2.0, 2.0]}), "bad_parameters"),
    ]
    for op, _ in cases:
        desk.on_op(_sample(op))
    desk.apply(alloc, 0.0)
    desk.on_op(_sample(_op(8, "cancel", "ne")))
    desk.on_op(_sample(_op(9, "cancel", "sw")))  # the last active task
    desk.apply(alloc, 0.1)
    got = {r.op_id: r for r in _replies(session)}
    for op, reason in cases + [(_op(9, "cancel", "sw"), "no_task_left")]:
        assert got[op.op_id].result == reason and got[op.op_id].detail, op
    assert got[8].result == "ack" and alloc.config.task_ids == ("sw",) and alloc.mission.version == 1


def test_replays_floods_and_malformed_operations_are_dropped_and_counted():
    desk, session, clock, drops = _desk()
    alloc = _alloc()
    desk.on_op(_sample(_op(10, table={"goal": [0.3, 0.0]})))
    desk.on_op(_sample(_op(10, "cancel", "ne")))  # the same op_id again: a replay
    desk.on_op(_sample(_op(3, "cancel", "ne")))  # an older one
    desk.on_op(FakeSample(KEYS.task_op("op1"), b"\x93garbage"))
    desk.on_op(_sample(_op(11, "cancel", "ne"), key=KEYS.task_op("op2")))  # op1's operation on op2's key
    assert drops.count("task_op", "old") == 2 and drops.count("task_op") == 4
    before = len(desk.queue)
    for k in range(12, 12 + 3 * int(BURST)):  # a flood from one operator: its budget, then dropped
        desk.on_op(_sample(_op(k, "update", "ne", {"pi_star": 0.5}, operator="flood")))
    queued = len(desk.queue)
    assert queued - before == int(BURST) and drops.count("task_op", "rate_limited") == 2 * int(BURST)
    clock.advance(1.0)  # RATE a second come back
    desk.on_op(_sample(_op(100, "update", "ne", {"pi_star": 0.5}, operator="flood")))
    assert len(desk.queue) == queued + 1 and RATE >= 1
    for n in range(QUEUE + 5):  # many operators: the queue is bounded
        desk.on_op(_sample(_op(1, "update", "ne", {"pi_star": 0.5}, operator=f"o{n}")))
    assert len(desk.queue) == QUEUE
    desk.apply(alloc, 0.0)
    assert {r.op_id for r in _replies(session) if r.operator == "op1"} == {10}
    assert 100 in {r.op_id for r in _replies(session) if r.operator == "flood"}
    assert not [r for r in _replies(session) if r.op_id == 3 and r.operator == "op1"]  # a replay is never answered
