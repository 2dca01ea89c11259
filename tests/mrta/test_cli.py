"""The command line as a user meets it: `python -m mrta.cli` in a subprocess, and the parser it builds.

One meaning per flag name across commands, --version, a bare `mrta`, suggestions for misspellings, each
benchmark's own help, defaults and the shipped scenarios in the help, a closed stdout, and the exit status
and signal handling of a stopped process (Ctrl-C: 130; SIGTERM: 0; a second Ctrl-C forces the stop).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
from importlib.metadata import version

import pytest
from kit import CHILD_GUARD

from mrta.cli import build_parser
from mrta.config import shipped_scenarios
from mrta.launch.supervisor import KEEP, Child, shutdown
from mrta.run.args import RERUN_URL, rerun_url
from mrta.wire import process
from mrta.wire.session import loopback_endpoint

CLI = [sys.executable, "-m", "mrta.cli"]
ENV = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def mrta(*argv: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *argv], capture_output=True, text=True, env=ENV, timeout=CHILD_GUARD, **kw)


def commands(parser: argparse.ArgumentParser, prefix: str = "mrta") -> dict[str, argparse.ArgumentParser]:
    """Every (sub)command's parser by its full name ("mrta bench solver"), nested ones included."""
    out = {prefix: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                out.update(commands(child, f"{prefix} {name}"))
    return out


PARSERS = commands(build_parser())


def flags(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings}


def test_mode_is_robust_or_baseline_and_zenoh_mode_is_the_session_mode_everywhere():
    for name, parser in PARSERS.items():
        f = flags(parser)
        assert "-m" not in f and "--url" not in f and "--connect-viewer" not in f, name
        if "--mode" in f:
            assert set(f["--mode"].choices) <= {"robust", "baseline", "both"}, name
        if "--zenoh-mode" in f:
            assert set(f["--zenoh-mode"].choices) == {"peer", "client", "router"}, name
        if "--connect" in f:  # always a zenoh endpoint (a router), never a viewer
            assert f["--connect"].dest == "connect" and "viewer" not in (f["--connect"].help or ""), name
    # every command that opens a zenoh session takes its mode as --zenoh-mode (launch starts a router: none)
    zenoh_commands = {n for n, p in PARSERS.items() if "--connect" in flags(p) and n != "mrta launch"}
    assert {f"mrta {c}" for c in ("agent", "allocator", "learner", "router", "ros2-team")} <= zenoh_commands
    assert [n for n in sorted(zenoh_commands) if "--zenoh-mode" not in flags(PARSERS[n])] == []


def test_a_running_viewer_is_rerun_url_and_rerun_connect():
    for name in ("mrta run", "mrta launch"):
        assert {"--rerun-url", "--rerun-connect"} <= set(flags(PARSERS[name])), name
    assert "--rerun-url" in flags(PARSERS["mrta allocator"])
    run = PARSERS["mrta"]
    assert rerun_url(run.parse_args(["run", "exp1"])) is None
    assert rerun_url(run.parse_args(["run", "exp1", "--rerun-connect"])) == RERUN_URL
    assert (
        rerun_url(run.parse_args(["run", "exp1", "--rerun-url", "rerun+http://h:1/proxy"])) == "rerun+http://h:1/proxy"
    )


def test_version_is_the_installed_distributions():
    out = mrta("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"mrta {version('mrta')}", out


def test_a_bare_mrta_prints_its_help_and_exits_0():
    out = mrta()
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: mrta") and "launch" in out.stdout and not out.stderr


def test_a_misspelled_flag_gets_a_suggestion_and_its_commands_usage():
    out = mrta("run", "exp1", "--sed", "3")
    assert out.returncode == 2
    assert "did you mean --seed?" in out.stderr and out.stderr.startswith("usage: mrta run"), out.stderr
    out = mrta("launch", "exp1", "--ready-timout", "3")
    assert out.returncode == 2 and "did you mean --ready-timeout?" in out.stderr, out.stderr
    assert "Traceback" not in out.stderr


def test_a_misspelled_command_or_choice_gets_a_suggestion():
    out = mrta("rn", "exp1")
    assert out.returncode == 2 and "did you mean 'run'?" in out.stderr, out.stderr
    out = mrta("bench", "solvr")
    assert out.returncode == 2 and "did you mean 'solver'?" in out.stderr, out.stderr
    out = mrta("run", "exp1", "--mode", "robst")
    assert out.returncode == 2 and "did you mean 'robust'?" in out.stderr, out.stderr


def test_nothing_close_gets_no_suggestion():
    out = mrta("run", "exp1", "--zzzzzz")
    assert out.returncode == 2 and "unrecognized arguments: --zzzzzz" in out.stderr
    assert "did you mean" not in out.stderr


def test_each_benchmark_has_its_own_help():
    out = mrta("bench", "solver", "--help")
    assert out.returncode == 0 and out.stdout.startswith("usage: mrta bench solver"), out
    assert "--instances" in out.stdout and "--secure" not in out.stdout and "--seconds" not in out.stdout
    agent = PARSERS["mrta bench agent"].format_help()
    assert "--seconds" in agent and "--instances" not in agent


def test_every_default_is_shown_in_the_help():
    missing = []
    for name, parser in PARSERS.items():
        formatter = parser._get_formatter()
        for action in parser._actions:
            d = action.default
            if not action.option_strings or d is None or d is False or d == [] or d == argparse.SUPPRESS:
                continue
            if "default" not in formatter._expand_help(action).lower():
                missing.append(f"{name} {action.option_strings[0]}")
    assert not missing, missing


def test_every_scenario_argument_lists_every_shipped_scenario():
    names = shipped_scenarios()
    assert len(names) >= 10
    taking = [n for n, p in PARSERS.items() if "scenario" in {a.dest for a in p._actions} and "bench" not in n]
    assert len(taking) >= 8, taking  # run, launch, agent, check-body, ros2-team, allocator, learner, secure init
    for name in taking:
        text = " ".join(PARSERS[name].format_help().split())  # unwrapped
        assert all(n in text for n in names), (name, [n for n in names if n not in text])
    out = mrta("run", "--help")
    assert all(n in out.stdout for n in names)


@pytest.mark.parametrize("argv", [["scenarios"], ["--version"]])
def test_a_closed_stdout_ends_quietly(argv):
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written: every write fails (`mrta scenarios | head`)
    try:
        out = subprocess.run([*CLI, *argv], stdout=w, stderr=subprocess.PIPE, text=True, env=ENV, timeout=CHILD_GUARD)
    finally:
        os.close(w)
    assert out.returncode == 141 and out.stderr == "", out.stderr


@pytest.fixture
def router_child():
    started = []

    def start() -> Child:
        c = Child("router", [*CLI, "router", "--listen", loopback_endpoint()], ENV, echo=False, stderr=KEEP)
        started.append(c)
        return c.wait_ready(120)

    yield start
    shutdown(started, 30.0)


def test_ctrl_c_exits_130_and_sigterm_0(router_child):
    assert router_child().stop(signal.SIGINT, grace=60) == 130
    c = router_child()
    assert c.stop(signal.SIGTERM, grace=60) == 0 and not c.killed, c.stderr


@pytest.fixture
def signals(monkeypatch):
    """A fresh set of stop signals for this test, the previous handlers restored after it."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(process, "_SIGNALS", process._StopSignals())
    yield process._SIGNALS
    for s, h in saved.items():
        signal.signal(s, h)


def test_a_stop_signal_while_the_event_is_locked_cannot_deadlock(signals):
    ev = process.stop_event()
    with ev._cond:  # the main thread inside the Event, as in its wait() or set(), when the signal comes
        os.kill(os.getpid(), signal.SIGINT)  # its handler runs here, in this thread, before the with ends
        assert signals.received == [signal.SIGINT]
    assert ev.wait(60)
    assert process.interrupted_status(0) == 130 and process.interrupted_status(1) == 1


def test_a_second_stop_signal_forces_the_stop(signals):
    forced = threading.Event()
    got = []
    ev = process.stop_event(on_force=lambda sig: (got.append(sig), forced.set()))
    os.kill(os.getpid(), signal.SIGTERM)
    assert ev.wait(60) and not forced.is_set() and process.interrupted_status(0) == 0  # SIGTERM first: a clean 0
    os.kill(os.getpid(), signal.SIGINT)
    assert forced.wait(60) and got == [signal.SIGINT]


STUBBORN = (
    "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); time.sleep(600)"
)


def test_a_forced_shutdown_kills_without_waiting_for_the_grace():
    c = Child("stubborn", [sys.executable, "-c", STUBBORN], ENV, echo=False).wait_ready(120)
    force = threading.Event()
    force.set()  # a second Ctrl-C already came: the 600 s grace is not waited (it would trip the test's timeout)
    assert shutdown([c], 600.0, force=force) == [("stubborn", "killed")] and c.killed
