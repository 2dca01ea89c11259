"""`mrta task add|update|cancel` against an allocator that subscribes late, or never (mrta/launch/task.py).

An operation put before the router knows the allocator's subscription would be dropped unseen, and the
command would report no answer though an allocator runs (an allocator just started: a script's `mrta launch &`
then `mrta task add`). The command puts once it is told an allocator subscribes, and only then; with none,
it ends with one line within --timeout. The allocator here is a stand-in that answers every operation; the
waits are hang guards, and the delay before it subscribes makes the late order certain, not a bound.
"""

from __future__ import annotations

import threading
import time

import pytest
import zenoh
from kit import wait_matched

from mrta.cli import build_parser, main
from mrta.errors import UserError
from mrta.wire import Keys, decode, encode
from mrta.wire.session import zenoh_config
from mrta.wire.tasks import ACK, TaskOp, TaskReply

KEYS = Keys("lab")
HANG_GUARD = 60.0


def _args(ep: str, *extra: str):
    return build_parser().parse_args(["task", "add", "t5", "--goal", "0.3,0", "--connect", ep, "--team", "lab", *extra])


def test_an_operation_waits_for_an_allocator_that_subscribes_late_and_is_put_once(router, capsys):
    ep, _ = router
    result: dict = {}
    args = _args(ep, "--timeout", "120")
    cli = threading.Thread(target=lambda: result.update(status=args.func(args)))
    with zenoh.open(zenoh_config("client", [ep])) as allocator:
        watch = allocator.declare_publisher(KEYS.task_reply("operator"))
        cli.start()
        wait_matched(watch, guard=HANG_GUARD)  # the command runs: its reply subscription is in
        time.sleep(1.0)  # the allocator comes later than the command's session (the old code put after 0.2 s)
        ops: list = []

        def answer(sample) -> None:
            op = decode(sample.payload.to_bytes(), TaskOp, str(sample.key_expr))
            ops.append(op)
            watch.put(encode(TaskReply(op.operator, op.op_id, op.task, ACK, "", 7)))

        allocator.declare_subscriber(KEYS.all_task_ops, answer)
        cli.join(HANG_GUARD)
        assert not cli.is_alive()
    assert result == {"status": 0}
    assert [(op.op, op.task, op.operator) for op in ops] == [("add", "t5", "operator")]  # put once
    assert "add t5: acknowledged" in capsys.readouterr().out


def test_no_allocator_is_one_line_within_the_timeout(router, capsys):
    ep, _ = router
    with pytest.raises(UserError, match="no allocator of team 'lab' subscribed to task operations within 0.5 s"):
        args = _args(ep, "--timeout", "0.5")
        args.func(args)
    argv = ["task", "cancel", "t1", "--connect", ep, "--team", "lab", "--timeout", "0.5"]
    assert main(argv) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("mrta task: error: no allocator of team 'lab'")
