"""The allocator's operator desk: task operations from the wire in, replies and the task list out (docs/missions.md).

An operation is decoded and checked on zenoh's thread (the wire's validation: a malformed one is dropped and
counted under `task_op`), held to its operator's rate budget and to increasing `op_id`s (a replay or a flood
is dropped and counted, never queued), and queued (at most QUEUE); the allocator's loop applies the queue
between two steps (`apply`), so the next step solves over the new task set, and answers each operation
applied: `ack` or the refusal's reason and one line. In secure mode only an operator identity can put on
task/op/<its name> at all (mrta/secure/acl.py).
"""

from __future__ import annotations

import collections
import logging
import threading
import time

from mrta.allocator.mission import BAD_PARAMETERS, MissionError
from mrta.wire import OLD, DropCounter, Keys, encode
from mrta.wire.tasks import ACK, MAX_DETAIL, TASK_LIST_PERIOD, TaskList, TaskOp, TaskReply

log = logging.getLogger("mrta.allocator")

QUEUE = 64  # operations waiting for the next step
RATE = 5.0  # operations per second and operator, sustained ...
BURST = 10.0  # ... with bursts of this many
OPERATORS_KEPT = 256  # operators remembered (budgets, last op_id): bounded whoever puts
RATE_LIMITED = "rate_limited"  # a drop reason of task_op (the counter's)


class OperatorDesk:
    """Operations queued from any thread; applied, answered and listed from the loop's."""

    def __init__(self, session, keys: Keys, drops: DropCounter, clock=time.monotonic):
        self.session, self.keys, self.drops, self.clock = session, keys, drops, clock
        self.lock = threading.Lock()
        self.queue: collections.deque = collections.deque()
        self.budget: collections.OrderedDict = collections.OrderedDict()  # operator -> (tokens, at)
        self.last_op: dict = {}  # operator -> the last op_id accepted
        self.counts = {"task_ops_applied": 0, "task_ops_refused": 0, "task_ops_dropped": 0}
        self._listed = (-1, float("-inf"))  # (version, clock) of the last task list put

    # --- zenoh's thread -------------------------------------------------------------------------------
    def on_op(self, sample) -> None:
        op = self.drops.decode_sample(sample, TaskOp, topic="task_op")
        if isinstance(op, TaskOp):
            self.offer(op)

    def offer(self, op: TaskOp) -> bool:
        """Queue `op` if its operator has budget, its op_id is new and the queue has room; else count the drop."""
        now = self.clock()
        with self.lock:
            tokens, at = self.budget.pop(op.operator, (BURST, now))
            tokens = min(BURST, tokens + (now - at) * RATE)
            why = None
            if tokens < 1.0:
                why = RATE_LIMITED
            elif op.op_id <= self.last_op.get(op.operator, -1):
                why = OLD  # a replay, or an operation sent twice
            elif len(self.queue) >= QUEUE:
                why = "queue_full"
            self.budget[op.operator] = (tokens - (why != RATE_LIMITED), now)
            while len(self.budget) > OPERATORS_KEPT:
                gone, _ = self.budget.popitem(last=False)
                self.last_op.pop(gone, None)
            if why is None:
                self.last_op[op.operator] = op.op_id
                self.queue.append(op)
        if why is not None:
            self.counts["task_ops_dropped"] += 1
            self.drops.drop("task_op", why if why != "queue_full" else RATE_LIMITED)
        return why is None

    # --- the loop's thread ------------------------------------------------------------------------------
    def apply(self, allocator, t: float) -> int:
        """Apply the queued operations in order of arrival, answering each; the number applied."""
        with self.lock:
            ops, self.queue = list(self.queue), collections.deque()
        for op in ops:
            try:
                table = op.table()
                if op.op == "add":
                    allocator.add_task_table(table, t)
                elif op.op == "update":
                    allocator.update_task(op.task, **{k: v for k, v in table.items() if k != "id"})
                else:
                    allocator.cancel_task(op.task, t)
                result, detail = ACK, ""
                self.counts["task_ops_applied"] += 1
                log.info("t = %.3f s: %s %s %s (operator %s)", t, op.op, op.task, "applied", op.operator)
            except (MissionError, ValueError, TypeError) as exc:  # anything but a refusal: its parameters
                result = exc.reason if isinstance(exc, MissionError) else BAD_PARAMETERS
                detail = "".join(ch for ch in str(exc) if ch.isprintable())[:MAX_DETAIL]
                self.counts["task_ops_refused"] += 1
                log.info("t = %.3f s: %s %s refused: %s (operator %s)", t, op.op, op.task, result, op.operator)
            reply = TaskReply(op.operator, op.op_id, op.task, result, detail, allocator.mission.version)
            self._put(self.keys.task_reply(op.operator), reply)
        return len(ops)

    def list_tasks(self, allocator, step: int, t: float, force: bool = False) -> None:
        """Put the task list when the task set changed since the last one, or TASK_LIST_PERIOD after it."""
        now = self.clock()
        version, at = self._listed
        if not force and allocator.mission.version == version and now - at < TASK_LIST_PERIOD:
            return
        infos = allocator.tasks()
        points = allocator.mission_points(t)
        msg = TaskList(
            step,
            t,
            allocator.mission.version,
            tuple(i.id for i in infos),
            tuple(i.kind for i in infos),
            tuple(i.state for i in infos),
            tuple(min(1.0, max(0.0, i.weight)) for i in infos),
            tuple(i.holders for i in infos),
            tuple(-1.0 if i.energy is None else max(0.0, i.energy) for i in infos),
            tuple(points[i.id] for i in infos),
        )
        self._put(self.keys.tasks, msg)
        self._listed = (allocator.mission.version, now)

    def _put(self, key: str, msg) -> None:
        try:
            self.session.put(key, encode(msg))
        except Exception as exc:  # a closed session at the end: the run's outputs matter more
            log.warning("%s not put: %s", msg.TAG, exc)
