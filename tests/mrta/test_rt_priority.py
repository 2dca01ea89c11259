"""`--rt-priority N` (mrta.wire.process.apply_rt_priority): the allocator and the router at SCHED_FIFO, every one
of their threads (zenoh's included); refused out of range before any work; without the privilege, a warning and
a run at normal priority."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest

from mrta.wire.process import apply_rt_priority

PRIORITY = 3  # low: nothing else on a test machine is at real-time priority


def _can_set_fifo() -> str | None:
    """None if this process may use SCHED_FIFO (checked in a child, so this one keeps its policy), else why not."""
    probe = subprocess.run(
        [sys.executable, "-c", f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({PRIORITY}))"],
        capture_output=True,
        text=True,
    )
    return None if probe.returncode == 0 else probe.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize(
    "command", [["allocator", "--scenario", "exp1"], ["router"], ["bench", "loop"], ["launch", "exp1"]]
)
@pytest.mark.parametrize("value", ["0", "100", "high"])
def test_an_rt_priority_out_of_range_is_refused_naming_the_flag(command, value, capsys):
    from mrta.cli import build_parser

    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*command, "--rt-priority", value])
    assert exc.value.code == 2
    assert "--rt-priority: must be an integer 1-99" in capsys.readouterr().err


def test_without_the_privilege_it_warns_and_runs_at_normal_priority(monkeypatch, caplog):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with caplog.at_level(logging.WARNING):
        assert apply_rt_priority(PRIORITY, logging.getLogger("test")) is False
    assert "--rt-priority 3 not applied (Operation not permitted)" in caplog.text
    assert apply_rt_priority(None, logging.getLogger("test")) is False  # not asked: nothing tried


def test_the_router_and_every_one_of_its_threads_run_at_the_priority(mrta_child):
    """`mrta router --rt-priority N`: its zenoh threads, started after the call, inherit SCHED_FIFO N."""
    why = _can_set_fifo()
    if why is not None:
        pytest.skip(f"SCHED_FIFO not permitted here: {why}")
    from mrta.wire.session import loopback_endpoint

    router = mrta_child(["router", "--listen", loopback_endpoint(), "--rt-priority", str(PRIORITY)])
    router.wait_ready(30.0)
    tids = [int(t) for t in os.listdir(f"/proc/{router.proc.pid}/task")]
    assert len(tids) > 3  # zenoh's runtime threads as well as the main one
    assert all(os.sched_getscheduler(t) == os.SCHED_FIFO for t in tids)
    assert all(os.sched_getparam(t).sched_priority == PRIORITY for t in tids)
