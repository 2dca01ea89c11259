"""The loop benchmark's runner: one team's router, agents and allocator as processes; measured; torn down."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mrta.bench.loop.analysis import analyse
from mrta.bench.loop.nodes import HOOK_ENV, PROFILE_ENV
from mrta.bench.loop.sampler import Sampler, mem_available_mb, proc_rollup_mb, proc_rss_mb, proc_status_mb
from mrta.sim.lazy import np  # numpy at first use: the instrumented agent nodes import this package

WARMUP = 1.0  # s of allocator steps before the measured window (routes, first solves)
READY_TIMEOUT = 120.0  # s for every child's ready line (32 imports on 2 cores take a while)
GRACE = 5.0  # s after SIGINT before SIGKILL (a loaded machine)
CLI = [sys.executable, "-m", "mrta.cli"]


class CommandObserver:
    """An extra zenoh client that keeps every command sample (a check on what a third subscriber sees)."""

    def __init__(self, endpoint: str, team: str = "default", config_file: str | None = None):
        import zenoh

        from mrta.wire import Keys
        from mrta.wire.session import zenoh_config

        keys = Keys(team)
        self.cmds: list = []
        self.session = zenoh.open(zenoh_config("client", [endpoint], (), config_file))
        clock = time.monotonic
        self.session.declare_subscriber(keys.all_cmds, lambda s: self.cmds.append((clock(), s.payload.to_bytes())))

    def close(self) -> None:
        self.session.close()


def _child(name: str, argv: list, env: dict, logdir: Path):
    """A child of the bench: stdout kept (not echoed), stderr to <logdir>/<name>.log."""
    from mrta.launch.supervisor import Child

    return Child(name, argv, env, echo=False, stderr=logdir / f"{name}.log")


def _states_heard(agents, dt: float) -> float | None:
    """The median over the agents of the states their guards took from their rings per period (their exit
    stats: states_received over the run), or None without stats (no guard, or killed)."""
    rates = []
    for a in agents:
        for line in a.out:
            if line.startswith("stats "):
                st = json.loads(line[6:])
                if "states_received" in st and st["ended_at"] > st["started_at"]:
                    rates.append(st["states_received"] * dt / (st["ended_at"] - st["started_at"]))
    return float(np.median(rates)) if rates else None


def run_team(
    scenario_file: str,
    duration: float,
    warmup: float = WARMUP,
    seed: int = 0,
    log=print,
    observe: bool = False,
    allocator_args=(),
    keep: bool = False,
    secure: bool = False,
    perturb: str | None = None,
    schedule: str = "event",
    rt_priority: int | None = None,
) -> dict:
    """Start router, agents and allocator for one scenario; measure; tear down. Returns the figures.

    The children's logs and records go to a temporary directory, removed after a clean run
    (kept, and named in the figures, when `keep` is set or something went wrong).

    observe: also run the observer client (it adds a subscriber to every state and command)
    and report how many of the commands sent it saw. allocator_args: extra `mrta allocator`
    arguments (e.g. ["--config", FILE] to try other zenoh queue settings). secure: the same
    team secured (`mrta secure init` into the work directory): the router on TLS only with the
    team's ACL, every process with its own certificate (`--secure DIR`). perturb: one of
    mrta.bench.loop.perturb.CASES (a flood of replayed states, a stalled subscriber) for the whole
    run (not with secure: they connect in plaintext). schedule: the allocator's (`--schedule event|free`).
    rt_priority: the allocator and the router at that real-time priority (`--rt-priority`), the agents not.
    """
    from mrta.config import load_scenario
    from mrta.launch.supervisor import require_ready, shutdown
    from mrta.wire.session import free_tcp_port

    sc = load_scenario(scenario_file)
    ep = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
    work = Path(tempfile.mkdtemp(prefix=f"mrta-bench-loop-{sc.name}-"))
    ids: dict = {}  # process name -> its identity flags

    def identity(name: str) -> list:
        return ids.get(name, [])

    if secure:
        from mrta.secure.layout import init

        init(work / "team", sc)
        ids = {n: ["--secure", str(work / "team"), "--name", n] for n in ["router", "allocator", *sc.robot_ids]}
    hook_path = work / "allocator.json"
    env = dict(
        os.environ,
        OPENBLAS_NUM_THREADS="1",
        PYTHONUNBUFFERED="1",
        MPLBACKEND="Agg",
        MRTA_LAUNCHER_PID=str(os.getpid()),
        **{HOOK_ENV: str(work)},
    )
    env.pop("MRTA_RERUN_URL", None)
    steps = int(round((warmup + duration) / sc.dt))
    children: list = []
    observer = sampler = hook = pert = None
    figures: dict = {
        "scenario": sc.name,
        "file": str(scenario_file),
        "robots": len(sc.robots),
        "tasks": len(sc.tasks),
        "mode": "baseline",
        "secure": secure,
        "schedule": schedule,
        "rt_priority": rt_priority,
        "duration_s": duration,
        "warmup_s": warmup,
        "workdir": str(work),
        "mem_available_mb_start": mem_available_mb(),
    }
    node = [sys.executable, "-m", "mrta.bench.loop"]
    prio = [] if rt_priority is None else ["--rt-priority", str(rt_priority)]
    try:
        router = _child("router", CLI + ["router", "--listen", ep] + prio + identity("router"), env, work)
        children.append(router)
        router.wait_ready(30.0)
        if observe:
            observer = CommandObserver(ep, config_file=str(work / "team" / "viewer.json5") if secure else None)
        zen = ["--connect", ep]
        t_start = time.monotonic()
        agents = [
            _child(
                f"agent-{rid}",
                node + ["agent", "--id", rid, "--scenario", str(scenario_file), "--realtime"] + zen + identity(rid),
                env,
                work,
            )
            for rid in sc.robot_ids
        ]
        children += agents
        require_ready(agents, READY_TIMEOUT)
        figures["agents_ready_s"] = time.monotonic() - t_start
        alloc = _child(
            "allocator",
            node
            + [
                "allocator",
                "--scenario",
                str(scenario_file),
                "--mode",
                "baseline",
                "--realtime",
                "--seed",
                str(seed),
                "--steps",
                str(steps),
                "--out",
                str(work / "out"),
                "--schedule",
                schedule,
            ]
            + zen
            + prio
            + identity("allocator")
            + list(allocator_args),
            env,
            work,
        )
        children.append(alloc)
        sampler = Sampler(
            {
                "allocator": [alloc.proc.pid],
                "agents": [a.proc.pid for a in agents],
                "router": [router.proc.pid],
                "bench": [os.getpid()],
            }
        )
        alloc.wait_ready(READY_TIMEOUT)
        if perturb is not None:
            from mrta.bench.loop import perturb as perturbations

            pert = perturbations.start(perturb, ep, "default", sc.robot_ids[0], env, work)
            figures["perturbation"] = perturb
        log(
            f"  {sc.name} ({schedule} schedule): {len(agents)} agents ready in {figures['agents_ready_s']:.1f} s; "
            f"running {warmup + duration:g} s ({steps} steps)"
        )
        deadline = time.monotonic() + warmup + duration + 60.0 + 2.0 * len(agents)
        while not hook_path.exists():
            if not alloc.running:
                raise RuntimeError(
                    f"the allocator exited with status {alloc.proc.returncode} before the end "
                    f"of its run:\n{alloc.stderr[-2000:]}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError(f"the allocator did not finish its {steps} steps in time:\n{alloc.stderr[-2000:]}")
            time.sleep(0.1)
        sampler.stop()
        if pert is not None:
            figures.update(pert.close())
            pert = None
        hook = json.loads(hook_path.read_text())
        figures["cpu"] = sampler.window(float(hook["t0"]) + warmup, float(hook["t_end"]))
        figures["agent_rss_mb_median"] = float(np.median([proc_rss_mb(a.proc.pid) for a in agents]))
        hwm = [proc_status_mb(a.proc.pid, "VmHWM") for a in agents]
        figures["agent_hwm_mb_median"] = float(np.median([h for h in hwm if h is not None] or [np.nan]))
        rollups = [r for r in (proc_rollup_mb(a.proc.pid) for a in agents) if r]
        for key in ("pss", "private"):
            figures[f"agent_{key}_mb_median"] = float(np.median([r[key] for r in rollups] or [np.nan]))
        try:
            alloc.proc.wait(timeout=30.0)  # it writes trace.csv and summary.json (no plots)
            figures["safety"] = json.loads((work / "out" / "summary.json").read_text()).get("safety")
        except (subprocess.TimeoutExpired, OSError, ValueError):
            pass
    finally:
        if sampler is not None:
            sampler.stop()
        if pert is not None:
            pert.close()
        # the allocator and the agents (which write their records as they exit), then the router
        bad = []
        for stage in ([c for c in children if c.name != "router"], [c for c in children if c.name == "router"]):
            bad += shutdown(stage, GRACE, dump_stacks=True, kill_group=True)
        if observer is not None:
            observer.close()
        if bad:
            figures["teardown_problems"] = bad
            log(f"  {sc.name}: teardown: {bad} (logs in {work})")
    heard = _states_heard(agents, sc.dt)
    if heard is not None:
        figures["agent_states_heard_per_period_median"] = heard
        log(f"  {sc.name}: an agent's guard took {heard:.1f} states a period from its rings (median over the agents)")
    records = {}
    for rid in sc.robot_ids:
        try:
            records[rid] = json.loads((work / f"agent-{rid}.json").read_text())
        except (OSError, ValueError):
            log(f"  {sc.name}: no records from agent {rid}")
    figures.update({k: v for k, v in analyse(hook, records, warmup).items() if k != "robots"})
    if observer is not None:
        from mrta.wire import Command, WireError, decode

        seen = set()
        for _, payload in observer.cmds:
            try:
                seen.add(decode(payload, Command).seq)
            except WireError:
                pass
        sent = {s["seq0"] + i for s in hook["steps"] if s["t"] >= warmup for i in range(len(s["ids"]))}
        figures["observer_commands_lost"] = len(sent - seen)
    if os.environ.get(PROFILE_ENV):  # a profile is kept for reading
        keep = True
        log(f"  {sc.name}: profile of {os.environ[PROFILE_ENV]} in {work / (os.environ[PROFILE_ENV] + '.prof')}")
    if not keep and "teardown_problems" not in figures and len(records) == len(sc.robot_ids):
        import shutil

        shutil.rmtree(work, ignore_errors=True)
        figures["workdir"] = None
    return figures
