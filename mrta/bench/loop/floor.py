"""The loop's floor: what bare zenoh processes with the team's traffic achieve on this host, in the same run.

A router, one process per robot and an echo allocator (floor_node.py: zenoh and msgpack only, no project
code) with the team's shape: N states of a RobotState's size on a grid of dt, the answer to each step one
command of a Command's size per robot, the step started once the period's states are in or Timing.event_deadline
after its grid point, the same zenoh settings as the team's sessions. The team's figures are then judged as
ratios to the floor's (`floor_targets`), not against absolute figures a 2-core host shared by 17 or 65 Python
processes may never reach.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from mrta.sim.lazy import np

NODE = Path(__file__).with_name("floor_node.py")
READY_TIMEOUT = 120.0  # s: 65 Python processes importing zenoh on 2 cores
GRACE = 5.0
# The targets (issue 24): 16 robots p50 within 2 ms of the floor's, p99 within 1.2x; 64 robots the slowest
# robot's command rate at least 0.9x the floor's and nothing lost.
P50_MARGIN_MS = 2.0
P99_FACTOR = 1.2
RATE_FACTOR = 0.9


def _message_sizes() -> tuple[int, int]:
    """Bytes of a typical encoded RobotState and Command (what the team puts), for the floor's payloads."""
    from mrta.wire import Command, RobotState, encode

    state = RobotState("r10", 1000, 1000, 33.0, "unicycle", (0.1, -0.2, 1.0), (0.01, 0.02, 0.3), (0.1, 0.5))
    cmd = Command("r10", -1, (0.1, 0.5), "a1b2c3d4e5f6", 1000, 1000, 12345.678, 0.004)
    return len(encode(state)), len(encode(cmd))


def _zenoh_settings(mode: str, connect=(), listen=()) -> dict:
    """The keys the team's sessions set (mrta.wire.session.required_settings), plus mode and endpoints."""
    from mrta.wire.session import required_settings

    out = {key: value for key, (value, _) in required_settings().items()}
    out["mode"] = mode
    if connect:
        out["connect/endpoints"] = list(connect)
    if listen:
        out["listen/endpoints"] = list(listen)
    return out


def _percentile(values, q: float) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def analyse_floor(robots: dict, dt: float, warmup_steps: int, steps: int, echo: dict | None = None) -> dict:
    """Latency (state put -> each command answering it, at the robot) and command rates over the measured steps;
    with the echo's records its parts: age (state put -> the echo's step start), echo (its start -> its last put)
    and reaction (its start -> the command at the robot), over the states of the period each step answered.

    robots: {id: {"puts": [(k, t)], "rx": [(k, t)]}} as the floor's robots wrote them; echo: {"sent": [(k, states
    in, start, last put)]}.
    """
    latencies, rates, lost = [], [], 0
    span = (steps - warmup_steps) * dt
    starts = {int(k): (t0, t1) for k, _, t0, t1 in (echo or {}).get("sent", ()) if k >= warmup_steps}
    parts: dict = {"age": [], "reaction": []}
    for rec in robots.values():
        put = {int(k): t for k, t in rec["puts"] if k >= warmup_steps}
        got = [(int(k), t) for k, t in rec["rx"] if int(k) in put]  # a late state may be answered twice
        latencies += [t - put[k] for k, t in got]
        rates.append(len(got) / span)
        lost += len(put.keys() - {k for k, _ in got})
        for k, t in got:
            if k in starts and starts[k][0] >= put[k]:  # answered by the step of its own period
                parts["age"].append(starts[k][0] - put[k])
                parts["reaction"].append(t - starts[k][0])
    ms = 1e3
    return {
        "robots": len(robots),
        "age_ms_p50": _percentile(parts["age"], 50) * ms,
        "reaction_ms_p50": _percentile(parts["reaction"], 50) * ms,
        "echo_ms_p50": _percentile([t1 - t0 for t0, t1 in starts.values()], 50) * ms,
        "latency_ms_p50": _percentile(latencies, 50) * ms,
        "latency_ms_p99": _percentile(latencies, 99) * ms,
        "rate_hz_per_robot_mean": float(np.mean(rates)) if rates else 0.0,
        "rate_hz_per_robot_min": float(np.min(rates)) if rates else 0.0,
        "unanswered": lost,
    }


def run_floor(ids, dt: float, duration: float, warmup: float, log=print) -> dict:
    """Start the floor's router, robots and echo allocator; run warmup + duration; tear down; the figures."""
    from mrta.bench.loop.sampler import Sampler
    from mrta.launch.supervisor import Child, require_ready, shutdown
    from mrta.wire.session import LEAN_RUNTIME, RUNTIME_ENV, free_tcp_port
    from mrta.wire.timing import Timing

    work = Path(tempfile.mkdtemp(prefix="mrta-bench-floor-"))
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    state_bytes, command_bytes = _message_sizes()
    steps = int(round((warmup + duration) / dt))
    common = {"dt": dt, "steps": steps, "go": str(work / "go")}
    env = {k: v for k, v in os.environ.items() if not k.startswith("MRTA_")}
    children: list = []
    sampler = None

    def start(name: str, role: str, settings: dict, child_env: dict) -> Child:
        path = work / f"{name}.json"
        path.write_text(json.dumps({**common, **settings, "out": str(work / f"{name}.out.json")}))
        child = Child(name, [sys.executable, str(NODE), role, str(path)], child_env, echo=False)
        children.append(child)
        return child

    try:
        router = start("router", "router", {"zenoh": _zenoh_settings("router", listen=[ep])}, env)
        router.wait_ready(30.0)
        client = _zenoh_settings("client", connect=[ep])
        robot_env = dict(env, **{RUNTIME_ENV: LEAN_RUNTIME})  # as `mrta agent` asks for
        robots = [
            start(f"robot-{rid}", "robot", {"id": rid, "state_bytes": state_bytes, "zenoh": client}, robot_env)
            for rid in ids
        ]
        echo = start(
            "echo",
            "echo",
            {"ids": list(ids), "wait": Timing.of(dt).event_deadline, "command_bytes": command_bytes, "zenoh": client},
            env,
        )
        require_ready([*robots, echo], READY_TIMEOUT)
        sampler = Sampler(
            {"robots": [c.proc.pid for c in robots], "echo": [echo.proc.pid], "router": [router.proc.pid]}
        )
        time.sleep(0.5)  # routes
        t0 = time.monotonic() + 0.2
        (work / "go.tmp").write_text(repr(t0))
        os.replace(work / "go.tmp", work / "go")
        log(f"  floor ({len(ids)} bare zenoh robots, an echo allocator): running {warmup + duration:g} s")
        time.sleep(max(0.0, t0 + steps * dt + 1.0 - time.monotonic()))
        sampler.stop()
        cpu = sampler.window(t0 + warmup, t0 + steps * dt)  # each role's CPU over the measured steps
        deadline = time.monotonic() + 30.0
        while any(c.running for c in [*robots, echo]) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        if sampler is not None:
            sampler.stop()
        bad = shutdown([c for c in children if c.name != "router"], GRACE, kill_group=True)
        bad += shutdown([c for c in children if c.name == "router"], GRACE, kill_group=True)
    records, imported, echo_rec = {}, set(), None
    for name in ["router", "echo", *(f"robot-{rid}" for rid in ids)]:
        try:
            rec = json.loads((work / f"{name}.out.json").read_text())
        except (OSError, ValueError):
            log(f"  floor: no records from {name}")
            continue
        imported.update(rec.pop("project_modules", []))
        if name.startswith("robot-"):
            records[name[len("robot-") :]] = rec
        elif name == "echo":
            echo_rec = rec
    figures = analyse_floor(records, dt, int(round(warmup / dt)), steps, echo_rec) if records else {}
    figures["project_modules"] = sorted(imported)
    figures["cpu"] = cpu
    if bad or len(records) != len(ids):
        figures["workdir"] = str(work)
    else:
        shutil.rmtree(work, ignore_errors=True)
    return figures


def cpu_per_period(team: dict, floor: dict) -> str:
    """Each process's CPU per period of dt, team against floor: the median robot process (an agent, a floor robot),
    the allocator against the echo, and the router, in ms (CPU time over the measured window / its periods)."""
    dt_ms, n = team["dt"] * 1e3, max(team["robots"], 1)
    tc, fc = team.get("cpu", {}), floor.get("cpu", {})
    nan = float("nan")

    def ms(cores) -> str:
        return f"{cores * dt_ms:.2f}"

    return (
        f"a robot's process {ms(tc.get('agents_cores', nan) / n)} ms vs floor {ms(fc.get('robots_cores', nan) / n)}, "
        f"the allocator {ms(tc.get('allocator_cores', nan))} vs the echo {ms(fc.get('echo_cores', nan))}, the router "
        f"{ms(tc.get('router_cores', nan))} vs {ms(fc.get('router_cores', nan))} (all {ms(tc.get('agents_cores', nan) + tc.get('allocator_cores', nan) + tc.get('router_cores', nan))} vs "
        f"{ms(fc.get('robots_cores', nan) + fc.get('echo_cores', nan) + fc.get('router_cores', nan))} ms a period)"
    )


def floor_targets(team: dict, floor: dict) -> list:
    """PASS/MISS lines for one team's event-schedule run against its floor (the same run, the same host)."""
    if not floor or "latency_ms_p50" not in floor:
        return [f"MISS  {team['scenario']}: no floor measured"]
    name, n = team["scenario"], team["robots"]
    ratio = (
        f"latency p50 {team['latency_ms_p50']:.1f} ms vs floor {floor['latency_ms_p50']:.1f} "
        f"(+{team['latency_ms_p50'] - floor['latency_ms_p50']:.1f} ms), p99 {team['latency_ms_p99']:.1f} vs "
        f"{floor['latency_ms_p99']:.1f} ({team['latency_ms_p99'] / floor['latency_ms_p99']:.2f}x); slowest robot "
        f"{team['rate_hz_per_robot_min']:.1f} Hz vs {floor['rate_hz_per_robot_min']:.1f} "
        f"({team['rate_hz_per_robot_min'] / max(floor['rate_hz_per_robot_min'], 1e-9):.2f}x)"
    )
    out = [f"info  {name} against its floor: {ratio}", f"info  {name} CPU per period: {cpu_per_period(team, floor)}"]
    if n == 16:
        p50 = team["latency_ms_p50"] <= floor["latency_ms_p50"] + P50_MARGIN_MS
        p99 = team["latency_ms_p99"] <= P99_FACTOR * floor["latency_ms_p99"]
        rate = team["rate_hz_per_robot_min"] >= 0.98 / team["dt"]
        out.append(
            f"{'PASS' if p50 and p99 and rate else 'MISS'}  {name}: latency p50 <= floor + {P50_MARGIN_MS:g} ms "
            f"({'yes' if p50 else 'no'}), p99 <= {P99_FACTOR:g}x floor ({'yes' if p99 else 'no'}), "
            f"rate held ({'yes' if rate else 'no'})"
        )
    if n == 64:
        rate = team["rate_hz_per_robot_min"] >= RATE_FACTOR * floor["rate_hz_per_robot_min"]
        lost = team.get("commands_lost", 0) == 0
        out.append(
            f"{'PASS' if rate and lost else 'MISS'}  {name}: slowest robot's rate >= {RATE_FACTOR:g}x the floor's "
            f"({'yes' if rate else 'no'}), 0 lost ({'yes' if lost else 'no'})"
        )
    return out
