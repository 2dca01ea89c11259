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

    sc = load_scenario(scenario_file)
    work = Path(tempfile.mkdtemp(prefix=f"mrta-bench-loop-{sc.name}-"))
    run = _TeamRun(sc, str(scenario_file), work, secure, rt_priority, int(round((warmup + duration) / sc.dt)))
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
    try:
        run.start(figures, observe, seed, schedule, allocator_args, perturb, log)
        log(
            f"  {sc.name} ({schedule} schedule): {len(run.agents)} agents ready in {figures['agents_ready_s']:.1f} s; "
            f"running {warmup + duration:g} s ({run.steps} steps)"
        )
        run.wait_done(warmup + duration + 60.0 + 2.0 * len(run.agents))
        run.measure(figures, warmup)
    finally:
        run.teardown(figures, log)
    return _results(run, figures, warmup, keep, log)


class _TeamRun:
    """One team of the bench: its work directory, its children (router, agents, allocator) and what watches them."""

    def __init__(self, sc, scenario_file: str, work: Path, secure: bool, rt_priority: int | None, steps: int):
        from mrta.wire.session import free_tcp_port

        self.sc, self.scenario_file, self.work, self.secure, self.steps = sc, scenario_file, work, secure, steps
        self.ep = f"{'tls' if secure else 'tcp'}/127.0.0.1:{free_tcp_port()}"
        self.ids: dict = {}  # process name -> its identity flags
        if secure:
            from mrta.secure.layout import init

            init(work / "team", sc)
            self.ids = {
                n: ["--secure", str(work / "team"), "--name", n] for n in ["router", "allocator", *sc.robot_ids]
            }
        self.hook_path = work / "allocator.json"
        self.env = dict(
            os.environ,
            OPENBLAS_NUM_THREADS="1",
            PYTHONUNBUFFERED="1",
            MPLBACKEND="Agg",
            MRTA_LAUNCHER_PID=str(os.getpid()),
            **{HOOK_ENV: str(work)},
        )
        self.env.pop("MRTA_RERUN_URL", None)
        self.prio = [] if rt_priority is None else ["--rt-priority", str(rt_priority)]
        self.children: list = []
        self.agents: list = []
        self.alloc = self.observer = self.sampler = self.hook = self.pert = None

    def identity(self, name: str) -> list:
        return self.ids.get(name, [])

    def start(self, figures: dict, observe: bool, seed: int, schedule: str, allocator_args, perturb, log) -> None:
        """The router, then the agents (awaited), then the allocator (awaited) and the sampler of their CPU."""
        from mrta.launch.supervisor import require_ready

        sc, work, ep, env = self.sc, self.work, self.ep, self.env
        node = [sys.executable, "-m", "mrta.bench.loop"]
        budgets = ["--budgets", self.scenario_file]  # what `mrta launch --realtime` gives its router
        argv = CLI + ["router", "--listen", ep, *budgets] + self.prio + self.identity("router")
        router = _child("router", argv, env, work)
        self.children.append(router)
        router.wait_ready(30.0)
        if observe:
            self.observer = CommandObserver(
                ep, config_file=str(work / "team" / "viewer.json5") if self.secure else None
            )
        zen = ["--connect", ep]
        t_start = time.monotonic()
        self.agents = [
            _child(
                f"agent-{rid}",
                node
                + ["agent", "--id", rid, "--scenario", self.scenario_file, "--realtime"]
                + zen
                + self.identity(rid),
                env,
                work,
            )
            for rid in sc.robot_ids
        ]
        self.children += self.agents
        require_ready(self.agents, READY_TIMEOUT)
        figures["agents_ready_s"] = time.monotonic() - t_start
        argv = ["allocator", "--scenario", self.scenario_file, "--mode", "baseline", "--realtime", "--seed", str(seed)]
        argv += ["--steps", str(self.steps), "--out", str(work / "out"), "--schedule", schedule]
        argv += zen + self.prio + self.identity("allocator") + list(allocator_args)
        self.alloc = alloc = _child("allocator", node + argv, env, work)
        self.children.append(alloc)
        self.sampler = Sampler(
            {
                "allocator": [alloc.proc.pid],
                "agents": [a.proc.pid for a in self.agents],
                "router": [router.proc.pid],
                "bench": [os.getpid()],
            }
        )
        alloc.wait_ready(READY_TIMEOUT)
        if perturb is not None:
            from mrta.bench.loop import perturb as perturbations

            self.pert = perturbations.start(perturb, ep, "default", sc.robot_ids[0], env, work)
            figures["perturbation"] = perturb

    def wait_done(self, seconds: float) -> None:
        """Until the allocator wrote its hook file (its run is over); RuntimeError if it exits first or is late."""
        alloc, deadline = self.alloc, time.monotonic() + seconds
        while not self.hook_path.exists():
            if not alloc.running:
                raise RuntimeError(
                    f"the allocator exited with status {alloc.proc.returncode} before the end "
                    f"of its run:\n{alloc.stderr[-2000:]}"
                )
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"the allocator did not finish its {self.steps} steps in time:\n{alloc.stderr[-2000:]}"
                )
            time.sleep(0.1)

    def measure(self, figures: dict, warmup: float) -> None:
        """CPU over the measured window, the agents' memory, the allocator's safety figures."""
        self.sampler.stop()
        if self.pert is not None:
            figures.update(self.pert.close())
            self.pert = None
        self.hook = hook = json.loads(self.hook_path.read_text())
        agents = self.agents
        figures["cpu"] = self.sampler.window(float(hook["t0"]) + warmup, float(hook["t_end"]))
        figures["agent_rss_mb_median"] = float(np.median([proc_rss_mb(a.proc.pid) for a in agents]))
        hwm = [proc_status_mb(a.proc.pid, "VmHWM") for a in agents]
        figures["agent_hwm_mb_median"] = float(np.median([h for h in hwm if h is not None] or [np.nan]))
        rollups = [r for r in (proc_rollup_mb(a.proc.pid) for a in agents) if r]
        for key in ("pss", "private"):
            figures[f"agent_{key}_mb_median"] = float(np.median([r[key] for r in rollups] or [np.nan]))
        try:
            self.alloc.proc.wait(timeout=30.0)  # it writes trace.csv and summary.json (no plots)
            figures["safety"] = json.loads((self.work / "out" / "summary.json").read_text()).get("safety")
        except (subprocess.TimeoutExpired, OSError, ValueError):
            pass

    def teardown(self, figures: dict, log) -> None:
        from mrta.launch.supervisor import shutdown

        if self.sampler is not None:
            self.sampler.stop()
        if self.pert is not None:
            self.pert.close()
        # the allocator and the agents (which write their records as they exit), then the router
        bad = []
        children = self.children
        for stage in ([c for c in children if c.name != "router"], [c for c in children if c.name == "router"]):
            bad += shutdown(stage, GRACE, dump_stacks=True, kill_group=True)
        if self.observer is not None:
            self.observer.close()
        if bad:
            figures["teardown_problems"] = bad
            log(f"  {self.sc.name}: teardown: {bad} (logs in {self.work})")


def _results(run: _TeamRun, figures: dict, warmup: float, keep: bool, log) -> dict:
    """The figures of a finished run from the agents' records and the allocator's hook; the work directory
    removed after a clean run."""
    sc, work, hook = run.sc, run.work, run.hook
    heard = _states_heard(run.agents, sc.dt)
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
    if figures.get("flood_t0") is not None:  # a flood on and off in turn: the team's rates in each
        from mrta.bench.loop.phases import phase_rates

        figures["phases"] = phase_rates(hook, records, figures, warmup)
    if run.observer is not None:
        from mrta.wire import Command, WireError, decode

        seen = set()
        for _, payload in run.observer.cmds:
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
