"""`mrta bench loop`: the distributed system in real time on loopback: latency and achieved rate.

    mrta bench loop [--quick] [--json FILE] [--scenario FILE] [--seed N]

For each team (deploy/scenarios/team4.toml, team16.toml, team32.toml: N robot
processes, unicycles and quadcopters, M = 4 or 8 go-to-goal tasks, no
disturbance; --quick: team4 and team16; --scenario: that file alone) it starts,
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
  callback. It includes the state's wait for the allocator's next tick: agents
  and allocator run free on their own 30 Hz clocks, so that wait is a fixed
  phase per robot anywhere in [0, dt) (`age`);
- age: the allocator's step start minus the used state's put time;
- reaction: Command arrival minus the step start: gather, rows, MIQP, safety
  filter, publish and transport, the part the allocator controls;
- rate: Commands that arrived per second per robot over the measured window
  (mean; `held` uses the slowest robot); period: the allocator's step-start
  intervals, p50 and p99; lost: commands sent that never arrived;
- MIQP median: the allocator's per-step solve time over the window;
- CPU load: busy share of all cores over the window (/proc/stat: every process
  on the machine, not only ours), and the CPU-seconds per second of the
  allocator, the agents (sum), the router and this process.

Targets (printed as PASS/MISS, never a failure): "30 Hz held with p99 latency
<= 5 ms at 16 robots"; held = every robot's command rate >= 0.98 / dt and period
p99 <= 1.5 dt. Printed for the latency as defined and for the reaction latency,
which leaves out the sampling wait that free-running clocks make up to a period.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

TEAMS = ("team4", "team16", "team32")
QUICK_TEAMS = ("team4", "team16")
DURATION = 15.0  # s measured per team
QUICK_DURATION = 5.0
WARMUP = 1.0  # s of allocator steps before the measured window (routes, first solves)
TARGET_HZ = 30.0
TARGET_P99_MS = 5.0
TARGET_ROBOTS = 16
HOOK_ENV = "MRTA_BENCH_LOOP_HOOK"  # the directory where the instrumented nodes write their records
READY_TIMEOUT = 120.0  # s for every child's ready line (32 imports on 2 cores take a while)
GRACE = 5.0  # s after SIGINT before SIGKILL (a loaded machine)
CLI = [sys.executable, "-m", "mrta.cli"]


# --- the instrumented allocator (a child process) ----------------------------------------------

def allocator_observers(path: str):
    """Observers (allocator.node.Observers) that record, per real-time step, the states used and the seqs sent.

    Each StepRecord gives the step's times, the (step, t, receipt time) of every state it used and the
    seq of every command it sent; at the end the records go atomically to `path` as JSON.
    """
    from allocator.node.node import Observers

    rec: dict = {"steps": [], "t0": None}

    def start(node) -> None:
        rec["t0"] = time.monotonic()  # run_realtime's own t0 is taken microseconds later

    def step(r) -> None:
        rec["steps"].append({"k": int(r.k), "t": float(r.t), "t_in": r.t_in, "t_out": r.t_out,
                             "seq0": int(r.seqs[0]) if r.seqs else -1, "seq1": int(r.seqs[-1]) + 1 if r.seqs else -1,
                             "ids": list(r.ids), "used": [list(u) for u in r.used], "miqp": float(r.miqp)})

    def end(node) -> None:
        rec["t_end"] = time.monotonic()
        rec["events"] = dict(node.events)
        rec["dropped"] = {f"{t}/{r}": n for (t, r), n in sorted(node.drops.snapshot().items())}
        rec["dt"] = node.dt
        tmp = f"{path}.tmp"
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(rec, fh)
        os.replace(tmp, path)

    return Observers(start=[start], step=[step], end=[end])


def agent_observers(records: dict, on_allocator_gone=None):
    """Observers (agents.agent.AgentObservers) that note when each state left and each command arrived.

    Each RobotState's (step, monotonic time just before the put) goes to records["pub"]; each
    valid command's (seq, arrival time in the zenoh callback, before decoding), stale or not, to
    records["rx"]; when the allocator's liveliness token goes away (its run is over)
    `on_allocator_gone()` is called, so the records are saved before the agent is asked to stop.
    """
    from agents.agent import AgentObservers

    pub, rx = records.setdefault("pub", []), records.setdefault("rx", [])
    return AgentObservers(state=[lambda msg, t: pub.append((int(msg.step), t))],
                          command=[lambda msg, t: rx.append((int(msg.seq), t))],
                          allocator_gone=[on_allocator_gone] if on_allocator_gone is not None else [])


def _dump_stacks_on_sigusr1() -> None:
    """A child that hangs at teardown gets SIGUSR1 before SIGKILL: its threads' stacks go to its log."""
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)


def _node_args(add_command, name: str, argv: list):
    """`mrta <name> <argv>` parsed by the node's own arguments (agents.command, allocator.node.command)."""
    import argparse

    parser = argparse.ArgumentParser(prog="mrta")
    add_command(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args([name, *argv])


def _allocator_child(argv: list) -> int:
    """`python -m mrta.bench.loop allocator <mrta allocator arguments>`."""
    from allocator.node.command import add_command
    from allocator.node.process import cmd_allocator

    _dump_stacks_on_sigusr1()
    args = _node_args(add_command, "allocator", argv)
    return cmd_allocator(args, observers=allocator_observers(str(Path(os.environ[HOOK_ENV]) / "allocator.json")),
                         plots=False)


def _agent_child(argv: list) -> int:
    """`python -m mrta.bench.loop agent --id ID <mrta agent arguments>`: the records go to <hook dir>/agent-ID.json."""
    from agents.agent import cmd_agent
    from agents.command import add_command

    _dump_stacks_on_sigusr1()
    args = _node_args(add_command, "agent", argv)
    path = Path(os.environ[HOOK_ENV]) / f"agent-{args.id}.json"
    records: dict = {"robot": args.id}
    lock = threading.Lock()

    def save() -> None:  # from the zenoh callback thread, then from the main thread at exit
        with lock:
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps(records))
            os.replace(tmp, path)

    try:  # saved when the run ends, whatever happens next
        return cmd_agent(args, observers=agent_observers(records, on_allocator_gone=save))
    finally:
        save()


# --- observer, CPU sampler --------------------------------------------------------

class _Observer:
    """An extra zenoh client that keeps every command sample (a check on what a third subscriber sees)."""

    def __init__(self, endpoint: str, team: str = "default"):
        import zenoh

        from mrta.wire import Keys
        from mrta.wire.session import zenoh_config

        keys = Keys(team)
        self.cmds: list = []
        self.session = zenoh.open(zenoh_config("client", [endpoint]))
        clock = time.monotonic
        self.session.declare_subscriber(keys.all_cmds, lambda s: self.cmds.append((clock(), s.payload.to_bytes())))

    def close(self) -> None:
        self.session.close()


def _proc_jiffies(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        return None


def _proc_rss_mb(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, IndexError, ValueError):
        return 0.0


def _cpu_times() -> tuple[int, int, int] | None:
    """(busy, total, steal) jiffies of all cores from /proc/stat (steal: taken by the hypervisor, counted busy)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            v = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    total = sum(v[:8])
    return total - idle, total, (v[7] if len(v) > 7 else 0)


def _mem_available_mb() -> float | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return None


class _Sampler:
    """Every `period` s: machine busy/total jiffies, each watched pid's CPU jiffies, RSS and MemAvailable."""

    def __init__(self, pids: dict, period: float = 0.25):
        self.pids = pids  # role -> [pid]
        self.period = period
        self.samples: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="cpu-sampler", daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        per = {role: [_proc_jiffies(p) for p in pids] for role, pids in self.pids.items()}
        rss = sum(_proc_rss_mb(p) for pids in self.pids.values() for p in pids)
        self.samples.append((time.monotonic(), _cpu_times(), per, rss, _mem_available_mb()))

    def _run(self) -> None:
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.period)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def window(self, t0: float, t1: float) -> dict:
        """CPU figures over the samples closest to [t0, t1]."""
        s = [x for x in self.samples if t0 - self.period <= x[0] <= t1 + self.period]
        if len(s) < 2:
            return {}
        a, b = s[0], s[-1]
        span = b[0] - a[0]
        hz = os.sysconf("SC_CLK_TCK")
        out = {"window_s": span, "cores": os.cpu_count()}
        if a[1] and b[1] and b[1][1] > a[1][1]:
            out["machine_busy_frac"] = (b[1][0] - a[1][0]) / (b[1][1] - a[1][1])
            out["steal_frac"] = (b[1][2] - a[1][2]) / (b[1][1] - a[1][1])
        for role in self.pids:
            tot = 0
            for ja, jb in zip(a[2][role], b[2][role]):
                if ja is not None and jb is not None:
                    tot += jb - ja
            out[f"{role}_cores"] = tot / hz / span if span > 0 else float("nan")
        if "machine_busy_frac" in out:  # what the rest of the machine (other jobs) used meanwhile
            ours = sum(out[f"{role}_cores"] for role in self.pids)
            out["others_cores"] = max(0.0, out["machine_busy_frac"] * (out["cores"] or 1) - ours)
        out["rss_mb_max"] = max(x[3] for x in s)
        avail = [x[4] for x in s if x[4] is not None]
        out["mem_available_mb_min"] = min(avail) if avail else None
        out["loadavg_end"] = os.getloadavg()
        return out


# --- analysis -----------------------------------------------------------------------------------

def _pct(a, q) -> float:
    a = np.asarray(a, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def analyse(hook: dict, agents: dict, warmup: float) -> dict:
    """The figures of one run from the allocator's step records and each agent's publish/arrival records.

    agents: {robot: {"pub": [(state step, publish time)], "rx": [(command seq, arrival time)]}}.
    """
    dt = float(hook["dt"])
    t0 = float(hook["t0"])
    pub = {(rid, int(k)): float(t) for rid, rec in agents.items() for k, t in rec.get("pub", ())}
    arrival = {}  # seq -> (robot, arrival time); the first arrival counts
    for rid, rec in agents.items():
        for seq, t in rec.get("rx", ()):
            arrival.setdefault(int(seq), (rid, float(t)))

    steps = [s for s in hook["steps"] if s["t"] >= warmup]
    if len(steps) < 2:
        raise RuntimeError(f"only {len(steps)} allocator steps in the measured window")
    span = steps[-1]["t"] - steps[0]["t"] + dt  # each step covers one period
    latency, age, reaction, compute, oneway, miqp = [], [], [], [], [], []
    unmatched = lost = 0
    per_robot: dict = {}
    for s in steps:
        start = t0 + s["t"]
        compute.append(s["t_out"] - start)
        miqp.append(s["miqp"])
        if s["seq1"] - s["seq0"] != len(s["ids"]):
            raise RuntimeError(f"step {s['k']}: {s['seq1'] - s['seq0']} commands for {len(s['ids'])} robots")
        for i, (rid, used) in enumerate(zip(s["ids"], s["used"])):
            if rid not in agents:  # no records from this agent (killed before it wrote them): not counted
                unmatched += 1
                continue
            per_robot.setdefault(rid, 0)
            cmd = arrival.get(s["seq0"] + i)
            if cmd is None:
                lost += 1
                continue
            if cmd[0] != rid:
                raise RuntimeError(f"command seq {s['seq0'] + i} was for {rid}, arrived at {cmd[0]}")
            per_robot[rid] += 1
            reaction.append(cmd[1] - start)
            t_pub = pub.get((rid, used[0])) if used is not None else None
            if t_pub is None:
                unmatched += 1
                continue
            latency.append(cmd[1] - t_pub)
            age.append(start - t_pub)
            oneway.append(used[2] - t_pub)
    if not per_robot:
        raise RuntimeError("no records from any agent: nothing to pair")
    period = np.diff(np.array([s["t"] for s in steps]))
    rates = np.array([per_robot[r] / span for r in per_robot])
    ms = 1e3
    return {
        "robots": len(per_robot), "robots_measured": len(per_robot), "dt": dt, "window_s": span,
        "steps": len(steps), "allocator_rate_hz": len(steps) / span,
        "rate_hz_per_robot_mean": float(rates.mean()), "rate_hz_per_robot_min": float(rates.min()),
        "period_ms_p50": _pct(period, 50) * ms, "period_ms_p99": _pct(period, 99) * ms,
        "period_ms_max": float(period.max()) * ms,
        "latency_ms_p50": _pct(latency, 50) * ms, "latency_ms_p99": _pct(latency, 99) * ms,
        "latency_ms_max": float(np.max(latency)) * ms if latency else float("nan"),
        "age_ms_p50": _pct(age, 50) * ms, "age_ms_p99": _pct(age, 99) * ms,
        "reaction_ms_p50": _pct(reaction, 50) * ms, "reaction_ms_p99": _pct(reaction, 99) * ms,
        "step_compute_ms_p50": _pct(compute, 50) * ms, "step_compute_ms_p99": _pct(compute, 99) * ms,
        "state_to_allocator_ms_p50": _pct(oneway, 50) * ms, "state_to_allocator_ms_p99": _pct(oneway, 99) * ms,
        "miqp_ms_median": float(np.nanmedian(miqp)) * ms, "miqp_ms_p99": _pct(miqp, 99) * ms,
        "commands": int(sum(per_robot.values())), "commands_lost": lost, "commands_unmatched": unmatched,
        "pairs": len(latency), "allocator_events": hook.get("events", {}), "dropped": hook.get("dropped", {}),
    }


# --- one team --------------------------------------------------------------------------------

def _child(name: str, argv: list, env: dict, logdir: Path):
    """A child of the bench: stdout kept (not echoed), stderr to <logdir>/<name>.log."""
    from mrta.launch.supervisor import Child

    return Child(name, argv, env, echo=False, stderr=logdir / f"{name}.log")


def run_team(scenario_file: str, duration: float, warmup: float = WARMUP, seed: int = 0, log=print,
             observe: bool = False, allocator_args=(), keep: bool = False) -> dict:
    """Start router, agents and allocator for one scenario; measure; tear down. Returns the figures.

    The children's logs and records go to a temporary directory, removed after a clean run
    (kept, and named in the figures, when `keep` is set or something went wrong).

    observe: also run the observer client (it adds a subscriber to every state and command)
    and report how many of the commands sent it saw. allocator_args: extra `mrta allocator`
    arguments (e.g. ["--config", FILE] to try other zenoh queue settings).
    """
    from mrta.config import load_scenario
    from mrta.launch.supervisor import require_ready, shutdown
    from mrta.wire.session import free_tcp_port

    sc = load_scenario(scenario_file)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    work = Path(tempfile.mkdtemp(prefix=f"mrta-bench-loop-{sc.name}-"))
    hook_path = work / "allocator.json"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1", MPLBACKEND="Agg",
               MRTA_LAUNCHER_PID=str(os.getpid()), **{HOOK_ENV: str(work)})
    env.pop("MRTA_RERUN_URL", None)
    steps = int(round((warmup + duration) / sc.dt))
    children: list = []
    observer = sampler = hook = None
    figures: dict = {"scenario": sc.name, "file": str(scenario_file), "robots": len(sc.robots),
                     "tasks": len(sc.tasks), "mode": "baseline", "duration_s": duration, "warmup_s": warmup,
                     "workdir": str(work), "mem_available_mb_start": _mem_available_mb()}
    node = [sys.executable, "-m", "mrta.bench.loop"]
    try:
        router = _child("router", CLI + ["router", "--listen", ep], env, work)
        children.append(router)
        router.wait_ready(30.0)
        if observe:
            observer = _Observer(ep)
        zen = ["--connect", ep]
        t_start = time.monotonic()
        agents = [_child(f"agent-{rid}", node + ["agent", "--id", rid, "--scenario", str(scenario_file),
                                                 "--realtime"] + zen, env, work) for rid in sc.robot_ids]
        children += agents
        require_ready(agents, READY_TIMEOUT)
        figures["agents_ready_s"] = time.monotonic() - t_start
        alloc = _child("allocator", node + ["allocator", "--scenario", str(scenario_file), "--mode", "baseline",
                                            "--realtime", "--seed", str(seed), "--steps", str(steps),
                                            "--out", str(work / "out")] + zen + list(allocator_args), env, work)
        children.append(alloc)
        sampler = _Sampler({"allocator": [alloc.proc.pid], "agents": [a.proc.pid for a in agents],
                            "router": [router.proc.pid], "bench": [os.getpid()]})
        alloc.wait_ready(READY_TIMEOUT)
        log(f"  {sc.name}: {len(agents)} agents ready in {figures['agents_ready_s']:.1f} s; "
            f"running {warmup + duration:g} s ({steps} steps)")
        deadline = time.monotonic() + warmup + duration + 60.0 + 2.0 * len(agents)
        while not hook_path.exists():
            if not alloc.running:
                raise RuntimeError(f"the allocator exited with status {alloc.proc.returncode} before the end "
                                   f"of its run:\n{alloc.stderr[-2000:]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the allocator did not finish its {steps} steps in time:\n{alloc.stderr[-2000:]}")
            time.sleep(0.1)
        sampler.stop()
        hook = json.loads(hook_path.read_text())
        figures["cpu"] = sampler.window(float(hook["t0"]) + warmup, float(hook["t_end"]))
        figures["agent_rss_mb_median"] = float(np.median([_proc_rss_mb(a.proc.pid) for a in agents]))
        try:
            alloc.proc.wait(timeout=30.0)  # it writes trace.csv and summary.json (no plots)
            figures["safety"] = json.loads((work / "out" / "summary.json").read_text()).get("safety")
        except (subprocess.TimeoutExpired, OSError, ValueError):
            pass
    finally:
        if sampler is not None:
            sampler.stop()
        # the allocator and the agents (which write their records as they exit), then the router
        bad = []
        for stage in ([c for c in children if c.name != "router"], [c for c in children if c.name == "router"]):
            bad += shutdown(stage, GRACE, dump_stacks=True, kill_group=True)
        if observer is not None:
            observer.close()
        if bad:
            figures["teardown_problems"] = bad
            log(f"  {sc.name}: teardown: {bad} (logs in {work})")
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
    if not keep and "teardown_problems" not in figures and len(records) == len(sc.robot_ids):
        import shutil

        shutil.rmtree(work, ignore_errors=True)
        figures["workdir"] = None
    return figures


# --- the table --------------------------------------------------------------------------------

def _cpu_text(f: dict) -> str:
    c = f.get("cpu", {})
    busy = c.get("machine_busy_frac")
    if busy is None:
        return "n/a"
    return (f"{100 * busy:.0f}% of {c.get('cores')} cores (alloc {c.get('allocator_cores', float('nan')):.2f}, "
            f"other jobs {c.get('others_cores', float('nan')):.2f})")


def format_table(results: list) -> str:
    head = ("robots", "rate Hz (target 30)", "period p99 ms", "latency p50 ms", "latency p99 ms",
            "MIQP median ms", "CPU load")
    rows = [head]
    for f in results:
        rows.append((str(f["robots"]), f"{f['rate_hz_per_robot_mean']:.1f}", f"{f['period_ms_p99']:.1f}",
                     f"{f['latency_ms_p50']:.1f}", f"{f['latency_ms_p99']:.1f}", f"{f['miqp_ms_median']:.2f}",
                     _cpu_text(f)))
    return _render(rows)


def format_detail(results: list) -> str:
    head = ("robots", "age p50/p99 ms", "reaction p50/p99 ms", "step compute p50/p99 ms", "period p50 ms",
            "agents/router/bench cores", "steal %", "lost cmds", "overruns", "RSS MB", "mem avail MB")
    rows = [head]
    for f in results:
        c = f.get("cpu", {})
        rows.append((str(f["robots"]), f"{f['age_ms_p50']:.1f} / {f['age_ms_p99']:.1f}",
                     f"{f['reaction_ms_p50']:.1f} / {f['reaction_ms_p99']:.1f}",
                     f"{f['step_compute_ms_p50']:.1f} / {f['step_compute_ms_p99']:.1f}",
                     f"{f['period_ms_p50']:.1f}",
                     f"{c.get('agents_cores', float('nan')):.2f} / {c.get('router_cores', float('nan')):.2f} / "
                     f"{c.get('bench_cores', float('nan')):.2f}",
                     f"{100 * c.get('steal_frac', float('nan')):.1f}",
                     f"{f['commands_lost']}/{f['commands'] + f['commands_lost']}",
                     str(f["allocator_events"].get("overruns", "?")), f"{c.get('rss_mb_max', 0):.0f}",
                     f"{c.get('mem_available_mb_min') or 0:.0f}"))
    return _render(rows)


def _render(rows: list) -> str:
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [" | ".join(c.rjust(w[i]) for i, c in enumerate(r)) for r in rows]
    lines.insert(1, "-+-".join("-" * x for x in w))
    return "\n".join(lines)


def held(f: dict) -> bool:
    """30 Hz held: every robot commanded at >= 98 % of 1/dt and the step period's p99 within 1.5 dt."""
    return f["rate_hz_per_robot_min"] >= 0.98 / f["dt"] and f["period_ms_p99"] <= 1.5e3 * f["dt"]


def targets(results: list) -> list:
    """The target lines (PASS/MISS), for the team of TARGET_ROBOTS robots if it was measured."""
    f = next((r for r in results if r["robots"] == TARGET_ROBOTS), None)
    if f is None:
        return [f"target: 30 Hz held with p99 latency <= {TARGET_P99_MS:g} ms at {TARGET_ROBOTS} robots: "
                f"not measured (no {TARGET_ROBOTS}-robot team in this run)"]
    ok = held(f)
    rate = f"rate {f['rate_hz_per_robot_min']:.1f} Hz min / period p99 {f['period_ms_p99']:.1f} ms"
    out = []
    for name, key in (("latency", "latency_ms_p99"), ("reaction latency (no sampling wait)", "reaction_ms_p99")):
        verdict = "PASS" if ok and f[key] <= TARGET_P99_MS else "MISS"
        out.append(f"target: 30 Hz held with p99 {name} <= {TARGET_P99_MS:g} ms at {TARGET_ROBOTS} robots: "
                   f"{rate} ({'held' if ok else 'not held'}), p99 {f[key]:.1f} ms -> {verdict}")
    return out


# --- entry points -------------------------------------------------------------------------------

def run_bench(teams, duration: float, warmup: float = WARMUP, seed: int = 0, json_path: str | None = None,
              out=None, observe: bool = False, allocator_args=()) -> dict:
    """Measure each team in turn, print the tables and targets; returns (and optionally writes) the figures."""
    from mrta.config import resolve_path

    out = out if out is not None else sys.stdout

    def say(text: str) -> None:
        out.write(text + "\n")
        out.flush()

    files = [str(resolve_path(t).resolve()) for t in teams]
    figures = {"duration_s": duration, "warmup_s": warmup, "target_hz": TARGET_HZ, "cores": os.cpu_count(),
               "loadavg_start": os.getloadavg(), "mem_available_mb_start": _mem_available_mb(), "teams": []}
    say(f"mrta bench loop: real time on loopback, baseline mode (no learner), {duration:g} s measured per team "
        f"after {warmup:g} s warm-up; load average at start {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    figures["errors"] = []
    for f in files:
        try:
            figures["teams"].append(run_team(f, duration, warmup, seed, log=say, observe=observe,
                                                allocator_args=allocator_args))
        except RuntimeError as exc:  # a team that could not be measured; the others still are
            say(f"  {Path(f).stem}: not measured: {exc}")
            figures["errors"].append({"file": f, "error": str(exc)})
    results = figures["teams"]
    if not results:
        say("nothing measured")
        if json_path:
            Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        return figures
    say("")
    say(format_table(results))
    say("")
    say("latency = state put -> its command at the agent = age + reaction; age = state put -> the allocator's "
        "step start (the sampling wait, in [0, dt) with free-running clocks); reaction = step start -> command "
        "at the agent; lost = commands sent that never arrived")
    say(format_detail(results))
    figures["targets"] = targets(results)
    for line in figures["targets"]:
        say(line)
    figures["loadavg_end"] = os.getloadavg()
    if json_path:
        Path(json_path).write_text(json.dumps(figures, indent=2, default=float))
        say(f"figures in {json_path}")
    return figures


def main(args) -> int:
    """`mrta bench loop` (mrta/cli.py): args.quick, args.seed, args.json, args.scenario."""
    scenario = getattr(args, "scenario", None)
    teams = [scenario] if scenario else list(QUICK_TEAMS if args.quick else TEAMS)
    duration = QUICK_DURATION if args.quick else DURATION
    figures = run_bench(teams, duration, WARMUP, getattr(args, "seed", 0) or 0, getattr(args, "json", None))
    return 1 if figures["errors"] else 0  # a miss of a target is not an error; a team not measured is


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] in ("allocator", "agent"):
        sys.exit((_allocator_child if sys.argv[1] == "allocator" else _agent_child)(sys.argv[2:]))
    sys.exit("usage: mrta bench loop  (python -m mrta.bench.loop allocator|agent ... are its instrumented nodes)")
