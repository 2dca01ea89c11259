"""`mrta bench agent`: the CPU one real-time agent process spends per 30 Hz period, idle and commanded.

    mrta bench agent [--seconds S] [--scenario team16] [--json FILE]

At 64 robot processes on 2 cores the agents are the binding limit, so it measures CPU time, which a loaded
machine's wall clock would blur. It starts a router and one `mrta agent --realtime` (the scenario's robot
nearest the arena's centre: among neighbours, where its slow command passes its safety filter unchanged, as
the allocator's do) and plays the rest of the team from its own process: every other robot puts its state at
rest every period, on its state and cell keys; in the commanded phase a stand-in allocator answers each of
the agent's states with a command COMMAND_AFTER later. From /proc it prints, per period, the CPU of the
agent's main thread, zenoh's receive thread, its other threads and the whole process, next to an anchor
measured in the same run (a bare `time.sleep(dt)` loop: one wake-up), and the whole process against
TARGET_MS_PER_PERIOD (why that figure: docs/performance.md sec. 2).
"""

from __future__ import annotations

import math
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

TARGET_MS_PER_PERIOD = 0.6  # ms of CPU per period for the whole agent process, commanded (module doc)
READY_TIMEOUT = 60.0
COMMAND_AFTER = 0.005  # s from a state's receipt to its command: an allocator's step at 16 robots (issue 12)


def thread_cpu(pid: int) -> dict:
    """tid -> (thread name, seconds on a CPU) of every thread of process `pid` (Linux /proc: schedstat's
    nanoseconds, not stat's 10 ms ticks)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm", encoding="ascii", errors="replace") as fh:
                name = fh.read().strip()
            with open(f"/proc/{pid}/task/{tid}/schedstat", encoding="ascii") as fh:
                out[int(tid)] = (name, int(fh.read().split()[0]) / 1e9)
        except (OSError, IndexError, ValueError):
            continue
    return out


def per_period(pid: int, before: dict, after: dict, periods: float) -> dict:
    """ms of CPU per period by thread group: main (the thread of the pid), rx (zenoh's rx-*), other, total."""
    groups = {"main": 0.0, "rx": 0.0, "other": 0.0}
    names: dict = {}
    for tid, (name, t1) in after.items():
        t0 = before.get(tid, (name, 0.0))[1]
        g = "main" if tid == pid else "rx" if name.startswith("rx-") else "other"
        groups[g] += t1 - t0
        if g == "other":
            names[name] = names.get(name, 0.0) + 1e3 * (t1 - t0) / periods
    gone = sum(t for tid, (_, t) in before.items() if tid not in after)  # a thread that ended: its time is lost
    out = {g: 1e3 * v / periods for g, v in groups.items()}
    out["total"] = sum(out.values())
    out["threads_ended"] = gone
    out["others"] = {n: round(v, 3) for n, v in sorted(names.items(), key=lambda kv: -kv[1]) if v >= 0.005}
    return out


def sleep_anchor(dt: float, seconds: float) -> float:
    """ms of CPU per iteration of a bare `time.sleep(dt)` loop, in a fresh interpreter (one wake-up each)."""
    code = (
        "import time,sys\nn=int(float(sys.argv[2])/float(sys.argv[1]))\nt=time.process_time()\n"
        "for _ in range(n): time.sleep(float(sys.argv[1]))\nprint((time.process_time()-t)/n*1e3)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(dt), str(seconds)], capture_output=True, text=True, check=True
    )
    return float(out.stdout)


class Team:
    """The rest of the team, from this process: the others' states every period, commands when `commanding`."""

    def __init__(self, endpoint: str, scenario, robot_id: str):
        import zenoh

        from mrta.agents.cells import cell_of
        from mrta.sim.kinds import ROBOT_KINDS
        from mrta.wire import Command, Keys, RobotState, decode_sample, encode, new_instance
        from mrta.wire.session import put_options, zenoh_config

        self.dt, self.id = scenario.dt, robot_id
        keys = Keys("default")
        self.session = zenoh.open(zenoh_config("client", [endpoint]))
        self.instance = new_instance()
        self.token = self.session.liveliness().declare_token(keys.alive("allocator", "bench", self.instance))
        opts = put_options("state", False)
        self.puts = []  # (publisher on the state key, publisher on the cell key, robot, kind, pose)
        for r in scenario.robots:
            if r.id == robot_id:
                continue
            model = ROBOT_KINDS[r.kind]()
            x = model.pose_state(r.x, r.y, r.theta)
            self.puts.append(
                (
                    self.session.declare_publisher(keys.state(r.id), **opts),
                    self.session.declare_publisher(keys.near(r.id, cell_of(model.point(x))), **opts),
                    r.id,
                    r.kind,
                    tuple(x),
                )
            )
        self.commanding = False
        self.sent = 0
        self._seq = 0
        cmd_pub = self.session.declare_publisher(keys.cmd(robot_id), **put_options("cmd", False))
        u = (0.02, 0.05)  # slow, so the robot stays near its start over a run

        asked: queue.SimpleQueue = queue.SimpleQueue()  # (the seq of a state heard, when)

        def answer() -> None:  # COMMAND_AFTER after each state, as an allocator's step would
            while (item := asked.get()) is not None:
                seq, rx = item
                time.sleep(max(0.0, rx + COMMAND_AFTER - time.monotonic()))
                self._seq += 1
                cmd_pub.put(encode(Command(robot_id, -1, u, self.instance, self._seq, seq, time.time())))
                self.sent += 1

        def heard(sample) -> None:
            if self.commanding:
                asked.put((decode_sample(sample, RobotState).seq, time.monotonic()))

        self._asked = asked
        self._answerer = threading.Thread(target=answer, name="allocator", daemon=True)
        self._answerer.start()
        self.session.declare_subscriber(keys.state(robot_id), heard)
        self._state = (RobotState, encode)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="team", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        RobotState, encode = self._state
        seq, nxt = 0, time.monotonic()
        while not self._stop.is_set():
            seq += 1
            for pub, near, rid, kind, x in self.puts:
                payload = encode(RobotState(rid, -1, seq, time.monotonic(), kind, x, (0.0,) * len(x), (0.0, 0.0)))
                pub.put(payload)
                near.put(payload)
            nxt += self.dt
            self._stop.wait(max(0.0, nxt - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._asked.put(None)
        self._thread.join(timeout=2.0)
        self._answerer.join(timeout=2.0)
        self.session.close()


def measure(pid: int, seconds: float, dt: float) -> dict:
    before, t0 = thread_cpu(pid), time.monotonic()
    time.sleep(seconds)
    after, t1 = thread_cpu(pid), time.monotonic()
    return per_period(pid, before, after, (t1 - t0) / dt)


def run(seconds: float = 5.0, scenario_name: str = "team16", robot_id: str | None = None) -> dict:
    from mrta.config import load_scenario
    from mrta.launch.supervisor import Child
    from mrta.wire.session import loopback_endpoint

    scenario = load_scenario(scenario_name)
    robot_id = robot_id or min(scenario.robots, key=lambda r: math.hypot(r.x, r.y)).id
    dt = scenario.dt
    endpoint = loopback_endpoint()
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    cli = [sys.executable, "-m", "mrta.cli"]
    logdir = Path(tempfile.mkdtemp(prefix="mrta-bench-agent-"))
    router = Child("router", cli + ["router", "--listen", endpoint], env, echo=False, stderr=logdir / "router.log")
    team = agent = None
    try:
        router.wait_ready(READY_TIMEOUT)
        team = Team(endpoint, scenario, robot_id)
        agent = Child(
            "agent",
            cli + ["agent", "--id", robot_id, "--scenario", scenario_name, "--realtime", "--connect", endpoint],
            env,
            echo=False,
            stderr=logdir / "agent.log",
        )
        agent.wait_ready(READY_TIMEOUT)
        time.sleep(1.0)  # its cells subscribed, the neighbours heard
        pid = agent.proc.pid
        figures = {"idle": measure(pid, seconds, dt)}
        team.commanding = True
        time.sleep(1.0)
        sent0 = team.sent
        figures["commanded"] = measure(pid, seconds, dt)
        figures["commands_per_period"] = (team.sent - sent0) * dt / seconds
        team.commanding = False
    finally:
        if agent is not None:
            agent.stop()
        if team is not None:
            team.close()
        router.stop()
    figures["stats"] = agent.stats if agent is not None else None
    figures["sleep_anchor_ms"] = sleep_anchor(dt, min(seconds, 3.0))
    figures["loadavg"], figures["robot"] = os.getloadavg(), robot_id
    return figures


def report(f: dict, log=print) -> bool:
    log(
        f"{f.get('robot')}: load average {f['loadavg'][0]:.2f} {f['loadavg'][1]:.2f} {f['loadavg'][2]:.2f}; "
        f"a bare sleep loop's wake-up: {f['sleep_anchor_ms']:.3f} ms CPU"
    )
    log(f"{'ms CPU per period':<20}{'main':>8}{'rx':>8}{'other':>8}{'total':>8}{'total/wake-up':>15}")
    for phase in ("idle", "commanded"):
        p = f[phase]
        log(
            f"{phase:<20}{p['main']:8.3f}{p['rx']:8.3f}{p['other']:8.3f}{p['total']:8.3f}"
            f"{p['total'] / f['sleep_anchor_ms']:15.1f}   other: {p['others']}"
        )
    st = f.get("stats") or {}
    log(
        f"commands per period {f['commands_per_period']:.2f}; agent applied {st.get('applied')}, "
        f"stale {st.get('stale')}, states decoded {st.get('states_decoded')}, received {st.get('states_received')}, "
        f"corrected {st.get('corrected')}, cleared {st.get('cleared')}"
    )
    ok = f["commanded"]["total"] <= TARGET_MS_PER_PERIOD
    log(
        f"{'PASS' if ok else 'MISS'} agent process, commanded: {f['commanded']['total']:.3f} ms CPU per period "
        f"(target <= {TARGET_MS_PER_PERIOD})"
    )
    return ok


def main(args) -> int:
    figures = run(args.seconds or 5.0, args.scenario or "team16")
    report(figures)
    if getattr(args, "json", None):
        import json

        Path(args.json).write_text(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--scenario", default="team16")
    p.add_argument("--json", default=None)
    sys.exit(main(p.parse_args()))
