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

from mrta.launch.supervisor import Child, shutdown
from mrta.wire import (
    MAX_PAYLOAD_BYTES, Allocation, Command, Heartbeat, Keys, Psi, RobotState, Specializations, decode, encode,
)

DT = 0.033  # s, the fixture scenarios' control period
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


def write_scenario(tmp_path: Path, name: str, tasks: list, duration: float = 60.0,
                   disturbance: bool = False) -> Path:
    """Three unicycles on the right facing -x, the goals ~2.2 m away on the left (~10 s of driving)."""
    text = _HEAD.format(name=name, duration=duration, dt=DT)
    for rid, y in zip(ROBOTS, (0.5, 0.0, -0.5)):
        text += f'\n[[robots]]\nid = "{rid}"\nkind = "unicycle"\nx = 1.2\ny = {y}\ntheta = 3.14159\n'
    for tid, (gx, gy), pi_star in tasks:
        text += f'\n[[tasks]]\nid = "{tid}"\ngoal = [{gx}, {gy}]\npi_star = {pi_star}\n'
    if disturbance:
        text += ('\n[[disturbances]]\nid = "slope"\nx_min = -1.6\nx_max = 0.6\ny_min = -1.0\ny_max = 1.0\n'
                 'a = 0.02\naffects = ["unicycle"]\n')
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
            except Exception as exc:  # noqa: BLE001 - junk this test injected itself is expected here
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

    def wait_for(self, name: str, pred, since: float = -math.inf, timeout: float = 10.0):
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
        agents = {r: self.spawn(["agent", "--id", r, "--scenario", str(scenario), "--realtime", *extra], r)
                  for r in ROBOTS}
        for a in agents.values():
            a.wait_ready(60.0)
        return agents

    def allocator(self, scenario: Path, *extra: str, steps: int = 3000) -> Child:
        return self.spawn(["allocator", "--scenario", str(scenario), "--realtime", "--steps", str(steps),
                           "--out", str(self.tmp / "out"), *extra], "allocator").wait_ready(60.0)

    def learner(self, scenario: Path, name: str = "learner") -> Child:
        return self.spawn(["learner", "--scenario", str(scenario), "--realtime"], name).wait_ready(60.0)  # the team's mode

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

@pytest.mark.system
def test_kill9_robot_is_dropped_within_a_step_and_its_task_taken_over(cluster, tmp_path):
    """Measured: the test's own liveliness subscriber sees the DELETE of the killed robot's token at
    t_del; the first allocation (received after t_del) without that robot arrives at t_drop.
    The allocator drops a member in its liveliness callback and solves once per period DT, so
    t_drop - t_del is at most one period plus the solve, the puts and the delivery. The bound
    asserted is DT + 50 ms: one period, plus 50 ms for scheduling on a loaded 2-core machine
    (three agents, the allocator and this test share the cores; a solve of 2-3 robots takes
    a few ms). The two liveliness subscribers (the allocator's and the test's) hear the DELETE
    from the same router, so their clocks of it differ by well under a millisecond."""
    sc = write_scenario(tmp_path, "kill_robot", TWO_TASKS)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    rec.sub(cluster.session, keys.specialization, Specializations, "spec")
    rec.sub_alive(cluster.session, keys.all_alive("agent"))
    agents = cluster.agents(sc)
    alloc = cluster.allocator(sc, "--mode", "baseline")

    first = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3, timeout=20)
    _, _, a = rec.wait_for("alloc", lambda r: True, since=first[0] + 1.0)  # 1 s of driving
    holders = {m: [r for r, top in zip(a.robots, a.top) if top == m] for m in a.tasks}
    assert sorted(len(v) for v in holders.values()) == [1, 2], a  # pi* = (2/3, 1/3)
    victim = holders["t2"][0]
    task = "t2"

    t_kill = time.monotonic()
    agents[victim].kill()
    t_del = rec.wait_for("alive", lambda r: f"/agent/{victim}/" in r[1] and r[2] == "DELETE",
                         since=t_kill, timeout=5)[0]
    t_drop, _, _ = rec.wait_for("alloc", lambda r: victim not in r[2].robots, since=t_kill, timeout=5)
    # every allocation received after t_drop is without the victim
    latency = t_drop - t_del
    print(f"\nkill -9 {victim}: liveliness DELETE seen {1e3 * (t_del - t_kill):.1f} ms after the kill; "
          f"first allocation without it {1e3 * latency:.1f} ms after the DELETE (bound {1e3 * (DT + 0.05):.0f} ms)")
    assert latency <= DT + 0.05, f"dropped {1e3 * latency:.1f} ms after its liveliness went"
    with_victim = [r for r in rec.get("alloc", since=t_drop) if victim in r[2].robots]
    assert with_victim == []

    # the remaining robots take over its task: a later allocation gives t2 to another robot, with s > 0
    t_take, _, took = rec.wait_for("alloc", lambda r: task in r[2].top, since=t_drop, timeout=10)
    heir = took.robots[took.top.index(task)]
    assert heir != victim and len(took.robots) == 2
    spec = rec.wait_for("spec", lambda r: r[2].t == took.t, since=t_take - 0.5, timeout=5)[2]
    s = spec.s[spec.robots.index(heir)][spec.tasks.index(task)]
    print(f"{task} taken over by {heir} (s = {s:.3f}) {1e3 * (t_take - t_drop):.0f} ms after the drop")
    assert s > 0

    assert alloc.stop() == 0 and all(agents[r].stop() == 0 for r in ROBOTS if r != victim)
    ev = _summary(tmp_path)["allocator_events"]
    assert ev["robots_left"] == 1 and ev["robots_joined"] == 3 and ev["dropped"] == {}
    assert f"robot {victim} left" in alloc.stderr
    assert rec.bad == []  # everything the system published decoded, on the right key


# --- 2. the allocator killed, or hung ------------------------------------------------------------------

WATCHDOG = 0.15  # s, the agents' --watchdog in these tests (the default is 3 DT = 0.099 s)
# Margin: one agent period (the watchdog is checked once per period, so zero velocity shows
# in the state published at the first tick after it expired) plus 50 ms of scheduling and
# delivery on a loaded 2-core machine.
STOP_MARGIN = DT + 0.05


def _moving_then_stopped(cluster, agents, fault, hold: float = 1.0):
    """Run the team until every robot moves; apply fault(); per robot the time from the fault to the
    first state with u == 0; check every later state has u == 0 and an unchanged position."""
    rec = cluster.rec
    t0 = time.monotonic()
    for r in ROBOTS:  # every robot moving: its state says a non-zero input is applied
        rec.wait_for("state", lambda row, r=r: row[2].robot == r and any(row[2].u), since=t0, timeout=20)
    time.sleep(0.5)
    t_fault = time.monotonic()
    fault()
    time.sleep(WATCHDOG + STOP_MARGIN + hold)
    took = {}
    for r in ROBOTS:
        rows = [row for row in rec.get("state", since=t_fault) if row[2].robot == r]
        before = [row for row in rec.get("state", since=t_fault - 0.3, until=t_fault) if row[2].robot == r]
        assert before and any(before[-1][2].u), f"{r} was not moving at the fault"
        zero = [i for i, row in enumerate(rows) if not any(row[2].u)]
        assert zero, f"{r} never stopped"
        i = zero[0]
        took[r] = rows[i][0] - t_fault
        after = rows[i:]
        assert all(not any(row[2].u) for row in after), f"{r} moved again after stopping"
        assert len(after) >= hold / DT * 0.7, f"{r}: only {len(after)} states after stopping"  # still publishing
        xs = np.array([row[2].x for row in after])
        assert np.all(xs == xs[0]), f"{r} drifted after stopping"
    return took


@pytest.mark.system
def test_kill9_allocator_every_robot_at_zero_velocity_within_its_watchdog(cluster, tmp_path):
    """Measured per robot: t_zero - t_kill, t_zero the receipt of its first state with u == 0 after
    the allocator's kill -9. Asserted <= WATCHDOG + STOP_MARGIN. A killed allocator's liveliness
    token goes at once, and a robot forgets its commands on that DELETE, so in practice it stops
    within about one period, well inside the watchdog; the hung-allocator test below has no
    DELETE and checks the watchdog alone."""
    sc = write_scenario(tmp_path, "kill_allocator", THREE_TASKS)
    cluster.rec.sub(cluster.session, cluster.keys.all_states, RobotState, "state")
    agents = cluster.agents(sc, "--watchdog", str(WATCHDOG))
    alloc = cluster.allocator(sc, "--mode", "baseline")
    took = _moving_then_stopped(cluster, agents, alloc.kill)
    print("\nallocator kill -9: zero velocity after " + ", ".join(f"{r} {1e3 * t:.0f} ms" for r, t in took.items())
          + f" (watchdog {1e3 * WATCHDOG:.0f} ms, bound {1e3 * (WATCHDOG + STOP_MARGIN):.0f} ms)")
    assert max(took.values()) <= WATCHDOG + STOP_MARGIN, took
    assert cluster.rec.bad == []
    for r, a in agents.items():
        assert a.running, f"{r} died"
        assert a.stop() == 0
        assert "forgetting its command seq" in a.stderr


@pytest.mark.system
def test_hung_allocator_robots_stop_by_their_watchdog(cluster, tmp_path):
    """SIGSTOP: the allocator's session is frozen, its liveliness token stays (until the zenoh lease),
    its commands stop. Only the robots' watchdog can stop them. Protocol v2: the watchdog ages a command
    by the state it answers (sent on the robot's clock), not by its arrival. Measured per robot: from
    the SIGSTOP, and from the state its last command (as received here) answers (as received here),
    to its first state with u == 0. Asserted: <= WATCHDOG + STOP_MARGIN after the SIGSTOP, and
    >= WATCHDOG - DT - 10 ms after that state (a stop on anything but the watchdog would come within
    a period of the freeze)."""
    sc = write_scenario(tmp_path, "hung_allocator", THREE_TASKS)
    rec = cluster.rec
    rec.sub(cluster.session, cluster.keys.all_states, RobotState, "state")
    rec.sub(cluster.session, cluster.keys.all_cmds, Command, "cmd")
    agents = cluster.agents(sc, "--watchdog", str(WATCHDOG))
    alloc = cluster.allocator(sc, "--mode", "baseline")
    t_stop = []
    took = _moving_then_stopped(cluster, agents, lambda: (t_stop.append(time.monotonic()),
                                                          alloc.proc.send_signal(signal.SIGSTOP)))
    # per robot: from the state its last command answers (as this test received both) to its first
    # zero-velocity state
    since_state, since_cmd = {}, {}
    for r in ROBOTS:
        t_cmd, _, last = max(((t, k, m) for t, k, m in rec.get("cmd") if m.robot == r), key=lambda row: row[0])
        t_state = next(t for t, _, m in rec.get("state") if m.robot == r and m.seq == last.answers)
        since_state[r] = t_stop[0] + took[r] - t_state
        since_cmd[r] = t_stop[0] + took[r] - t_cmd
    print("\nallocator SIGSTOP: zero velocity after " + ", ".join(f"{r} {1e3 * t:.0f} ms" for r, t in took.items())
          + " (after the state its last command answers: " + ", ".join(f"{1e3 * t:.0f}" for t in since_state.values())
          + " ms; after that command: " + ", ".join(f"{1e3 * t:.0f}" for t in since_cmd.values())
          + f" ms; watchdog {1e3 * WATCHDOG:.0f} ms, bound {1e3 * (WATCHDOG + STOP_MARGIN):.0f} ms)")
    # the watchdog, not anything earlier (the robot may have missed the last command the test saw: - DT)
    assert min(since_state.values()) >= WATCHDOG - DT - 0.01, since_state
    assert max(took.values()) <= WATCHDOG + STOP_MARGIN, took
    assert rec.get("cmd", since=t_stop[0] + 0.05) == []  # frozen: no command after the stop
    assert rec.bad == []
    alloc.kill()
    for r, a in agents.items():
        assert a.running and a.stop() == 0
        assert "watchdog: no fresh command" in a.stderr


# --- 3. the learner killed and restarted ---------------------------------------------------------------

PSI_MAX_AGE = 0.3  # s, the allocator's --psi-max-age: then the nominal model
# "No gap longer than a few periods" while the learner is away: 5 periods. Idle, the largest gap
# is ~40 ms (a period plus jitter); with the machine shared by other jobs (load average ~5 on
# 2 cores) up to ~140 ms were seen. An allocator that waited for the learner (as in lock-step)
# would stall for --psi-timeout or longer.
MAX_CMD_GAP = 5 * DT
# While the new learner starts (a Python process importing numpy/scipy/zenoh and loading its
# models: ~1 s of CPU on the same 2 cores) the control loop competes for the CPU; under other
# jobs' load gaps of up to ~0.36 s were seen then, with the allocator's own loop (its
# allocations' t) stalling as long: CPU starvation, not the protocol. Bound: 0.5 s, and the rate.
MAX_CMD_GAP_RESTART = 0.5


def _cmd_gaps(rec, since: float, until: float, t_ref: float) -> dict:
    """Per robot: (largest gap between its commands received in [since, until], when, rate in Hz)."""
    out = {}
    for r in ROBOTS:
        times = np.sort([t for t, _, m in rec.get("cmd", since=since, until=until) if m.robot == r])
        gaps = np.diff(times)
        out[r] = (float(gaps.max()), float(times[int(np.argmax(gaps))] - t_ref),
                  (len(times) - 1) / (times[-1] - times[0]))
    return out


@pytest.mark.system
def test_learner_kill9_and_restart_commands_never_stop(cluster, tmp_path):
    """Robust mode, real time. Measured: per robot, the gaps between consecutive commands received
    on its cmd key (a) while the learner is away: from 0.5 s before its kill -9 to its restart
    1.5 s later (> --psi-max-age, so the allocator goes through "last Psi", then "nominal", and
    says so), asserted <= MAX_CMD_GAP (5 periods); (b) from the restart until 0.5 s after the
    allocator uses the new learner's Psi again, asserted <= MAX_CMD_GAP_RESTART; the command rate
    >= 70 % of the control rate in both."""
    sc = write_scenario(tmp_path, "learner_restart", THREE_TASKS, disturbance=True)
    rec, keys = cluster.rec, cluster.keys
    rec.sub(cluster.session, keys.all_cmds, Command, "cmd")
    rec.sub(cluster.session, keys.all_psi, Psi, "psi")
    rec.sub(cluster.session, keys.allocation, Allocation, "alloc")
    learner = cluster.learner(sc)
    agents = cluster.agents(sc)
    alloc = cluster.allocator(sc, "--mode", "robust", "--psi-max-age", str(PSI_MAX_AGE))
    t_first = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3, timeout=30)[0]
    time.sleep(max(0.0, t_first + 1.0 - time.monotonic()))

    n_err = len(alloc.err)  # the allocator's log from the kill on
    t_kill = time.monotonic()
    learner.kill()
    time.sleep(1.5)
    t_restart = time.monotonic()
    learner = cluster.learner(sc, "learner again")
    t_ready = time.monotonic()
    deadline = time.monotonic() + 10
    while "".join(alloc.err[n_err:]).count("Psi from the learner again") < len(ROBOTS):
        assert time.monotonic() < deadline, alloc.stderr[-3000:]
        assert alloc.running, alloc.stderr[-3000:]
        time.sleep(0.05)
    t_again = time.monotonic()
    time.sleep(0.5)
    t_end = time.monotonic()

    away = _cmd_gaps(rec, t_kill - 0.5, t_restart, t_kill)
    back = _cmd_gaps(rec, t_restart, t_end, t_kill)
    for r in ROBOTS:
        print(f"{r}: learner away: largest command gap {1e3 * away[r][0]:.0f} ms ({away[r][1]:+.2f} s from the "
              f"kill), {away[r][2]:.1f} Hz; restarting: {1e3 * back[r][0]:.0f} ms ({back[r][1]:+.2f} s), "
              f"{back[r][2]:.1f} Hz")
    al = rec.get("alloc", since=t_kill - 0.5, until=t_end)
    loop = _gaps([m.t for _, _, m in al])
    print(f"learner down {t_restart - t_kill:.2f} s, ready {t_ready - t_restart:.2f} s after its restart, "
          f"Psi used again {t_again - t_ready:.2f} s after it was ready; the allocator's own loop: largest gap "
          f"{1e3 * float(loop.max()):.0f} ms at {al[int(np.argmax(loop))][0] - t_kill:+.2f} s; bounds "
          f"{1e3 * MAX_CMD_GAP:.0f} ms away, {1e3 * MAX_CMD_GAP_RESTART:.0f} ms restarting")
    assert max(g for g, _, _ in away.values()) <= MAX_CMD_GAP, away
    assert max(g for g, _, _ in back.values()) <= MAX_CMD_GAP_RESTART, back
    assert min(hz for _, _, hz in [*away.values(), *back.values()]) >= 0.7 / DT
    assert rec.get("psi", since=t_ready), "the new learner publishes no Psi"
    assert not rec.get("psi", since=t_kill + 0.1, until=t_restart)  # really gone

    assert alloc.stop() == 0
    err = "".join(alloc.err[n_err:])
    assert "learner learner gone" in err
    assert "using its last Psi" in err and "nominal model (no disturbance term)" in err
    ev = _summary(tmp_path)["allocator_events"]
    print(f"psi_last_used {ev['psi_last_used']}, psi_nominal {ev['psi_nominal']} robot-steps")
    assert ev["psi_last_used"] > 0 and ev["psi_nominal"] > 0 and ev["dropped"] == {}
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


@pytest.mark.system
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
    other = {"allocation": Allocation(-1, 1.0, ["r1"], ["t1"], ["t1"], "optimal", 1.0),
             "specialization": Specializations(-1, 1.0, ["r1"], ["t1"], [[1.0]]),
             "heartbeat": Heartbeat("allocator", "allocator", 1, 1.0)}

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
    rec.wait_for("psi", lambda r: True, since=t0, timeout=10)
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
        for key in (f"{keys.root}/alive/agent/bad.id{rep}/i1", keys.alive("agent", f"r9x{rep}", "i1"),
                    keys.alive("allocator", f"fake{rep}", "f4ke"), f"{keys.root}/alive/nobody/x{rep}/i1"):
            bogus_tokens.append(s.liveliness().declare_token(key))
        time.sleep(0.2)
    for tok in bogus_tokens[::2]:
        tok.undeclare()  # a DELETE for some of them
    time.sleep(1.0)
    t_check = time.monotonic()

    for r in ROBOTS:
        rows = [row for row in rec.get("state", since=t0) if row[2].robot == r]
        assert all(row[2].u == (0.0, 0.0) and row[2].x == x0[r] for row in rows), f"{r} moved on junk"
        late = [row for row in rows if row[0] >= t_check - 0.5]
        assert len(late) >= 0.5 / DT * 0.7, f"{r} stopped publishing"
        assert agents[r].running
        assert any(row[1].endswith(f"/{r}") for row in rec.get("heartbeat", since=t_check - 1.5))
    assert learner.running and {row[2].robot for row in rec.get("psi", since=t_check - 0.5)} == set(ROBOTS)
    print(f"\nphase 1: {len(rec.get('state', since=t_inject))} states, no robot moved "
          f"(u = 0, x unchanged over {t_check - t0:.1f} s)")

    # --- phase 2: the allocator running; junk on its inputs; it keeps allocating -------------------
    alloc = cluster.allocator(sc, "--mode", "robust")
    t1 = rec.wait_for("alloc", lambda r: len(r[2].robots) == 3, timeout=20)[0]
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
    time.sleep(1.0)
    t2 = time.monotonic()
    late = rec.get("alloc", since=t2 - 1.0, until=t2)
    assert alloc.running and len(late) >= 1.0 / DT * 0.7 and all(len(r[2].robots) == 3 for r in late)
    print(f"phase 2: {len(rec.get('alloc', since=t1))} allocations over {t2 - t1:.1f} s, "
          f"{len(late)} in the last 1 s after the junk")
    assert alloc.stop() == 0, alloc.stderr[-3000:]

    # --- the drop counters --------------------------------------------------------------------------
    ev = _summary(tmp_path)["allocator_events"]
    got_alloc = {tuple(k.split("/")): n for k, n in ev["dropped"].items()}
    print("allocator dropped", ev["dropped"])
    assert got_alloc == expect_alloc
    assert ev["robots_joined"] == 3  # unknown and bogus tokens are no members

    assert learner.stop() == 0
    line = next(ln for ln in learner.err if " stats {" in ln)
    stats = json.loads(line.split(" stats ", 1)[1])
    got_learner = {tuple(k.split(":")): n for k, n in stats["drops"].items()}
    print("learner dropped", stats["drops"])
    assert got_learner == expect_learner and stats["errors"] == 0
    for r, a in agents.items():
        assert a.stop() == 0
        line = next(ln for ln in a.err if "dropped {" in ln)
        got_agent = {tuple(k.split("/")): n for k, n in ast.literal_eval(line.split("dropped ", 1)[1]).items()}
        print(f"agent {r} dropped", dict(sorted(got_agent.items())))
        assert got_agent == expect_agent[r]


# --- 5. the same faults, scripted (`mrta launch --faults`, docs/faults.md) -------------------------------

@pytest.mark.system
def test_scripted_robot_kill_and_hung_allocator_measured_by_the_launcher(launch_faults):
    """The launcher performs the faults and reports them (summary.json "faults"): exp1 in real time,
    baseline; r4 killed at 3 s, the allocator SIGSTOPped for 1 s at 6 s. Bounds as above, from the fault
    instant: r4 out of the allocations within one period after its liveliness DELETE, the DELETE itself
    a few ms after the kill on loopback (+ 50 ms); every robot at zero velocity within the default
    watchdog (3 DT) + STOP_MARGIN; the team whole and commanded again within 1 s of the SIGCONT; the
    allocations stalled for the stop and not much longer (0.5 s); no stale command applied."""
    summary = launch_faults('[[faults]]\nt = 3.0\nprocess = "r4"\naction = "kill"\n\n'
                            '[[faults]]\nt = 6.0\nprocess = "allocator"\naction = "stop"\nduration = 1.0\n', 300)
    kill, hang = summary["faults"]
    assert kill["performed"] and kill["drop"] is not None and kill["drop"] <= DT + 0.05 + 0.05, kill
    assert summary["allocator_events"]["robots_left"] == 1
    assert hang["performed"] and hang["stop"] is not None and hang["stop"] <= 3 * DT + STOP_MARGIN, hang
    assert set(hang["stop_by_robot"]) == {"r1", "r2", "r3"}
    assert hang["recover"] is not None and hang["recover"] <= 1.0, hang
    assert 1.0 <= hang["stall"] <= 1.5, hang  # the stop, plus the allocator's first period after it (generous)
    assert kill["stale_applied"] == 0 and hang["stale_applied"] == 0
