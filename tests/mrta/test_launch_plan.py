"""`mrta launch` as a plan: `--print` lists one valid `mrta` command per process, and the runner starts those."""

from __future__ import annotations

import shlex
import socket
import subprocess
import sys

import pytest
from kit import CHILD_GUARD

from mrta.cli import build_parser
from mrta.config import load_scenario
from mrta.launch import runner as runner_mod
from mrta.launch.plan import plan_from_args
from mrta.launch.supervisor import RELAY

EP = "tcp/127.0.0.1:7447"
VARIANTS = [
    [],
    ["--mode", "baseline"],
    ["--realtime", "--schedule", "free", "--rt-priority", "5"],
    ["--online", "--refit-delay", "3", "--steps", "40", "-v"],
    ["--skip-agent", "r2", "--team", "blue", "--seed", "7"],
    ["--secure", "/tmp/team dir", "--out", "out dir/x"],
]


def _plan(extra: list, scenario: str = "exp1", urls: tuple = ()):
    args = build_parser().parse_args(["launch", scenario, "--connect", EP, *extra])
    return args, plan_from_args(args, load_scenario(scenario), [EP], [], "rec-1", list(urls))


@pytest.mark.parametrize("extra", VARIANTS)
def test_print_lists_each_process_once_as_an_mrta_command_line(extra):
    args, plan = _plan(extra)
    parser, sc = build_parser(), load_scenario("exp1")
    parsed = []
    for line in plan.commands():
        argv = shlex.split(line)
        assert argv[0] == "mrta"
        parsed.append(parser.parse_args(argv[1:]))  # a valid command line of this very program
    commands = [p.command for p in parsed]
    want_agents = [r for r in sc.robot_ids if r not in args.skip_agent]
    assert sorted(p.id for p in parsed if p.command == "agent") == sorted(want_agents)
    assert commands.count("learner") == (args.mode == "robust") and commands[-1] == "allocator"
    for p in parsed:  # every child joins the one team on the one endpoint, on the launch's clock
        assert p.connect == [EP] and p.team == args.team and p.realtime == args.realtime
        assert p.secure == args.secure
    alloc = parsed[-1]
    assert (alloc.mode, alloc.seed, alloc.steps, alloc.out) == (args.mode, args.seed, args.steps, plan_out(args))


def plan_out(args) -> str:
    return args.out if args.out else "out/exp1"


def test_a_router_is_planned_only_when_the_launch_starts_one():
    args = build_parser().parse_args(["launch", "exp1", "--listen", "tcp/127.0.0.1:7999"])
    local = "tcp/127.0.0.1:7000"
    plan = plan_from_args(args, load_scenario("exp1"), [local], [local, "tcp/127.0.0.1:7999"], "r", [])
    router = build_parser().parse_args(shlex.split(plan.commands()[0])[1:])
    assert router.command == "router" and router.listen == [local, "tcp/127.0.0.1:7999"]
    assert _plan([])[1].router is None  # --connect: the team's router runs elsewhere


def test_the_rerun_url_reaches_every_child():
    _, plan = _plan([], urls=("rerun+http://127.0.0.1:9876/proxy",))
    for line in plan.commands():
        assert line.startswith("MRTA_RECORDING_ID=rec-1 MRTA_RERUN_URL=rerun+http://127.0.0.1:9876/proxy mrta ")


@pytest.mark.parametrize("extra", [[], ["--agent-view"]])
def test_the_robots_log_to_the_live_view_only_with_agent_view(extra):
    parser, url = build_parser(), ("rerun+http://127.0.0.1:9876/proxy",)
    for urls in ((), url):
        _, plan = _plan(extra, urls=urls)
        agents = [parser.parse_args(shlex.split(line)[3 if urls else 1 :]) for line in plan.commands()]
        agents = [a for a in agents if a.command == "agent"]
        assert agents and all(a.live_view == bool(extra and urls) for a in agents)


class _FakeChild:
    def __init__(self, name, argv, env, stderr=None):
        self.name, self.argv, self.env, self.stderr = name, argv, env, stderr
        started.append(self)


started: list = []


def test_the_runner_starts_exactly_the_printed_commands(monkeypatch):
    _, plan = _plan(["--online"])
    started.clear()
    monkeypatch.setattr(runner_mod, "Child", _FakeChild)
    monkeypatch.setattr(runner_mod, "wait_ready", lambda children, timeout, stop: None)
    run = runner_mod.Runner(plan, {"X": "1"}, 1.0, 1.0, stop=None)
    assert run.start_stages() == 0
    assert [c.argv[:3] for c in started] == [[sys.executable, "-m", "mrta.cli"]] * len(started)
    assert [shlex.join(["mrta", *c.argv[3:]]) for c in started] == plan.commands()
    assert set(run.children) == {p.name for p in plan.processes()}
    assert {c.stderr for c in started} == {RELAY}  # their log lines print through the launcher's console


def test_launch_print_prints_and_starts_nothing():
    out = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "launch", "exp1", "--print"],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    sc = load_scenario("exp1")
    assert len(lines) == 1 + 1 + len(sc.robot_ids) + 1  # router, learner, agents, allocator
    router = build_parser().parse_args(shlex.split(lines[0])[1:])
    host, port = router.listen[0].split("/")[1].rsplit(":", 1)
    with socket.socket() as s:  # the planned router's port: nobody listens on it
        assert s.connect_ex((host, int(port))) != 0
