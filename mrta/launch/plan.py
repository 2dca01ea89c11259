"""`mrta launch` as data: which processes, with which arguments, in which order (stages awaited by "ready").

A LaunchPlan is built from the command line and what the launcher decided (the router's endpoint, the
viewer's URLs) and does nothing by itself: `mrta launch --print` prints its commands, one per line, shell
quoted, and the runner (mrta/launch/runner.py) starts exactly those. Each command is an `mrta ...` command
line (the runner starts it as `python -m mrta.cli ...` with the launcher's interpreter: the same program).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass, field

# s, lock-step online: the allocator waits this long for a Psi, which may wait for a scheduled refit (an
# optimising fit takes ~0.05-0.4 s, seconds on a loaded machine); a learner that is gone is still noticed
# by its liveliness token.
ONLINE_PSI_TIMEOUT = 30.0
PROGRAM = "mrta"  # argv[0] of every planned command


@dataclass(frozen=True)
class Process:
    """One process of the plan: its name (`agent r1`, `learner`, `allocator`, `router`) and its command line."""

    name: str
    argv: tuple[str, ...]  # argv[0] is PROGRAM

    def command(self, env: dict | None = None) -> str:
        """The shell-quoted command line, prefixed by `env` assignments (the Rerun variables) when given."""
        prefix = [f"{k}={shlex.quote(v)}" for k, v in sorted((env or {}).items())]
        return " ".join(prefix + [shlex.join(self.argv)])


@dataclass(frozen=True)
class LaunchPlan:
    """The router (None: the team uses one given by --connect), then the stages: each started together and
    awaited by its processes' ready lines before the next; `env`: what every child gets in its environment."""

    router: Process | None
    stages: tuple[tuple[Process, ...], ...]
    env: dict = field(default_factory=dict)

    def processes(self) -> list[Process]:
        return ([self.router] if self.router is not None else []) + [p for stage in self.stages for p in stage]

    def commands(self) -> list[str]:
        """One shell command per process, in start order (what `mrta launch --print` prints)."""
        return [p.command(self.env) for p in self.processes()]


@dataclass(frozen=True)
class Team:
    """What the plan is of: the scenario, the team's options, and the endpoints the launcher chose."""

    scenario_file: str
    robot_ids: tuple[str, ...]
    endpoints: tuple[str, ...]  # the children connect here
    listen: tuple[str, ...] = ()  # the router listens here (empty: no router, --connect)
    mode: str = "robust"
    realtime: bool = False
    schedule: str = "event"
    online: bool = False
    refit_delay: int | None = None
    seed: int = 0
    steps: int | None = None
    out: str = "out"
    recording_id: str = ""
    rerun_urls: tuple[str, ...] = ()
    skip_agent: tuple[str, ...] = ()
    team: str = "default"
    secure: str | None = None
    zenoh_config: str | None = None
    gossip_scouting: bool = False
    insecure: bool = False
    rt_priority: int | None = None
    log_level: str = "info"  # the children's --log-level
    open: bool = False  # robots not in the scenario may join (docs/missions.md sec. 4)
    agent_view: bool = False  # the robots log their own poses to the live view too (docs/performance.md sec. 14)


def _router(t: Team) -> Process | None:
    if not t.listen:
        return None
    argv = [PROGRAM, "router"] + [a for ep in t.listen for a in ("--listen", ep)]
    argv += ["--secure", t.secure] if t.secure else ["--config", t.zenoh_config] if t.zenoh_config else []
    argv += (["--gossip-scouting"] if t.gossip_scouting else []) + (["--insecure"] if t.insecure else [])
    if t.realtime:  # each robot's keys held to their rates on every link (lock-step never drops a sample)
        argv += ["--budgets", t.scenario_file, "--team", t.team]
    return Process("router", tuple(argv))


def _common(t: Team, name: str) -> list[str]:
    """The flags every child takes: its clock, the endpoints, the team, --log-level, and its identity when secured."""
    out = (["--realtime"] if t.realtime else []) + [a for ep in t.endpoints for a in ("--connect", ep)]
    out += ["--team", t.team] + (["--log-level", t.log_level] if t.log_level != "info" else [])
    return out + (["--secure", t.secure, "--name", name] if t.secure else [])


def _allocator(t: Team) -> Process:
    argv = [PROGRAM, "allocator", "--scenario", t.scenario_file, "--mode", t.mode, "--seed", str(t.seed)]
    argv += ["--out", t.out, "--recording-id", t.recording_id] + _common(t, "allocator")
    if t.realtime:
        argv += ["--schedule", t.schedule]
    if t.rt_priority is not None:
        argv += ["--rt-priority", str(t.rt_priority)]
    if t.steps is not None:
        argv += ["--steps", str(t.steps)]
    if t.open:
        argv += ["--open"]
    if t.online and t.mode == "robust" and not t.realtime:
        argv += ["--psi-timeout", str(ONLINE_PSI_TIMEOUT)]
    for u in t.rerun_urls:
        argv += ["--rerun-url", u]
    return Process("allocator", tuple(argv))


def make_plan(t: Team, env: dict | None = None) -> LaunchPlan:
    """Two stages: the learner (robust mode) and the agents together (they need nothing from each other), then
    the allocator, which starts its steps once it sees the whole team (and the learner) alive."""
    first = []
    if t.mode == "robust":
        online = ["--online"] if t.online else []
        if t.online and t.refit_delay is not None:
            online += ["--refit-delay", str(t.refit_delay)]
        argv = [PROGRAM, "learner", "--scenario", t.scenario_file, "--seed", str(t.seed)] + online
        first.append(Process("learner", tuple(argv + _common(t, "learner"))))
    for rid in t.robot_ids:
        if rid not in t.skip_agent:
            argv = [PROGRAM, "agent", "--id", rid, "--scenario", t.scenario_file] + _common(t, rid)
            argv += ["--open"] if t.open else []  # their own safety filters hear the robots that join
            argv += ["--live-view"] if t.agent_view and t.rerun_urls else []
            first.append(Process(f"agent {rid}", tuple(argv)))
    return LaunchPlan(_router(t), (tuple(first), (_allocator(t),)), dict(env or {}))


def plan_from_args(args, scenario, endpoints: list, listen: list, recording_id: str, urls: list):
    """The plan of `mrta launch`'s arguments (argparse) and the launcher's choices: endpoints, recording, URLs."""
    from pathlib import Path

    from mrta.config import SCENARIO_DIR, resolve_path
    from mrta.wire.process import log_level

    out = Path(args.out) if args.out else Path("out") / scenario.name
    path = resolve_path(args.scenario).resolve()
    # a shipped scenario by its name (every install has it: the commands run on other hosts), else its full path
    shipped = path.parent == SCENARIO_DIR.resolve() and not Path(path.stem).exists()
    team = Team(
        scenario_file=path.stem if shipped else str(path),
        robot_ids=tuple(scenario.robot_ids),
        endpoints=tuple(endpoints),
        listen=tuple(listen),
        mode=args.mode,
        realtime=args.realtime,
        schedule=args.schedule,
        online=args.online,
        refit_delay=args.refit_delay,
        seed=args.seed,
        steps=args.steps,
        out=str(out),
        recording_id=recording_id,
        rerun_urls=tuple(urls),
        skip_agent=tuple(args.skip_agent),
        team=args.team,
        secure=args.secure,
        zenoh_config=args.zenoh_config,
        gossip_scouting=args.gossip_scouting,
        insecure=args.insecure,
        rt_priority=args.rt_priority,
        log_level=log_level(args),
        open=getattr(args, "open", False),
        agent_view=getattr(args, "agent_view", False),
    )
    env = {"MRTA_RERUN_URL": " ".join(urls), "MRTA_RECORDING_ID": recording_id} if urls else {}
    return make_plan(team, env)
