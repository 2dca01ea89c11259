"""Fault tolerance of the distributed system: real processes over a loopback zenoh router, real time.

One small fixture scenario per fault (dora-rs style), written into tmp_path:

- `kill -9` of a robot: the allocator drops it within one control period of
  its liveliness DELETE (plus a stated scheduling margin), and another robot
  takes over its task;
- `kill -9` of the allocator: every robot is at zero velocity within its
  watchdog time (plus margin) and stays there; a *hung* allocator (SIGSTOP: its
  liveliness token stays, its commands stop) is caught by the watchdog alone;
- the learner killed and restarted (robust mode): the commands never stop
  (no gap longer than a few periods), the allocator says it falls back, and
  uses the learner's Psi again after the restart;
- malformed payloads on every topic and on the liveliness keys: counted and
  dropped by every receiver, nobody crashes, nobody moves on them;
- the same kinds of fault scripted (`mrta launch --faults`, docs/faults.md),
  measured by the launcher itself (its summary.json "faults").

Every process is `python -m mrta.cli <command> --connect tcp/127.0.0.1:PORT`
to a router that is a session of this test process (multicast and gossip off);
the test's own client session records what crosses the network, stamped with
its monotonic clock at receipt. The `cluster` fixture kills whatever is left.
"""

from __future__ import annotations

import ast
import json
import math
import signal
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from kit import READY_GUARD

from mrta.launch.supervisor import Child, shutdown
from mrta.run.trace import load_trace
from mrta.wire import (
    MAX_PAYLOAD_BYTES,
    Allocation,
    Command,
    Heartbeat,
    Keys,
    Psi,
    RobotState,
    Specializations,
    decode,
    encode,
)
from mrta.wire.tasks import TaskOp, TaskReply

DT = 0.033  # s, the fixture scenarios' control period
# s: how long a test waits for an event before it fails (a hang guard: hundreds of periods, never a speed
# bound; the events come in well under a second on a quiet machine, a few s at load 14 on 2 cores)
HANG_GUARD = 30.0
# allocator steps (or robot states) a test waits for where it needs "some steps": counted, never timed
K_STEPS = 15
ROBOTS = ("r1", "r2", "r3")


# --- fixture scenarios -------------------------------------------------------------------------

_HEAD = """\
name = "{name}"
duration = {duration}
dt = {dt}
beta = 1.0

[miqp]
C = 1000.0
l = 0.001
kappa = 10000.0
delta_max = 10.0

[gamma]
kind = "linear"
gain = 0.08

[learner]
collect_steps = 300   # a short a-priori drive: the learner is ready in about a second
"""


def write_scenario(tmp_path: Path, name: str, tasks: list, duration: float = 60.0, disturbance: bool = False) -> Path:
    """Three unicycles on the right facing -x, the goals ~2.2 m away on the left (~10 s of driving)."""
    text = _HEAD.format(name=name, duration=duration, dt=DT)
    for rid, y in zip(ROBOTS, (0.5, 0.0, -0.5)):
        text += f'\n[[robots]]\nid = "{rid}"\nkind = "unicycle"\nx = 1.2\ny = {y}\ntheta = 3.14159\n'
    for tid, (gx, gy), pi_star in tasks:
        text += f'\n[[tasks]]\nid = "{tid}"\ngoal = [{gx}, {gy}]\npi_star = {pi_star}\n'
    if disturbance:
        text += (
            '\n[[disturbances]]\nid = "slope"\nx_min = -1.6\nx_max = 0.6\ny_min = -1.0\ny_max = 1.0\n'
            'a = 0.02\naffects = ["unicycle"]\n'
        )
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


# Two tasks for three robots: t1 wants two thirds of the team, t2 one third, so exactly one
# robot holds t2; with two robots left the pi term (C = 1000) makes them split 1 + 1.
TWO_TASKS = [("t1", (-1.0, 0.4), 0.6667), ("t2", (-1.0, -0.4), 0.3333)]
THREE_TASKS = [("t1", (-1.0, 0.6), 0.3333), ("t2", (-1.1, 0.0), 0.3333), ("t3", (-1.0, -0.6), 0.3333)]


# --- processes -----------------------------------------------------------------------------------


class Recorder:
    """Everything the test's session hears: (monotonic receipt time, key, decoded message or kind)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.rows: dict[str, list] = {}
        self.bad: list = []  # messages of the system itself that did not decode: a bug

    def sub(self, session, key: str, cls, name: str) -> None:
        self.rows.setdefault(name, [])

        def cb(sample, cls=cls, name=name):
            t = time.monotonic()
            try:
                msg = decode(sample.payload.to_bytes(), cls, str(sample.key_expr))  # key checked too
            except Exception as exc:
                with self.lock:
                    self.bad.append((name, str(sample.key_expr), repr(exc)))
                return
            with self.lock:
                self.rows[name].append((t, str(sample.key_expr), msg))

        session.declare_subscriber(key, cb)

    def sub_alive(self, session, key: str, name: str = "alive") -> None:
        self.rows.setdefault(name, [])

        def cb(sample, name=name):
            t = time.monotonic()
            with self.lock:
                self.rows[name].append((t, str(sample.key_expr), str(sample.kind).rsplit(".", 1)[-1]))

        session.liveliness().declare_subscriber(key, cb, history=True)

    def get(self, name: str, since: float = -math.inf, until: float = math.inf) -> list:
        with self.lock:
            return [r for r in self.rows[name] if since <= r[0] <= until]

    def wait_for(self, name: str, pred, since: float = -math.inf, timeout: float = HANG_GUARD):
        """The first row (t, key, msg) received at or after `since` satisfying pred, waiting up to timeout."""
        deadline = time.monotonic() + timeout
        seen = 0
        while True:
            with self.lock:
                rows = self.rows[name][seen:]
                seen += len(rows)
            for r in rows:
                if r[0] >= since and pred(r):
                    return r
            if time.monotonic() > deadline:
                pytest.fail(f"no {name} message as expected within {timeout} s")
            time.sleep(0.01)

    def wait_count(
        self, name: str, n: int, pred=lambda r: True, since: float = -math.inf, timeout: float = HANG_GUARD
    ) -> float:
        """The receipt time of the n-th row received at or after `since` satisfying pred (hang guard: timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            rows = [r for r in self.get(name, since=since) if pred(r)]
            if len(rows) >= n:
                return rows[n - 1][0]
            if time.monotonic() > deadline:
                pytest.fail(f"only {len(rows)} of {n} {name} messages as expected within {timeout} s")
            time.sleep(0.01)


class Cluster:
    """A router (a session of this process), the test's client session, and the children started."""

    def __init__(self, tmp_path: Path, start, env: dict):
        import zenoh

        from mrta.wire.session import loopback_endpoint, open_router, zenoh_config

        self.tmp = tmp_path
        self.ep = loopback_endpoint()
        self.router = open_router(self.ep)
        self.session = zenoh.open(zenoh_config("client", [self.ep]))
        self.keys = Keys()
        self.rec = Recorder()
        self.procs: list[Child] = []
        self.env = dict(env, MRTA_CACHE=str(tmp_path / "cache"))
        self._start = start

    def spawn(self, args: list, name: str) -> Child:
        p = self._start(args + ["--connect", self.ep], name, self.env)
        self.procs.append(p)
        return p

    def agents(self, scenario: Path, *extra: str) -> dict:
        agents = {
            r: self.spawn(["agent", "--id", r, "--scenario", str(scenario), "--realtime", *extra], r) for r in ROBOTS
        }
        for a in agents.values():
            a.wait_ready(READY_GUARD)
        return agents

    def allocator(self, scenario: Path, *extra: str, steps: int = 3000) -> Child:
        return self.spawn(
            [
                "allocator",
                "--scenario",
                str(scenario),
                "--realtime",
                "--steps",
                str(steps),
                "--out",
                str(self.tmp / "out"),
                *extra,
            ],
            "allocator",
        ).wait_ready(READY_GUARD)

    def learner(self, scenario: Path, name: str = "learner") -> Child:
        return self.spawn(["learner", "--scenario", str(scenario), "--realtime"], name).wait_ready(
            60.0
        )  # the team's mode

    def close(self) -> None:
        shutdown(self.procs, 3.0)  # SIGKILL also ends a SIGSTOPped process
        try:
            self.session.close()
        finally:
            self.router.close()


@pytest.fixture
def cluster(tmp_path, mrta_child, child_env):
    c = Cluster(tmp_path, mrta_child, child_env)
    try:
        yield c
    finally:
        c.close()
    assert all(not p.running for p in c.procs)


def _summary(tmp_path: Path) -> dict:
    return json.loads((tmp_path / "out" / "summary.json").read_text())


def _gaps(times) -> np.ndarray:
    return np.diff(np.sort(np.asarray(times)))


# --- 1. a robot killed -------------------------------------------------------------------------------


def _not_from_starvation(dropped: dict) -> dict:
    """The drops a genuine team cannot explain. A budget counts on the receiver's clock, so an allocator starved
    of CPU takes a backlog of genuine states and Psi in at once, over budget (seen at load 60: 20 and 8 of them);
    and a Psi is checked against the newest state the allocator has taken in, so a starved allocator drops a
    genuine Psi of a state more than AHEAD_BASE ahead of it as implausible (seen: 1)."""
    return {k: n for k, n in dropped.items() if not (k.endswith("/over_budget") or k == "psi/implausible")}


def test_kill9_robot_is_dropped_within_a_step_and_its_task_taken_over(cluster, tmp_path):
    """Counted by steps, not timed: the test's own liveliness subscriber sees the DELETE of the killed
    robot's token; the allocator drops a member in its liveliness callback, before its next step, so of
    the allocations received after that DELETE at most the one of the step in progress (and one more, for
    the allocator hearing the DELETE a little after this test: both hear it from the same router) still
    has the robot, and every later one is without it. (Its states stop too, but the allocator would leave
    it out for that only after --state-max-age, 0.5 s = 15 steps: more than two steps is another path.)"""
    sc = write_scenario(tmp_path, "kill_robot", TWO_TASKS)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    rec.sub(cluster.session, keys.specialization, Specializations, "spec")
    rec.sub_alive(cluster.session, keys.all_alive("agent"))
    agents = cluster.agents(sc)
    alloc = cluster.allocator(sc, "--mode", "baseline")

    first = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3)
    t_drive = rec.wait_count("alloc", K_STEPS, since=first[0])  # some steps of driving
    _, _, a = rec.wait_for("alloc", lambda r: True, since=t_drive)
    holders = {m: [r for r, top in zip(a.robots, a.top) if top == m] for m in a.tasks}
    assert sorted(len(v) for v in holders.values()) == [1, 2], a  # pi* = (2/3, 1/3)
    victim = holders["t2"][0]
    task = "t2"

    t_kill = time.monotonic()
    agents[victim].kill()
    t_del = rec.wait_for("alive", lambda r: f"/agent/{victim}/" in r[1] and r[2] == "DELETE", since=t_kill)[0]
    t_drop, _, _ = rec.wait_for("alloc", lambda r: victim not in r[2].robots, since=t_kill)
    with_victim = [r for r in rec.get("alloc", since=t_del) if victim in r[2].robots]
    print(
        f"\nkill -9 {victim}: liveliness DELETE seen {1e3 * (t_del - t_kill):.1f} ms after the kill; "
        f"{len(with_victim)} allocations with it after the DELETE, the first without it "
        f"{1e3 * (t_drop - t_del):.1f} ms after the DELETE"
    )
    assert len(with_victim) <= 2, f"{len(with_victim)} allocations still with {victim} after its DELETE"
    assert [r for r in rec.get("alloc", since=t_drop) if victim in r[2].robots] == []  # out for good

    # the remaining robots take over its task: a later allocation gives t2 to another robot, with s > 0
    t_take, _, took = rec.wait_for("alloc", lambda r: task in r[2].top, since=t_drop)
    heir = took.robots[took.top.index(task)]
    assert heir != victim and len(took.robots) == 2
    spec = rec.wait_for("spec", lambda r: r[2].t == took.t, since=t_take - 0.5)[2]
    s = spec.s[spec.robots.index(heir)][spec.tasks.index(task)]
    print(f"{task} taken over by {heir} (s = {s:.3f}) {1e3 * (t_take - t_drop):.0f} ms after the drop")
    assert s > 0

    assert alloc.stop() == 0 and all(agents[r].stop() == 0 for r in ROBOTS if r != victim)
    ev = _summary(tmp_path)["allocator_events"]
    assert ev["robots_left"] == 1 and ev["robots_joined"] == 3
    assert _not_from_starvation(ev["dropped"]) == {}, ev["dropped"]
    assert f"robot {victim} left" in alloc.stderr
    assert rec.bad == []  # everything the system published decoded, on the right key


def _instance_of(row) -> str:
    return row[1].rsplit("/", 1)[1]


def _old_or_new(seq: int, old: tuple, new: int) -> str:
    """Which life sent a state of the replaced robot, by its seq: each life counts up from its own random start
    (agents/node/loop.py SEQ_START), so its seqs stay near where it started."""
    return "old" if abs(seq - old[1]) < abs(seq - new) else "new"


def test_hung_robot_replaced_by_a_new_process_is_commanded_within_a_second_and_keeps_it(cluster, tmp_path):
    """Membership by instance, real processes (issue 20; the issue's r4 is r3 here). The old r3 hangs (SIGSTOP)
    with its token alive (a lease of 600 s: its DELETE comes when this test kills it, not when the lease
    runs out, so the order of events is the test's); a new r3 process starts. Counted, never timed: of the
    allocations after the new r3's first state, at most one second's worth (1 / dt) come before a command
    answers a state of the new r3. Then the old one resumes (SIGCONT: its late states reach the allocator)
    and is killed (its DELETE): every command to r3 from the takeover on answers a state of the new life,
    the allocations keep r3, and the allocator never says r3 left."""
    victim = ROBOTS[-1]
    sc = write_scenario(tmp_path, "replace_robot", THREE_TASKS)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    rec.sub(cluster.session, keys.state(victim), RobotState, "state")
    rec.sub(cluster.session, keys.cmd(victim), Command, "cmd")
    rec.sub_alive(cluster.session, keys.all_alive("agent"))
    long_lease = tmp_path / "long_lease.json5"
    long_lease.write_text("{transport: {link: {tx: {lease: 600000}}}}\n", encoding="utf-8")

    def agent(rid: str, name: str, *extra: str) -> Child:
        return cluster.spawn(["agent", "--id", rid, "--scenario", str(sc), "--realtime", *extra], name)

    agents = {r: agent(r, r) for r in ROBOTS[:-1]}
    old = agent(victim, f"{victim}-old", "--config", str(long_lease))
    for a in (*agents.values(), old):
        a.wait_ready(READY_GUARD)
    alloc = cluster.allocator(sc, "--mode", "baseline")
    first = rec.wait_for("alloc", lambda r: victim in r[2].robots)
    old_token = rec.wait_for("alive", lambda r: f"/agent/{victim}/" in r[1] and r[2] == "PUT")
    rec.wait_count("alloc", K_STEPS, since=first[0])

    old.send(signal.SIGSTOP)  # hung: its token stays (the lease), its states stop
    t_stop = time.monotonic()
    rec.wait_count("alloc", K_STEPS, since=t_stop)  # what it sent before the stop has arrived
    old_seqs = sorted(r[2].seq for r in rec.get("state"))
    old_range = (old_seqs[0], old_seqs[-1])

    t_spawn = time.monotonic()
    new = agent(victim, f"{victim}-new").wait_ready(READY_GUARD)
    new_token = rec.wait_for("alive", lambda r: f"/agent/{victim}/" in r[1] and r[2] == "PUT", since=t_spawn)
    assert _instance_of(new_token) != _instance_of(old_token)
    t_new, _, st = rec.wait_for("state", lambda r: True, since=t_spawn)  # the old one is stopped: the new one's
    new_start = st.seq
    assert old_range[1] + 10**6 < new_start or new_start + 10**6 < old_range[0], "the lives' seqs overlap"
    t_cmd = rec.wait_for("cmd", lambda r: _old_or_new(r[2].answers, old_range, new_start) == "new", since=t_new)[0]
    before = rec.get("alloc", since=t_new, until=t_cmd)
    print(
        f"\n{victim} replaced: the new life commanded {len(before)} allocations after its first state "
        f"({1e3 * (t_cmd - t_new):.0f} ms)"
    )
    assert len(before) <= round(1.0 / DT), f"{len(before)} allocations before the new {victim} was commanded"

    old.send(signal.SIGCONT)  # the old one wakes up: its late states go to the allocator
    t_cont = time.monotonic()
    rec.wait_count("state", K_STEPS, lambda r: _old_or_new(r[2].seq, old_range, new_start) == "old", since=t_cont)
    old.kill()  # its token's DELETE
    t_del = rec.wait_for("alive", lambda r: r[1] == old_token[1] and r[2] == "DELETE", since=t_cont)[0]
    t_end = rec.wait_count("alloc", K_STEPS, since=t_del)
    rec.wait_count("cmd", K_STEPS, since=t_del)  # still commanded after the old one's DELETE

    answered = [_old_or_new(r[2].answers, old_range, new_start) for r in rec.get("cmd", since=t_cmd)]
    print(f"{len(answered)} commands to {victim} from the takeover on: {answered.count('old')} for the old life")
    assert answered.count("old") == 0
    after = rec.get("alloc", since=t_del, until=t_end)
    assert sum(victim in r[2].robots for r in after) >= len(after) - 2, "the old DELETE took it out"
    assert alloc.stop() == 0 and new.stop() == 0 and all(a.stop() == 0 for a in agents.values())
    ev = _summary(tmp_path)["allocator_events"]
    assert ev["robots_left"] == 0 and f"robot {victim} left" not in alloc.stderr
    assert ev["dropped"].get("state/old", 0) + ev["dropped"].get("state/implausible", 0) > 0  # its late states


def test_hung_robot_back_after_its_lease_does_not_take_over_from_its_replacement(cluster, tmp_path):
    """The other order (issue 20): the hung r3's lease runs out (its DELETE: r3 left), a new r3 joins, then the
    old process resumes: its session opens again and declares its old token again. Counted, never timed: the
    new r3 stays the member (every command to r3 after the old token's return answers a state of the new
    life, K_STEPS of them) and r3 leaves the team once only (the old life's lease)."""
    victim = ROBOTS[-1]
    sc = write_scenario(tmp_path, "replace_after_lease", THREE_TASKS)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    rec.sub(cluster.session, keys.state(victim), RobotState, "state")
    rec.sub(cluster.session, keys.cmd(victim), Command, "cmd")
    rec.sub_alive(cluster.session, keys.all_alive("agent"))
    agents = cluster.agents(sc)
    alloc = cluster.allocator(sc, "--mode", "baseline")
    first = rec.wait_for("alloc", lambda r: victim in r[2].robots)
    old_token = rec.wait_for("alive", lambda r: f"/agent/{victim}/" in r[1] and r[2] == "PUT")
    rec.wait_count("alloc", K_STEPS, since=first[0])

    agents[victim].send(signal.SIGSTOP)
    t_stop = time.monotonic()
    rec.wait_for("alive", lambda r: r[1] == old_token[1] and r[2] == "DELETE", since=t_stop)  # its lease ran out
    old_seqs = sorted(r[2].seq for r in rec.get("state"))
    old_range = (old_seqs[0], old_seqs[-1])
    t_spawn = time.monotonic()
    new = cluster.spawn(["agent", "--id", victim, "--scenario", str(sc), "--realtime"], f"{victim}-new")
    new.wait_ready(READY_GUARD)
    t_new, _, st = rec.wait_for("state", lambda r: True, since=t_spawn)
    new_start = st.seq
    assert old_range[1] + 10**6 < new_start or new_start + 10**6 < old_range[0], "the lives' seqs overlap"
    rec.wait_for("cmd", lambda r: _old_or_new(r[2].answers, old_range, new_start) == "new", since=t_new)

    agents[victim].send(signal.SIGCONT)
    t_back = rec.wait_for("alive", lambda r: r[1] == old_token[1] and r[2] == "PUT", since=t_new)[0]
    rec.wait_count("state", K_STEPS, lambda r: _old_or_new(r[2].seq, old_range, new_start) == "old", since=t_back)
    rec.wait_count("cmd", K_STEPS, since=t_back)
    answered = [_old_or_new(r[2].answers, old_range, new_start) for r in rec.get("cmd", since=t_back)]
    print(f"\nold {victim} back: {len(answered)} commands to {victim} since, {answered.count('old')} for the old life")
    assert answered.count("old") == 0
    assert alloc.stop() == 0
    ev = _summary(tmp_path)["allocator_events"]
    assert ev["robots_left"] == 1 and alloc.stderr.count(f"robot {victim} left") == 1


# --- 2. the allocator killed, or hung ------------------------------------------------------------------

WATCHDOG = 0.15  # s, the agents' --watchdog in these tests (the default is 3 DT = 0.099 s)


def _agent_stats(agent: Child) -> dict:
    """An agent's exit stats (its `stats {json}` stdout line, agents/node/process.py), after it stopped."""
    line = next(ln for ln in reversed(agent.out) if ln.startswith("stats {"))
    return json.loads(line.split(" ", 1)[1])


def _moving_then_stopped(cluster, agents, fault) -> dict:
    """Run the team until every robot moves; apply fault(); wait (counted: K_STEPS zero-velocity states of
    every robot after it, with the hang guard) and check each robot stopped for good: every state after its
    first one with u == 0 has u == 0 and an unchanged position. Returns {robot: its states from the fault
    on} and the test's clock just after the fault (`t_fault`), for _watchdog_held."""
    rec = cluster.rec
    t0 = time.monotonic()
    for r in ROBOTS:  # every robot moving: its state says a non-zero input is applied
        rec.wait_for("state", lambda row, r=r: row[2].robot == r and any(row[2].u), since=t0)
    time.sleep(0.5)
    t_before = time.monotonic()
    fault()
    t_fault = time.monotonic()  # the allocator sends nothing after this (killed or frozen)
    out = {}
    for r in ROBOTS:
        rec.wait_count("state", K_STEPS, lambda row, r=r: row[2].robot == r and not any(row[2].u), since=t_fault)
    for r in ROBOTS:
        rows = [row for row in rec.get("state", since=t_before) if row[2].robot == r]
        before = [row for row in rec.get("state", since=t_before - 0.3, until=t_before) if row[2].robot == r]
        assert before and any(before[-1][2].u), f"{r} was not moving at the fault"
        i = next(i for i, row in enumerate(rows) if not any(row[2].u))
        after = rows[i:]
        assert all(not any(row[2].u) for row in after), f"{r} moved again after stopping"
        xs = np.array([row[2].x for row in after])
        assert np.all(xs == xs[0]), f"{r} drifted after stopping"
        out[r] = rows
    out["t_fault"] = t_fault
    return out


def _watchdog_held(agents, seen: dict) -> dict:
    """The watchdog's guarantee, exactly (agents/node/loop.py realtime_tick), after the agents stopped: a robot
    applies a command only while the state it answers is at most WATCHDOG old, and every command came from
    an allocator that sent nothing after t_fault, answering a state put before it; so every state a robot
    put at a tick later than t_fault + WATCHDOG has u == 0. A state's tick time on the host's monotonic
    clock (one clock for every process) is its t plus the agent's started_at (its exit stats). No bound on
    how soon after the watchdog a loaded machine gets to the tick: returns {robot: s from t_fault to its
    first zero-velocity tick}, for reading."""
    t_fault, took = seen["t_fault"], {}
    for r in ROBOTS:
        t0 = _agent_stats(agents[r])["started_at"]
        ticks = [(m.t + t0, m) for _, _, m in seen[r]]
        late = [m for tick, m in ticks if tick > t_fault + WATCHDOG + 1e-6]
        assert late and all(not any(m.u) for m in late), f"{r} moved after its watchdog expired"
        took[r] = next(tick for tick, m in ticks if not any(m.u)) - t_fault
    return took


def test_kill9_allocator_every_robot_at_zero_velocity_within_its_watchdog(cluster, tmp_path):
    """After the allocator's kill -9, every robot's states at ticks later than the fault plus its watchdog
    are at zero velocity, and it stays stopped where it is (_watchdog_held: the robots' own clocks, no bound
    on scheduling). A killed allocator's liveliness token goes at once, and a robot forgets its commands
    on that DELETE, so in practice it stops within about one period, well inside the watchdog (printed);
    the hung-allocator test below has no DELETE and checks the watchdog alone."""
    sc = write_scenario(tmp_path, "kill_allocator", THREE_TASKS)
    cluster.rec.sub(cluster.session, cluster.keys.all_states, RobotState, "state")
    agents = cluster.agents(sc, "--watchdog", str(WATCHDOG))
    alloc = cluster.allocator(sc, "--mode", "baseline")
    seen = _moving_then_stopped(cluster, agents, alloc.kill)
    assert cluster.rec.bad == []
    for r, a in agents.items():
        assert a.running, f"{r} died"
        assert a.stop() == 0
        assert "forgetting its command seq" in a.stderr
    took = _watchdog_held(agents, seen)
    print(
        "\nallocator kill -9: zero velocity after "
        + ", ".join(f"{r} {1e3 * t:.0f} ms" for r, t in took.items())
        + f" (watchdog {1e3 * WATCHDOG:.0f} ms)"
    )


def test_hung_allocator_robots_stop_by_their_watchdog(cluster, tmp_path):
    """SIGSTOP: the allocator's session is frozen, its liveliness token stays (until the zenoh lease),
    its commands stop. Only the robots' watchdog can stop them. Protocol v2: the watchdog ages a command
    by the state it answers (sent on the robot's clock), not by its arrival. Asserted: every robot's
    states at ticks later than the SIGSTOP plus its watchdog are at zero velocity, and it stays stopped
    (_watchdog_held); each says its watchdog stopped it, and none lost the allocator's token before (the
    stop was the watchdog's alone); no command after the freeze."""
    sc = write_scenario(tmp_path, "hung_allocator", THREE_TASKS)
    rec = cluster.rec
    rec.sub(cluster.session, cluster.keys.all_states, RobotState, "state")
    rec.sub(cluster.session, cluster.keys.all_cmds, Command, "cmd")
    agents = cluster.agents(sc, "--watchdog", str(WATCHDOG))
    alloc = cluster.allocator(sc, "--mode", "baseline")
    wall = []
    seen = _moving_then_stopped(
        cluster, agents, lambda: (alloc.proc.send_signal(signal.SIGSTOP), wall.append(time.time()))
    )
    for r, a in agents.items():
        assert "watchdog: no fresh command" in a.stderr and "forgetting its command seq" not in a.stderr, r
    # frozen: no command issued after the stop (issued_at: the allocator's wall clock, this host's)
    assert [m for _, _, m in rec.get("cmd") if m.issued_at > wall[0]] == []
    assert rec.bad == []
    alloc.kill()
    for a in agents.values():
        assert a.running and a.stop() == 0
    took = _watchdog_held(agents, seen)
    print(
        "\nallocator SIGSTOP: zero velocity after "
        + ", ".join(f"{r} {1e3 * t:.0f} ms" for r, t in took.items())
        + f" (watchdog {1e3 * WATCHDOG:.0f} ms)"
    )


# --- 3. the learner killed and restarted ---------------------------------------------------------------

PSI_MAX_AGE = 0.3  # s, the allocator's --psi-max-age: then the nominal model


def _cmd_gaps(rec, since: float, until: float) -> dict:
    """Per robot, for reading (not asserted: CPU starvation on a shared machine stretches them): the largest
    gap between its commands received in [since, until], in s."""
    out = {}
    for r in ROBOTS:
        times = np.sort([t for t, _, m in rec.get("cmd", since=since, until=until) if m.robot == r])
        out[r] = float(np.diff(times).max()) if len(times) > 1 else math.nan
    return out


def test_learner_kill9_and_restart_commands_never_stop(cluster, tmp_path):
    """Robust mode, real time; counted by steps, not timed. The learner is killed -9 and the test waits
    (events, with a hang guard) until the allocator says it uses the last Psi and then the nominal model
    (--psi-max-age) for every robot, and for K_STEPS more allocations without a learner, then restarts it
    and waits until the allocator uses its Psi again, and K_STEPS allocations more. Asserted over the whole
    window, from the kill on: every allocation is of the whole team, and every robot got exactly one
    command per allocator step (the allocator's command seq advances by the team size between two of one
    robot's commands): the command stream never stopped, and the allocator stepped on without the learner
    (an allocator that waited for it, as in lock-step, would make no step while it is away). The allocator
    runs with a large --state-max-age so that a robot starved of CPU by other jobs is not left out (that is
    another test's subject)."""
    sc = write_scenario(tmp_path, "learner_restart", THREE_TASKS, disturbance=True)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.all_cmds, Command, "cmd")
    rec.sub(cluster.session, keys.all_psi, Psi, "psi")
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    learner = cluster.learner(sc)
    agents = cluster.agents(sc)
    alloc = cluster.allocator(
        sc, "--mode", "robust", "--psi-max-age", str(PSI_MAX_AGE), "--state-max-age", str(HANG_GUARD)
    )
    t_first = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3)[0]
    rec.wait_count("alloc", K_STEPS, since=t_first)  # some steps of driving with the learner's Psi

    def said(text: str) -> int:
        return "".join(alloc.err[n_err:]).count(text)

    def wait_said(text: str) -> None:
        deadline = time.monotonic() + HANG_GUARD
        while said(text) < len(ROBOTS):
            assert alloc.running, alloc.stderr[-3000:]
            assert time.monotonic() < deadline, (
                f"no {text!r} for every robot within {HANG_GUARD} s: " + alloc.stderr[-3000:]
            )
            time.sleep(0.02)

    n_err = len(alloc.err)  # the allocator's log from the kill on
    t_kill = time.monotonic()
    learner.kill()
    wait_said("nominal model (no disturbance term)")  # after "using its last Psi", --psi-max-age later
    rec.wait_count("alloc", K_STEPS, since=time.monotonic())  # steps without any learner
    t_restart = time.monotonic()
    learner = cluster.learner(sc, "learner again")
    t_ready = time.monotonic()
    wait_said("Psi from the learner again")
    t_again = time.monotonic()
    t_end = rec.wait_count("alloc", K_STEPS, since=t_again)

    away = [m for t, _, m in rec.get("alloc", since=t_kill + 0.1, until=t_restart)]
    print(
        f"\nlearner down {t_restart - t_kill:.2f} s ({len(away)} allocator steps), ready {t_ready - t_restart:.2f} s "
        f"after its restart, Psi used again {t_again - t_ready:.2f} s after it was ready; largest command gaps "
        f"(not asserted) away {_cmd_gaps(rec, t_kill, t_restart)}, restarting {_cmd_gaps(rec, t_restart, t_end)}"
    )
    assert len(away) >= K_STEPS  # it stepped on while no learner ran
    window = rec.get("alloc", since=t_kill, until=t_end)
    assert all(len(m.robots) == 3 for _, _, m in window), [m.robots for _, _, m in window if len(m.robots) != 3]
    for r in ROBOTS:
        seqs = np.array([m.seq for _, _, m in rec.get("cmd", since=t_kill, until=t_end) if m.robot == r])
        assert len(seqs) >= len(window) - 1, (r, len(seqs), len(window))
        assert np.all(np.diff(seqs) == len(ROBOTS)), f"{r}: a step without its command: {np.diff(seqs)}"
    assert rec.get("psi", since=t_ready), "the new learner publishes no Psi"
    assert not rec.get("psi", since=t_kill + 0.1, until=t_restart)  # really gone

    assert alloc.stop() == 0
    err = "".join(alloc.err[n_err:])
    assert "learner learner gone" in err
    assert "using its last Psi" in err and "nominal model (no disturbance term)" in err
    ev = _summary(tmp_path)["allocator_events"]
    print(f"psi_last_used {ev['psi_last_used']}, psi_nominal {ev['psi_nominal']} robot-steps")
    assert ev["psi_last_used"] > 0 and ev["psi_nominal"] >= len(ROBOTS) * K_STEPS
    assert _not_from_starvation(ev["dropped"]) == {}, ev["dropped"]
    assert learner.stop() == 0 and all(a.stop() == 0 for a in agents.values())
    assert rec.bad == []


# --- 4. malformed payloads on every topic ---------------------------------------------------------------


def _raw(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _junk_for(msg) -> dict:
    """Malformed variants of a valid message: {name: payload}, the reason expected is the name up to "__"."""
    good = msgpack.unpackb(encode(msg), raw=False)
    arrays = [k for k in ("u", "x", "s", "robots") if k in good]  # a vector field, if the type has one
    scalar = next((k for k in ("t", "issued_at") if k in good), None)
    if scalar is not None:
        nan = {**good, scalar: float("nan")}
    else:  # psi: no float scalar
        nan = {**good, "x": [float("nan")] + list(good["x"][1:])}
    out = {
        "empty": b"",
        "too_large": b"\x80" * (MAX_PAYLOAD_BYTES + 1),  # over 1 MiB: rejected before unpacking
        "undecodable": b"\xc1garbage\xff",
        "undecodable__huge": b"\xdd\x80\x00\x00\x00",  # a raw header declaring a 2^31-element array
        "undecodable__huge_inner": b"\x82\xa1v\x01\xa4type\xdd\x80\x00\x00\x00",  # ... as a field value
        "not_a_map": _raw([1, 2, 3]),
        "bad_version": _raw({**good, "v": 1}),  # protocol v1
        "bad_type": _raw({**good, "type": "heartbeat" if good["type"] != "heartbeat" else "psi"}),
        "missing_field": _raw({k: v for k, v in good.items() if k != (arrays[0] if arrays else "t")}),
        "extra_field": _raw({**good, "extra": 1}),
        "non_finite": _raw(nan),
    }
    if arrays:
        out["bad_shape"] = _raw({**good, arrays[0]: [0.1, 0.2, 0.3, 0.4] if arrays[0] in ("u", "x") else []})
    return out


def _reason(name: str) -> str:
    return name.split("__")[0]


BUDGETED = ("state", "psi", "cmd", "info")  # per-key budgets (protocol sec. 4.3) drop a burst before decoding


def _assert_drops_counted(got: dict, expected: dict, genuine: frozenset = frozenset()) -> None:
    """Every junk message counted once: by its reason, or, on a budgeted topic, as `over_budget` (the budget
    is checked first, and may also take genuine states of that burst's period: at least the junk). `genuine`:
    other (topic, reason)s the receiver's genuine traffic may also be counted under, on a loaded host."""
    for key, n in expected.items():
        if key[0] in BUDGETED:
            assert got.get(key, 0) <= n, (key, got.get(key, 0), n)
        else:
            assert got.get(key, 0) == n, (key, got.get(key, 0), n)
    for topic in BUDGETED:
        sent = sum(n for k, n in expected.items() if k[0] == topic)
        counted = sum(n for k, n in got.items() if k[0] == topic)
        assert counted >= sent, (topic, counted, sent)
    assert {k for k in got if k[1] != "over_budget"} - genuine <= set(expected), set(got) - set(expected)


def test_malformed_payloads_on_every_topic_are_counted_and_dropped(cluster, tmp_path):
    """Phase 1, no allocator: junk on every topic (state, cmd, psi, allocation, specialization,
    heartbeat, a DELETE, bogus liveliness tokens): no robot moves (u == 0, position unchanged)
    and every process keeps publishing. Phase 2, the allocator running: junk on its inputs (state,
    psi, liveliness) again; it keeps allocating. At the end every receiver's drop counter shows
    exactly the junk it was sent: the agents' and the learner's exit logs and the allocator's
    summary.json (allocator_events.dropped).

    Per receiver, by reason (wire.REASONS): empty (empty payload, DELETE), too_large (> 1 MiB),
    undecodable (garbage; a raw header declaring a 2^31-element array, alone and as a field),
    not_a_map, bad_version (v = 1), bad_type (another type, also a valid message of another topic),
    missing_field, extra_field, non_finite (NaN), bad_shape, spoofed (a valid message for robot A on
    robot B's key), unknown_robot (r9, and an agent token alive/agent/r9x*); bad_key (an agent token
    whose id is not an id). No mrta process subscribes to allocation, specialization or
    heartbeat, so junk there can only be checked to harm nobody; an allocator token that comes and goes
    only makes the robots forget the last command seq (protocol sec. 3.3)."""
    sc = write_scenario(tmp_path, "malformed", THREE_TASKS)
    import zenoh

    s, rec, keys = cluster.session, cluster.rec, cluster.keys
    rec.sub(s, keys.all_states, RobotState, "state")
    rec.sub(s, keys.all_psi, Psi, "psi")
    rec.sub(s, keys.allocation, Allocation, "alloc")
    rec.sub(s, keys.all_heartbeats, Heartbeat, "heartbeat")
    learner = cluster.learner(sc)
    agents = cluster.agents(sc)
    opts = dict(congestion_control=zenoh.CongestionControl.BLOCK)  # the junk must arrive to be counted

    st = {r: RobotState(r, 5, 5, 1.0, "unicycle", [1.2, 0.0, 3.14], [0.0, 0.0, 0.0], [0.1, 0.0]) for r in ROBOTS}
    cmd = {r: Command(r, -1, [0.2, 1.0], "f4ke", 10**9, 10**9, time.time()) for r in ROBOTS}
    psi = Psi("r1", 5, 5, [1.2, 0.0, 3.14], [[0.0] * 3] * 8, 1, 10)
    other = {
        "allocation": Allocation(-1, 1.0, ["r1"], ["t1"], ["t1"], "optimal", 1.0),
        "specialization": Specializations(-1, 1.0, ["r1"], ["t1"], [[1.0]]),
        "heartbeat": Heartbeat("allocator", "allocator", 1, 1.0),
    }

    def inject_state_and_psi(r: str) -> dict:
        """Junk for the allocator's and the learner's inputs; returns the expected (topic, reason) counts."""
        sent = {}
        for name, payload in _junk_for(st[r]).items():
            s.put(keys.state(r), payload, **opts)
            sent[("state", _reason(name))] = sent.get(("state", _reason(name)), 0) + 1
        for name, payload in _junk_for(psi).items():
            s.put(keys.psi("r1"), payload, **opts)
            sent[("psi", _reason(name))] = sent.get(("psi", _reason(name)), 0) + 1
        spoof = {"r1": "r2", "r2": "r3", "r3": "r1"}[r]
        s.put(keys.state(spoof), encode(st[r]), **opts)  # a valid state of r on another robot's key
        s.put(keys.psi(spoof), encode(Psi(r, 5, 5, [1.2, 0.0, 3.14], [[0.0] * 3] * 8, 1, 10)), **opts)
        s.put(keys.state("r9"), encode(RobotState("r9", 5, 5, 1.0, "unicycle", [0, 0, 0], [0, 0, 0], [0, 0])), **opts)
        s.put(keys.psi("r9"), encode(Psi("r9", 5, 5, [0.0, 0.0, 0.0], [[0.0] * 3] * 8, 1, 10)), **opts)
        s.put(keys.state(r), encode(cmd[r]), **opts)  # a command on a state key
        s.delete(keys.state(r))  # a DELETE sample: empty payload
        for k in (("state", "spoofed"), ("psi", "spoofed"), ("state", "unknown_robot"), ("psi", "unknown_robot")):
            sent[k] = sent.get(k, 0) + 1
        sent[("state", "bad_type")] += 1
        sent[("state", "empty")] += 1
        return sent

    def inject_cmd(r: str) -> dict:
        sent = {}
        for name, payload in _junk_for(cmd[r]).items():
            s.put(keys.cmd(r), payload, **opts)
            sent[("cmd", _reason(name))] = sent.get(("cmd", _reason(name)), 0) + 1
        spoof = {"r1": "r2", "r2": "r3", "r3": "r1"}[r]
        s.put(keys.cmd(spoof), encode(cmd[r]), **opts)  # a valid command for r, on another robot's key
        s.put(keys.cmd(r), encode(st[r]), **opts)  # a state on a cmd key
        s.delete(keys.cmd(r))
        s.put(keys.cmd("r9"), encode(Command("r9", -1, [0.2, 1.0], "f4ke", 10**9, 10**9, 0.0)), **opts)  # nobody's
        sent[("cmd", "spoofed")] = 1
        sent[("cmd", "bad_type")] += 1
        sent[("cmd", "empty")] += 1
        return sent

    # --- phase 1: no allocator, junk everywhere; nobody moves -------------------------------------
    t0 = time.monotonic()
    rec.wait_for("psi", lambda r: True, since=t0)
    x0 = {r: rec.wait_for("state", lambda row, r=r: row[2].robot == r, since=t0)[2].x for r in ROBOTS}
    expect_agent = {r: {} for r in ROBOTS}  # r -> {(topic, reason): n}
    expect_learner: dict = {}
    bogus_tokens = []
    t_inject = time.monotonic()
    for rep in range(3):
        for r in ROBOTS:
            for k, n in inject_cmd(r).items():
                expect_agent[r][k] = expect_agent[r].get(k, 0) + n
            for k, n in inject_state_and_psi(r).items():
                if k[0] == "state":
                    expect_learner[k] = expect_learner.get(k, 0) + n
        for topic, msg in other.items():
            key = getattr(keys, topic) if topic != "heartbeat" else keys.heartbeat("allocator")
            for payload in _junk_for(msg).values():
                s.put(key, payload, **opts)
            s.put(key, encode(st["r1"]), **opts)  # a state on the wrong topic
        # liveliness: an agent token with an invalid id, an unknown robot's, a fake allocator's
        for key in (
            f"{keys.root}/alive/agent/bad.id{rep}/i1",
            keys.alive("agent", f"r9x{rep}", "i1"),
            keys.alive("allocator", f"fake{rep}", "f4ke"),
            f"{keys.root}/alive/nobody/x{rep}/i1",
        ):
            bogus_tokens.append(s.liveliness().declare_token(key))
        time.sleep(0.2)
    for tok in bogus_tokens[::2]:
        tok.undeclare()  # a DELETE for some of them
    time.sleep(3.0)  # the junk through to every receiver (6 MiB of it too_large: at load, seconds)
    t_check = time.monotonic()
    # everybody keeps publishing after the junk: counted (K_STEPS states of every robot, a heartbeat of
    # every agent, a Psi for every robot, received after it), not a rate
    for r in ROBOTS:
        rec.wait_count("state", K_STEPS, lambda row, r=r: row[2].robot == r, since=t_check)
        rec.wait_for("heartbeat", lambda row, r=r: row[1].endswith(f"/{r}"), since=t_check)
        rec.wait_for("psi", lambda row, r=r: row[2].robot == r, since=t_check)
    for r in ROBOTS:
        rows = [row for row in rec.get("state", since=t0) if row[2].robot == r]
        assert all(row[2].u == (0.0, 0.0) and row[2].x == x0[r] for row in rows), f"{r} moved on junk"
        assert agents[r].running
    assert learner.running
    print(
        f"\nphase 1: {len(rec.get('state', since=t_inject))} states, no robot moved "
        f"(u = 0, x unchanged over {t_check - t0:.1f} s)"
    )

    # --- phase 2: the allocator running; junk on its inputs; it keeps allocating -------------------
    alloc = cluster.allocator(sc, "--mode", "robust")
    t1 = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3)[0]
    expect_alloc: dict = {}
    for r in ROBOTS:
        for k, n in inject_state_and_psi(r).items():
            expect_alloc[k] = expect_alloc.get(k, 0) + n
            if k[0] == "state":
                expect_learner[k] = expect_learner.get(k, 0) + n
    for tok in bogus_tokens[1::2]:
        tok.undeclare()
    with s.liveliness().declare_token(f"{keys.root}/alive/agent/bad.id-late/i1"):
        time.sleep(0.3)
    expect_alloc[("alive", "bad_key")] = 2  # the token with a bad id: its PUT and its DELETE
    expect_alloc[("alive", "unknown_robot")] = 6  # r9x0..2: their PUTs (history) and DELETEs
    # the junk's end, before the drop counters are read at the allocator's exit: an operation put after it on
    # the same link (FIFO: 6 MiB of too_large payloads before it, which a loaded host takes seconds to deliver),
    # answered from the allocator's loop; then K_STEPS more steps, which decode what it had queued by then
    rec.sub(s, keys.task_reply("tester"), TaskReply, "reply")  # on this link, before the operation: routed
    s.put(keys.task_op("tester"), encode(TaskOp("tester", 1, "cancel", "nope", "", (), ())), **opts)
    assert rec.wait_for("reply", lambda r: True)[2].result == "unknown_task"
    t_junk = time.monotonic()
    t2 = rec.wait_count("alloc", K_STEPS, since=t_junk)  # it keeps allocating after the junk: counted, not a rate
    late = rec.get("alloc", since=t_junk, until=t2)
    assert alloc.running and all(len(r[2].robots) == 3 for r in late)
    print(
        f"phase 2: {len(rec.get('alloc', since=t1))} allocations over {t2 - t1:.1f} s, "
        f"{len(late)} of the whole team after the junk"
    )
    assert alloc.stop() == 0, alloc.stderr[-3000:]

    # --- the drop counters --------------------------------------------------------------------------
    ev = _summary(tmp_path)["allocator_events"]
    got_alloc = {tuple(k.split("/")): n for k, n in ev["dropped"].items()}
    print("allocator dropped", ev["dropped"])
    # a genuine Psi is checked on arrival against the newest state the allocator has taken in: a loaded loop takes
    # its queued states in late (and the junk's burst takes genuine ones over budget), so the learner's Psi of a
    # state more than AHEAD_BASE ahead of it is dropped as implausible (seen at load 60: 4 to 29 of them)
    _assert_drops_counted(got_alloc, expect_alloc, frozenset({("psi", "implausible")}))
    assert ev["robots_joined"] == 3  # unknown and bogus tokens are no members

    # the agents first: a state arriving while the learner closes its session fails its Psi put ("ZError:
    # session closed", counted as an error: seen at load), and that race is no malformed payload's doing
    for r, a in agents.items():
        assert a.stop() == 0
        line = next(ln for ln in a.err if "dropped {" in ln)
        got_agent = {tuple(k.split("/")): n for k, n in ast.literal_eval(line.split("dropped ", 1)[1]).items()}
        print(f"agent {r} dropped", dict(sorted(got_agent.items())))
        _assert_drops_counted(got_agent, expect_agent[r])
    assert learner.stop() == 0
    line = next(ln for ln in learner.err if " stats {" in ln)
    stats = json.loads(line.split(" stats ", 1)[1])
    got_learner = {tuple(k.split(":")): n for k, n in stats["drops"].items()}
    print("learner dropped", stats["drops"])
    _assert_drops_counted(got_learner, expect_learner)
    assert stats["errors"] == 0, learner.stderr[-3000:]


# --- 5. the same faults, scripted (`mrta launch --faults`, docs/faults.md) -------------------------------


def test_scripted_robot_kill_and_hung_allocator_measured_by_the_launcher(launch_faults, tmp_path):
    """The launcher performs the faults and reports them (summary.json "faults"): exp1 in real time,
    baseline; r4 killed at 3 s, the allocator SIGSTOPped for 1 s at 6 s. Asserted: both performed and
    measured (the figures are printed in the launcher's fault table, not bounded: a loaded machine
    stretches them; what the protocol guarantees is asserted, counted, by the tests above); r4 out of the
    allocations and left the team; every robot at zero velocity during the stop (each robot's own stats; one
    already at rest when it began counts, at 0 s), and the team whole and commanded again after it (the
    allocator steps about 90 times after the stop: counted in steps, not a time to wait); the allocator's
    steps stalled for the stop, on its own clock (the trace's step times: no receipt lag of the launcher's);
    no stale command applied."""
    summary = launch_faults(
        '[[faults]]\nt = 3.0\nprocess = "r4"\naction = "kill"\n\n'
        '[[faults]]\nt = 6.0\nprocess = "allocator"\naction = "stop"\nduration = 1.0\n',
        300,
    )
    kill, hang = summary["faults"]
    assert kill["performed"] and kill["drop"] is not None, kill
    assert summary["allocator_events"]["robots_left"] == 1
    assert hang["performed"] and hang["stop"] is not None, hang
    assert set(hang["stop_by_robot"]) == {"r1", "r2", "r3"}
    assert all(s is not None for s in hang["stop_by_robot"].values()), hang
    assert hang["recover"] is not None and hang["stall"] is not None, hang
    trace = load_trace(tmp_path / "out" / "trace.csv")
    _, first = np.unique(trace["step"], return_index=True)
    t = trace["t"][first]  # each step's time on the allocator's clock
    around = t[(t > hang["at"] - 1.0) & (t < hang["at"] + 3.0)]
    assert np.max(np.diff(around)) >= 1.0 - 5 * DT  # nothing stepped while it was stopped
    assert kill["stale_applied"] == 0 and hang["stale_applied"] == 0
