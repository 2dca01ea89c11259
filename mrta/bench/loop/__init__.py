"""`mrta bench loop`: the distributed system in real time on loopback: latency and achieved rate.

    mrta bench loop [--quick] [--json FILE] [--scenario FILE] [--seed N] [--secure] [--no-perturb]

For each team (deploy/scenarios/team4.toml, team16.toml, team32.toml: N robot
processes, unicycles and quadcopters, M = 4 or 8 go-to-goal tasks, no
disturbance; --quick: team4 and team16; --scenario: that file alone), once
with each allocator schedule (`--schedule free`, then `event`), it starts,
all on 127.0.0.1:

- a router (`mrta router`, its own process);
- one agent process per robot, all at once: `mrta agent --realtime`, run as
  `python -m mrta.bench.loop agent ...`;
- the allocator, `mrta allocator --realtime --mode baseline` (baseline: no
  learner), run as `python -m mrta.bench.loop allocator ...`;

lets the allocator run WARMUP s plus the measured duration (15 s; --quick 5 s)
and tears everything down (SIGINT, then SIGKILL of the process groups) in every
case, errors included. The `python -m mrta.bench.loop` wrappers are the same
commands with observers that note times (`allocator_observers`,
`agent_observers`): the allocator notes, per step, which RobotState of each
robot the step used (its period counter) and the seq of each Command it sent;
an agent notes when each of its states was put and when each command arrived.
The wire format, the QoS and the algorithm are untouched, and no extra
subscriber loads the router.

Definitions (one clock: CLOCK_MONOTONIC, which all processes on a host share):
- latency (state -> command): per Command, from the agent putting the
  RobotState that the allocator's step used (exact pairing through the period
  counter and the seq, no guessing) to that Command arriving in the agent's
  callback. It includes the state's wait for the allocator's step (`age`):
  with the free schedule agents and allocator run on their own 30 Hz clocks,
  so that wait is a fixed phase per robot anywhere in [0, dt); with the event
  schedule the agents align their clocks to the allocator's step grid and the
  step starts once the team's states are in, so it is the agents' lead plus
  the wait for the team's last state;
- age: the allocator's step start minus the used state's put time; to allocator: its
  receipt in the allocator's inbox (decoded, checked) minus the put time, the state's transit;
- after grid: the step start minus its grid point (free schedule: the timer's wake-up; event
  schedule: that, or the wait for the team's last state, up to the deadline);
- reaction: Command arrival minus the step start: gather, rows, MIQP, safety
  filter, publish and transport, the part the allocator controls; step compute:
  the step start to its commands, allocation and trace row done, of which solve is
  the step start to its inputs known and send the putting of its commands;
- rate: Commands that arrived per second per robot over the measured window
  (mean; `held` uses the slowest robot); period: the allocator's step-start
  intervals, p50 and p99; lost: commands sent that never arrived;
- late: the share of robot-steps stepped from the state the previous step
  had used (the event schedule's deadline passed without a fresh one);
- MIQP median: the allocator's per-step solve time over the window;
- heard: the states an agent's guard took from its rings per period (median over the agents, from their
  exit stats; in real time only its neighbourhood's: agents/guard.py);
- CPU load: busy share of all cores over the window (/proc/stat: every process
  on the machine, not only ours), and the CPU-seconds per second of the
  allocator, the agents (sum), the router and this process.

The floor: after each team's runs, the same number of bare zenoh processes with the team's traffic shape and
no project code (floor.py); the team's event-schedule figures are also judged against it: at 16 robots latency
p50 <= floor p50 + 2 ms and p99 <= 1.2x floor p99 with the rate held, at 64 robots the slowest robot's command
rate >= 0.9x the floor's and no command lost.

Targets (printed as PASS/MISS, never a failure, for the event schedule's runs): "30 Hz held with p99 latency
<= 5 ms at 16 robots", step compute p99 <= 3 ms at 16 robots, 30 Hz held with no
lost command at 64 robots (--scenario team64); held = every robot's command rate >= 0.98 / dt and period
p99 <= 1.5 dt. Printed for the latency as defined and for the reaction latency,
which leaves out the sampling wait that free-running clocks make up to a period.

--no-perturb: the perturbations (a flood, a stalled subscriber: two more runs of the first team, sec. below)
are skipped.

--secure: each team is also run secured right after its plain run (`mrta
secure init` into the work directory; the router on TLS only with the ACL,
every process with its own certificate) and the two compared: rate and latency
p50/p99 as secured/plain ratios, with a PASS/MISS line per team.

MRTA_BENCH_PROFILE=<robot id> (or =allocator) runs that one node under cProfile; its statistics are
written to <work directory>/<node>.prof (the path is printed), and the work directory is kept.

The parts: runner.py (one team's processes, start to teardown), nodes.py (the
instrumented nodes and their observers), analysis.py (pairing, figures,
targets, tables), sampler.py (CPU and memory from /proc).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from mrta.bench.loop.analysis import (  # noqa: F401  (the benchmark's API)
    TARGET_HZ,
    TARGET_P99_MS,
    TARGET_ROBOTS,
    analyse,
    format_detail,
    format_secure,
    format_table,
    held,
    scale_targets,
    secure_targets,
    targets,
)
from mrta.bench.loop.floor import floor_targets, run_floor
from mrta.bench.loop.runner import WARMUP, run_team
from mrta.bench.loop.sampler import mem_available_mb

TEAMS = ("team4", "team16", "team32")
QUICK_TEAMS = ("team4", "team16")
DURATION = 15.0  # s measured per team
QUICK_DURATION = 5.0
SCHEDULES = ("free", "event")  # each team with both allocator schedules (mrta allocator --schedule), in this order


def run_bench(
    teams,
    duration: float,
    warmup: float = WARMUP,
    seed: int = 0,
    json_path: str | None = None,
    out=None,
    observe: bool = False,
    allocator_args=(),
    secure: bool = False,
    perturb=(),
    schedules=SCHEDULES,
    rt_priority: int | None = None,
    floor: bool = True,
) -> dict:
    """Measure each team in turn, once per allocator schedule, print the tables and targets (those of the
    event schedule's runs); returns (and optionally writes) the figures.

    secure: each team also secured (mutual TLS, one certificate per process, the ACL), right after
    its plain run (the last schedule's), and the two compared (figures["secure"], the ratios and their targets).
    perturb: cases of mrta.bench.loop.perturb (flood, stall) run again on the first team measured and
    compared with its unperturbed run (rate, period p99, lost commands; PASS/MISS). rt_priority: every run's
    allocator and router at that real-time priority (SCHED_FIFO), the agents at normal priority. floor: each
    team's floor too (mrta.bench.loop.floor: bare zenoh processes with its traffic), right after its runs.
    """
    from mrta.config import resolve_path

    out = out if out is not None else sys.stdout

    def say(text: str) -> None:
        out.write(text + "\n")
        out.flush()

    files = [str(resolve_path(t).resolve()) for t in teams]
    figures = {
        "duration_s": duration,
        "warmup_s": warmup,
        "target_hz": TARGET_HZ,
        "cores": os.cpu_count(),
        "loadavg_start": os.getloadavg(),
        "mem_available_mb_start": mem_available_mb(),
        "teams": [],
        "rt_priority": rt_priority,
    }
    say(
        f"mrta bench loop: real time on loopback, baseline mode (no learner), {duration:g} s measured per team "
        f"after {warmup:g} s warm-up; load average at start {' '.join(f'{x:.2f}' for x in os.getloadavg())}"
        + (
            ""
            if rt_priority is None
            else f"; allocator and router at real-time priority {rt_priority} "
            "(SCHED_FIFO; their logs say if it was not granted)"
        )
    )
    figures["errors"] = []
    pairs = []
    for f in files:
        try:
            for schedule in schedules:
                plain = run_team(
                    f,
                    duration,
                    warmup,
                    seed,
                    log=say,
                    observe=observe,
                    allocator_args=allocator_args,
                    schedule=schedule,
                    rt_priority=rt_priority,
                )
                figures["teams"].append(plain)
            if floor:
                figures.setdefault("floors", {})[plain["scenario"]] = _floor_of(f, duration, warmup, say)
            if secure:  # the event schedule's run (the last) against the same secured
                say(f"  {Path(f).stem}: the same team secured (mutual TLS, ACL)")
                pairs.append(
                    (
                        plain,
                        run_team(
                            f,
                            duration,
                            warmup,
                            seed,
                            log=say,
                            observe=observe,
                            allocator_args=allocator_args,
                            secure=True,
                            rt_priority=rt_priority,
                        ),
                    )
                )
        except RuntimeError as exc:  # a team that could not be measured; the others still are
            say(f"  {Path(f).stem}: not measured: {exc}")
            figures["errors"].append({"file": f, "error": str(exc)})
    if pairs:
        figures["secure"] = [tls for _, tls in pairs]
    results = figures["teams"]
    if not results:
        say("nothing measured")
        if json_path:
            Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        return figures
    say("")
    say(format_table(results))
    say("")
    say(
        "latency = state put -> its command at the agent = age + reaction; age = state put -> the allocator's "
        "step start (the sampling wait: in [0, dt) with the free schedule; with the event schedule the agents' "
        "lead plus the wait for the team's last state); to allocator = state put -> in the allocator's inbox; "
        "after grid = step start - its grid point; "
        "reaction = step start -> command at the agent; solve = step start -> its inputs known, send = putting "
        "its commands; late = "
        "robot-steps from the state the previous step used; lost = commands sent that never arrived"
    )
    say(format_detail(results))
    event = [r for r in results if r["schedule"] == "event"]
    say("targets: the event schedule's runs (the free schedule's are the reference, same team, same run)")
    figures["targets"] = targets(event) + scale_targets(event)
    for team in event if floor else ():
        figures["targets"] += floor_targets(team, figures.get("floors", {}).get(team["scenario"], {}))
    if pairs:
        say("")
        say("plain against secured, the same team in the same run (ratio = secured / plain):")
        say(format_secure(pairs))
        figures["targets"] += secure_targets(pairs)
    for line in figures["targets"]:
        say(line)
    if perturb:
        from mrta.bench.loop.perturb import compare

        ref = (event or results)[0]
        say("")
        say(
            f"perturbations of {ref['scenario']}, {ref['schedule']} schedule (issue 8: a flood of {20000} replayed states/s on one key; "
            f"a subscriber of mrta/<team>/** SIGSTOPped for the whole run)"
        )
        figures["perturbations"] = {}
        for case in perturb:
            try:
                f = run_team(
                    ref["file"],
                    duration,
                    warmup,
                    seed,
                    log=say,
                    allocator_args=allocator_args,
                    perturb=case,
                    schedule=ref["schedule"],
                    rt_priority=rt_priority,
                )
            except RuntimeError as exc:
                say(f"  {case}: not measured: {exc}")
                figures["errors"].append({"file": ref["file"], "perturb": case, "error": str(exc)})
                continue
            figures["perturbations"][case] = f
            line = compare(ref, case, f)
            figures["targets"].append(line)
            say(line)
    figures["loadavg_end"] = os.getloadavg()
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        say(f"figures in {json_path}")
    return figures


def _floor_of(scenario_file: str, duration: float, warmup: float, say) -> dict:
    """The floor for one team (its robot ids and dt), printed as one line; {} if it could not be measured."""
    from mrta.config import load_scenario

    sc = load_scenario(scenario_file)
    try:
        f = run_floor(sc.robot_ids, sc.dt, duration, warmup, log=say)
    except RuntimeError as exc:
        say(f"  floor of {sc.name}: not measured: {exc}")
        return {}
    say(
        f"  floor of {sc.name}: latency p50 {f.get('latency_ms_p50', float('nan')):.1f} ms, p99 "
        f"{f.get('latency_ms_p99', float('nan')):.1f} ms, slowest robot {f.get('rate_hz_per_robot_min', 0):.1f} Hz"
    )
    return f


def main(args) -> int:
    """`mrta bench loop` (mrta/cli.py): args.quick, args.seed, args.json, args.scenario."""
    scenario = getattr(args, "scenario", None)
    teams = [scenario] if scenario else list(QUICK_TEAMS if args.quick else TEAMS)
    duration = QUICK_DURATION if args.quick else DURATION
    from mrta.bench.loop.perturb import CASES
    from mrta.run import kernels

    kernels.compile_in_child()  # an allocator compiling under its agents' load misses its start
    figures = run_bench(
        teams,
        duration,
        WARMUP,
        getattr(args, "seed", 0) or 0,
        getattr(args, "json", None),
        secure=getattr(args, "secure", False),
        perturb=() if getattr(args, "no_perturb", False) else CASES,
        rt_priority=getattr(args, "rt_priority", None),
    )
    return 1 if figures["errors"] else 0  # a miss of a target is not an error; a team not measured is
