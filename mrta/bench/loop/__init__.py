"""`mrta bench loop`: the distributed system in real time on loopback: latency and achieved rate.

    mrta bench loop [--quick] [--json FILE] [--scenario FILE] [--seed N] [--secure] [--no-perturb] [--schedule S]

For each team (team4, team16, team32; --quick: team4 and team16; --scenario: that file alone) and each
allocator schedule (free, then event; --schedule: one of them) it starts a router, one `mrta agent
--realtime` process per robot and the allocator on 127.0.0.1, runs WARMUP s plus 15 s (--quick 5 s), and
tears everything down in every case.
The processes are the real commands with observers that note times (nodes.py), so the wire, the QoS and the
algorithm are untouched. It prints latency (state put to command arrival, split into its parts), step
compute, rates and CPU, the team's figures against a floor of bare zenoh processes (floor.py), and the
targets as PASS/MISS, never a failure. --secure also runs each team secured and prints the ratios;
--no-perturb skips the flood and stalled-subscriber runs; MRTA_BENCH_PROFILE=<node> profiles one node.
What each figure means, exactly: docs/performance.md sec. 6. The parts: runner.py (one team's processes),
nodes.py (the instrumented nodes), analysis.py (figures, targets, tables), sampler.py (CPU, memory).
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
    format_parts,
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
    run = dict(log=say, allocator_args=allocator_args, rt_priority=rt_priority)
    pairs = _measure_teams(files, duration, warmup, seed, observe, secure, schedules, floor, figures, run)
    if pairs:
        figures["secure"] = [tls for _, tls in pairs]
    results = figures["teams"]
    if not results:
        say("nothing measured")
        if json_path:
            Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        return figures
    event = _report(results, figures, pairs, floor, say)
    if perturb:
        _perturbations((event or results)[0], perturb, duration, warmup, seed, figures, run)
    figures["loadavg_end"] = os.getloadavg()
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        say(f"figures in {json_path}")
    return figures


def _measure_teams(files, duration, warmup, seed, observe, secure, schedules, floor, figures: dict, run: dict) -> list:
    """Each team once per schedule (figures["teams"]), its floor, its secured run: the (plain, secured) pairs."""
    say = run["log"]
    pairs: list = []
    for f in files:
        try:
            for schedule in schedules:
                plain = run_team(f, duration, warmup, seed, observe=observe, schedule=schedule, **run)
                figures["teams"].append(plain)
            if floor:
                figures.setdefault("floors", {})[plain["scenario"]] = _floor_of(f, duration, warmup, say)
            if secure:  # the event schedule's run (the last) against the same secured
                say(f"  {Path(f).stem}: the same team secured (mutual TLS, ACL)")
                pairs.append(
                    (
                        plain,
                        run_team(f, duration, warmup, seed, observe=observe, secure=True, **run),
                    )
                )
        except RuntimeError as exc:  # a team that could not be measured; the others still are
            say(f"  {Path(f).stem}: not measured: {exc}")
            figures["errors"].append({"file": f, "error": str(exc)})
    return pairs


def _report(results: list, figures: dict, pairs: list, floor: bool, say) -> list:
    """The tables and the targets (figures["targets"]) of the event schedule's runs, which it returns."""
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
    if event:
        say("where the latency goes (p50 ms; event schedule; the floor's echo answers at once, no project code):")
        say(format_parts(event, figures.get("floors", {})))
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
    return event


def _perturbations(ref: dict, perturb, duration, warmup, seed, figures: dict, run: dict) -> None:
    """Each perturbation case on the reference team's run, compared with it (figures["perturbations"])."""
    from mrta.bench.loop.perturb import compare

    say = run["log"]
    say("")
    say(
        f"perturbations of {ref['scenario']}, {ref['schedule']} schedule (issue 8: a flood of {20000} replayed states/s on one key; "
        f"issue 20: as many distinct states/s, a flooding member, and robot_info with two models in turn; "
        "a subscriber of mrta/<team>/** SIGSTOPped; the control: the member's flood on a key no one subscribes, "
        "its flooder's own CPU alone)"
    )
    figures["perturbations"] = {}
    for case in perturb:
        try:
            f = run_team(ref["file"], duration, warmup, seed, perturb=case, schedule=ref["schedule"], **run)
        except RuntimeError as exc:
            say(f"  {case}: not measured: {exc}")
            figures["errors"].append({"file": ref["file"], "perturb": case, "error": str(exc)})
            continue
        figures["perturbations"][case] = f
        line = compare(ref, case, f, figures["perturbations"].get("control_flood"))
        figures["targets"].append(line)
        say(line)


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
        schedules=SCHEDULES if getattr(args, "schedule", "both") == "both" else (args.schedule,),
    )
    return 1 if figures["errors"] else 0  # a miss of a target is not an error; a team not measured is
