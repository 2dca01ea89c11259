"""Log lines never glued to a progress bar (mrta.run.console), and the log flags' one meaning in every command
that runs something (mrta.wire.process.add_log_args)."""

from __future__ import annotations

import io
import logging
import re

import pytest

from mrta.cli import build_parser
from mrta.run import console
from mrta.run.progress import RunProgress
from mrta.wire.process import ReasonThrottle, log_level

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\r")


def _lines(buf: io.StringIO) -> list[str]:
    return [line.strip() for line in ANSI.sub("\n", buf.getvalue()).splitlines()]


def test_a_line_said_while_the_bar_shows_is_a_line_of_its_own():
    buf = io.StringIO()
    bar = RunProgress("exp1 robust", 100, stream=buf, force_terminal=True)
    try:
        bar(10)
        console.emit("allocator: WARNING health: r3: 12% of steps from a late state in the last 10 s")
        bar(20)
    finally:
        bar.close()
    assert "allocator: WARNING health: r3: 12% of steps from a late state in the last 10 s" in _lines(buf)


def test_without_a_bar_lines_go_to_their_stream(capsys):
    out = io.StringIO()
    console.say("agent r1 ready\n", out)
    console.emit("launch: INFO router on tcp/127.0.0.1:7447")
    assert out.getvalue() == "agent r1 ready\n"
    assert capsys.readouterr().err == "launch: INFO router on tcp/127.0.0.1:7447\n"


def test_a_closed_bar_prints_nothing_more(capsys):
    buf = io.StringIO()
    bar = RunProgress("x", 10, stream=buf, force_terminal=True)
    bar.close()
    console.emit("after the bar")
    assert "after the bar" not in buf.getvalue() and capsys.readouterr().err == "after the bar\n"


def test_quiet_shows_no_bar_and_no_lines():
    buf = io.StringIO()
    bar = RunProgress("x", 10, stream=buf, force_terminal=True, plain_every=0.0, quiet=True)
    for k in range(11):
        bar(k)
    bar.close()
    assert buf.getvalue() == ""


def test_the_console_handler_formats_and_throttles(capsys):
    handler = console.ConsoleHandler()
    handler.setFormatter(logging.Formatter("agent r1: %(levelname)s %(message)s"))
    clock = [0.0]
    handler.addFilter(ReasonThrottle(5.0, clock=lambda: clock[0]))
    log = logging.getLogger("test.console")
    log.propagate = False
    log.addHandler(handler)
    try:
        for _ in range(3):
            log.warning("watchdog: no fresh command for %.3f s: zero velocity", 0.1)
        clock[0] = 6.0
        log.warning("watchdog: no fresh command for %.3f s: zero velocity", 0.1)
    finally:
        log.removeHandler(handler)
    assert capsys.readouterr().err.splitlines() == [
        "agent r1: WARNING watchdog: no fresh command for 0.100 s: zero velocity",
        "agent r1: WARNING watchdog: no fresh command for 0.100 s: zero velocity (2 more like this in the last 5 s)",
    ]


RUNNERS = {  # every command that runs something, with its required arguments
    "run": ["run", "exp1"],
    "launch": ["launch", "exp1"],
    "agent": ["agent", "--id", "r1", "--scenario", "exp1"],
    "allocator": ["allocator", "--scenario", "exp1"],
    "learner": ["learner", "--scenario", "exp1"],
    "router": ["router"],
}


@pytest.mark.parametrize("command", sorted(RUNNERS))
@pytest.mark.parametrize(
    ("flags", "level"),
    [([], "info"), (["--quiet"], "warning"), (["-q"], "warning"), (["--verbose"], "debug"), (["-v"], "debug")]
    + [(["--log-level", name], name) for name in ("debug", "info", "warning", "error")],
)
def test_the_log_flags_mean_one_thing_in_every_command(command, flags, level):
    args = build_parser().parse_args(RUNNERS[command] + flags)
    assert log_level(args) == level


@pytest.mark.parametrize("command", sorted(RUNNERS))
@pytest.mark.parametrize("flags", [["--quiet", "--verbose"], ["--quiet", "--log-level", "debug"], ["--log-level", "x"]])
def test_contradicting_or_unknown_log_flags_are_a_usage_error(command, flags, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(RUNNERS[command] + flags)
    assert exc.value.code == 2
    assert "argument" in capsys.readouterr().err


def test_the_launch_gives_its_children_its_log_level():
    from mrta.config import load_scenario
    from mrta.launch.plan import plan_from_args

    sc = load_scenario("exp1")
    for flags, child in (([], None), (["--quiet"], "warning"), (["-v"], "debug")):
        args = build_parser().parse_args(["launch", "exp1"] + flags)
        plan = plan_from_args(args, sc, ["tcp/127.0.0.1:7447"], [], "rid", [])
        for proc in [p for stage in plan.stages for p in stage]:
            argv = list(proc.argv)
            assert (argv[argv.index("--log-level") + 1] if "--log-level" in argv else None) == child, argv


def test_a_childs_stderr_is_relayed_above_the_bar():
    import os
    import sys

    from mrta.launch.supervisor import RELAY, Child

    buf = io.StringIO()
    bar = RunProgress("launch", 10, stream=buf, force_terminal=True)
    code = "import sys; print('x ready', flush=True); sys.stderr.write('agent r1: WARNING watchdog\\n')"
    try:
        child = Child("x", [sys.executable, "-c", code], dict(os.environ), stderr=RELAY)
        child.proc.wait(60)
        for reader in child._readers:
            reader.join(30)
    finally:
        bar.close()
    assert "agent r1: WARNING watchdog" in _lines(buf) and "x ready" in _lines(buf)
    assert child.stderr == "agent r1: WARNING watchdog\n"  # kept for a failure's message too
