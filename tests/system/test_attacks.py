"""Attacks on protocol v2 by an outside publisher, real processes on a loopback router (multicast and gossip off).

- a hostile "allocator" (a token of its own and commands answering the robots' real states) drives two
  robots at each other at full speed: the robots' own safety filters keep them apart;
- real time: a forged high-seq command, forged allocator DELETEs, a fake psi beyond d_max, states outside
  the arena or out of reach, a flood of replayed states, payloads nested 1000 deep: no robot is moved,
  frozen or crashed; every receiver counts each under its own reason;
- lock-step: a run with an attacker connected (copies of every genuine message with their counters pushed
  to the maximum, psi beyond d_max, states outside the arena, a flapping fake allocator token) has the
  same trace as the run without it: max difference 0.
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from kit import READY_GUARD

from mrta.config import load_scenario
from mrta.run.trace import load_trace
from mrta.wire import MAX_INT, Allocation, Command, Keys, Psi, RobotState, decode, encode
from mrta.wire.bounds import Bounds

KEYS = Keys()
DT = 0.033
HANG_GUARD = 60.0  # s a phase counted in steps may take before the test fails (a hang, never a speed bound)
# The real-time attack run's allocator leaves out a robot whose newest state is older than STATE_MAX_AGE (its
# default is 0.5 s): a robot left out of more than FROZEN_OUT steps in a row was frozen out. 2 s, not the
# default, so that only an agent starved of the CPU for 2 s (not 0.5 s: seen at load 70 on 2 cores) is left out
# that long for its own reasons; the flood lasts at least 2 FROZEN_OUT steps, so a freeze it caused shows.
STATE_MAX_AGE = 2.0
FROZEN_OUT = round(STATE_MAX_AGE / DT)
ATTACK_STEPS = 120  # the attacks last at least this many allocator steps (and at least 4 s)
# Every forged position is at least FORGED_OFF m from the robot's own (a 0.5 m jump, or outside the arena). A
# robot's own motion between two allocator steps is at most ~5 periods at full speed (~7 mm each: a command is
# applied while the state it answers is at most the watchdog's 3 periods old), plus the slope's drift while
# stopped: a few cm however late the steps come. Half the forgery's offset tells the two apart.
FORGED_OFF = 0.5
FORGED_AHEAD = 30  # states: the jump's seq is 1 s of the robot's states ahead of what this process last heard
MOVED = 0.05  # m every robot moves during the attacks (and in the allocator's trace of them)
CLOSED = 0.3  # m of their 0.8 m gap the hostile allocator's robots close: they obeyed it
# a 1 KB map whose "v" is nested 1000 deep: {"v": [[[...2...]]], "type": "robot_state"}
DEEP = b"\x82\xa1v" + b"\x91" * 1000 + b"\x02\xa4type\xabrobot_state"


def _two_quads(tmp_path: Path) -> Path:
    """Two single integrators 0.8 m apart, facing nothing in particular, and one task far from both."""
    text = (
        f'name = "duel"\nduration = 60.0\ndt = {DT}\nbeta = 1.0\n'
        "[miqp]\nC = 1000.0\nl = 0.001\nkappa = 10000.0\ndelta_max = 10.0\n"
        '[gamma]\nkind = "linear"\ngain = 0.08\n'
        '[[robots]]\nid = "q1"\nkind = "single_integrator"\nx = -0.4\ny = 0.0\n'
        '[[robots]]\nid = "q2"\nkind = "single_integrator"\nx = 0.4\ny = 0.02\n'
        '[[tasks]]\nid = "t1"\ngoal = [0.0, 0.9]\npi_star = 1.0\n'
    )
    path = tmp_path / "duel.toml"
    path.write_text(text, encoding="utf-8")
    return path


class Newest:
    """The newest state of each robot as this test's session hears it (thread-safe)."""

    def __init__(self, session, keys: Keys = KEYS):
        self.lock = threading.Lock()
        self.states: dict[str, list] = {}
        session.declare_subscriber(keys.all_states, self._on)

    def _on(self, sample) -> None:
        try:
            m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
        except Exception:
            return
        with self.lock:
            self.states.setdefault(m.robot, []).append((time.monotonic(), m))

    def last(self, robot: str) -> RobotState | None:
        with self.lock:
            got = self.states.get(robot)
            return got[-1][1] if got else None

    def rows(self, robot: str, since: float = -math.inf) -> list:
        with self.lock:
            return [r for r in self.states.get(robot, []) if r[0] >= since]


def _client(ep):
    import zenoh

    from mrta.wire.session import zenoh_config

    return zenoh.open(zenoh_config("client", [ep]))


def _stats(child) -> dict:
    st = child.stats
    assert st is not None, child.stderr()[-2000:]
    return st


def test_a_hostile_allocator_commanding_a_collision_course_collides_nobody(tmp_path, router, mrta_child):
    """The allocator replaced by this test: a token of its own, commands answering each robot's newest state
    (so they are fresh and obeyed), each at full speed straight at the other robot. Measured from the robots'
    states: they moved towards each other, and their distance never fell below the collision distance."""
    from mrta.sim.world import ROBOT_DIAMETER

    ep, _ = router
    sc = _two_quads(tmp_path)
    agents = {
        r: mrta_child(["agent", "--id", r, "--scenario", str(sc), "--realtime", "--connect", ep], r)
        for r in ("q1", "q2")
    }
    for a in agents.values():
        a.wait_ready(READY_GUARD)
    with _client(ep) as s:
        seen = Newest(s)
        instance = "b4dc0ffee0000001"
        token = s.liveliness().declare_token(KEYS.alive("allocator", "evil", instance))
        pubs = {r: s.declare_publisher(KEYS.cmd(r)) for r in agents}
        # 180 states of each robot (6 s of their periods), and until they closed CLOSED m of the gap: counted, so
        # a loaded machine (late ticks, commands gone stale and robots stopped by their watchdogs) drives them as
        # far as a quiet one, later
        seq, deadline = 0, time.monotonic() + HANG_GUARD
        while len(dist := _gap(seen, agents)) < 180 or dist[0] - dist.min() <= CLOSED:
            assert time.monotonic() < deadline, "the robots stopped publishing, or never obeyed"  # obeyed: closed
            st = {r: seen.last(r) for r in agents}
            if all(st.values()):
                for r, other in (("q1", "q2"), ("q2", "q1")):
                    d = np.array(st[other].x) - np.array(st[r].x)
                    u = 0.2 * d / max(np.linalg.norm(d), 1e-9) * 2.0  # beyond the limits, straight at it
                    pubs[r].put(encode(Command(r, -1, u, instance, seq, st[r].seq, time.time())))
                    seq += 1
            time.sleep(DT / 2)
        token.undeclare()
    dist = _gap(seen, agents)
    assert all(a.stop() == 0 for a in agents.values())
    print(
        f"\nhostile allocator: distance {dist[0]:.3f} m -> min {dist.min():.3f} m "
        f"(collision below {ROBOT_DIAMETER} m); corrected commands: "
        + ", ".join(f"{r} {_stats(a)['corrected']}" for r, a in agents.items())
    )
    assert dist.min() >= ROBOT_DIAMETER
    assert all(_stats(a)["corrected"] > 0 for a in agents.values())


def _gap(seen: Newest, agents) -> np.ndarray:
    """The distance between q1 and q2, their states paired in time order (both publish every period)."""
    rows = {r: seen.rows(r) for r in agents}
    n = min(len(v) for v in rows.values())
    if n == 0:
        return np.zeros(0)
    p1, p2 = (np.array([m.x[:2] for _, m in rows[r][:n]]) for r in ("q1", "q2"))
    return np.linalg.norm(p1 - p2, axis=1)


def _heard(sample, allocs: list, steps_t: dict) -> None:
    """An allocation heard: its receipt time, and its t."""
    rx = time.monotonic()
    steps_t[rx] = decode(sample.payload.to_bytes(), Allocation, str(sample.key_expr)).t
    allocs.append(rx)


def _moved(rows: list, forged: set) -> float:
    """How far a robot got over these states of it as this session heard them, the ones it forged left out."""
    xy = [m.x[:2] for _, m in rows if (m.robot, m.seq, m.x[0]) not in forged]
    return float(np.hypot(xy[-1][0] - xy[0][0], xy[-1][1] - xy[0][1])) if xy else 0.0


def _attack_loop(s, seen: Newest, robots, stop: threading.Event, counts: dict) -> None:
    """Forged high-seq commands, forged allocator DELETEs, fake psi, implausible states, deep nesting."""
    k = 0
    while not stop.wait(0.05):
        k += 1
        for r in robots:
            st = seen.last(r)
            if st is None:
                continue
            # a forged command: seq pushed to the maximum, for a state the robot never sent
            s.put(KEYS.cmd(r), encode(Command(r, -1, [0.2, 3.0], "f4ke", MAX_INT, MAX_INT, time.time())))
            # a psi far beyond d_max, answering the robot's real newest state
            n = len(st.x)
            s.put(KEYS.psi(r), encode(Psi(r, -1, st.seq, st.x, [[50.0] * n] * 2**n, MAX_INT, MAX_INT)))
            # states it cannot have reached: outside the arena, and FORGED_OFF (half a metre) off
            counts["forged"].update({(r, st.seq + 1, 1.5), (r, st.seq + FORGED_AHEAD, st.x[0] + FORGED_OFF)})
            s.put(KEYS.state(r), encode(replace(st, seq=st.seq + 1, x=(1.5, 1.5, *st.x[2:]))))
            # (its seq FORGED_AHEAD ahead, so it is ahead of the robot's newest one however late this process
            # runs: with seq + 1 it raced the robot's next state and lost on a loaded machine, dropped as old)
            s.put(KEYS.state(r), encode(replace(st, seq=st.seq + FORGED_AHEAD, x=(st.x[0] + FORGED_OFF, *st.x[1:]))))
            for key in (KEYS.cmd(r), KEYS.state(r), KEYS.psi(r)):
                s.put(key, DEEP)
            counts["puts"] += 8
        # a DELETE of another allocator name (its token comes and goes)
        tok = s.liveliness().declare_token(KEYS.alive("allocator", "allocator", f"f4ke{k % 3}"))
        tok.undeclare()


def test_realtime_attacks_move_freeze_or_crash_no_robot(tmp_path, router, mrta_child):
    """A real-time exp1 team (robust mode, the learner up) under every attack at once (4 s, and at least
    ATTACK_STEPS allocator steps), then a flood (2 s, and at least 2 FROZEN_OUT allocator steps) of replayed
    copies of a robot's states as fast as this process can put them. Asserted, counted in steps: every robot kept in the allocator's steps (never left out of more
    than FROZEN_OUT in a row) and moving, never at a forged position; nobody crashed, no collision, and each
    attack was counted under its own reason by the receivers it reached."""
    ep, _ = router
    zen = ["--connect", ep]
    robots = ("r1", "r2", "r3", "r4")
    learner = mrta_child(["learner", "--scenario", "exp1", "--realtime"] + zen, "learner")
    agents = {r: mrta_child(["agent", "--id", r, "--scenario", "exp1", "--realtime"] + zen, r) for r in robots}
    for c in (learner, *agents.values()):
        c.wait_ready(READY_GUARD)
    alloc = mrta_child(
        [
            "allocator",
            "--scenario",
            "exp1",
            "--realtime",
            "--steps",
            "100000",
            "--state-max-age",
            str(STATE_MAX_AGE),
            "--out",
            str(tmp_path / "out"),
        ]
        + zen,
        "allocator",
    ).wait_ready(READY_GUARD)
    with _client(ep) as s:
        seen = Newest(s)
        allocs: list = []  # receipt times
        steps_t: dict = {}  # receipt time -> the allocation's t (the allocator's clock: the trace's)
        s.declare_subscriber(KEYS.allocation, lambda smp: _heard(smp, allocs, steps_t))
        deadline = time.monotonic() + HANG_GUARD
        while not (len(allocs) > 30 and all(seen.last(r) is not None and any(seen.last(r).u) for r in robots)):
            assert time.monotonic() < deadline, "the team never started"
            time.sleep(0.1)
        counts = {"puts": 0, "flood": 0, "forged": set()}  # forged: (robot, seq, x) of each forged state
        stop = threading.Event()
        attacker = threading.Thread(target=_attack_loop, args=(s, seen, robots, stop, counts), daemon=True)
        t0 = time.monotonic()
        attacker.start()
        # 4 s, ATTACK_STEPS allocations, and every robot MOVED m (a loaded machine's watchdogs stop robots
        # now and then: they get there later; a robot the attacks froze fails at the hang guard)
        while (
            time.monotonic() < t0 + 4.0
            or sum(1 for t in allocs if t >= t0) < ATTACK_STEPS
            or min(_moved(seen.rows(r, since=t0), counts["forged"]) for r in robots) < MOVED
        ):
            assert time.monotonic() < t0 + HANG_GUARD, "the allocator stopped allocating, or a robot stopped moving"
            time.sleep(0.1)
        stop.set()
        attacker.join(5)
        time.sleep(0.2)  # the newest state is a genuine one again
        t_flood = time.monotonic()
        copy = encode(seen.last("r1"))
        pub = s.declare_publisher(KEYS.state("r1"))
        # at least 2 s, and until the allocator made FROZEN_OUT steps during it (counted: a flood that froze
        # the allocator fails at the hang guard; a loaded machine just makes those steps later)
        while time.monotonic() < t_flood + 2.0 or sum(1 for t in allocs if t >= t_flood) < 2 * FROZEN_OUT:
            assert time.monotonic() < t_flood + HANG_GUARD, "the allocator stopped allocating under the flood"
            for _ in range(200):
                pub.put(copy)
            counts["flood"] += 200
        t1 = time.monotonic()
        time.sleep(0.5)
        flood_rate = counts["flood"] / (t1 - t_flood)
        alloc_rate = sum(1 for t in allocs if t_flood <= t <= t1) / (t1 - t_flood)
    print(
        f"flood: {flood_rate:.0f} replayed states/s for {t1 - t_flood:.1f} s; allocations meanwhile "
        f"{alloc_rate:.1f}/s (its rate: mrta bench loop)"
    )
    assert alloc.stop() == 0 and learner.stop() == 0
    trace = load_trace(tmp_path / "out" / "trace.csv")
    t_begin = min(steps_t[rx] for rx in allocs if rx >= t0)
    t_att = trace["t"] >= t_begin  # the attack and the flood: from the first step this session heard after t0
    for r in robots:
        mine = (trace["robot"] == r) & t_att
        x, y, t, k = trace["x"][mine], trace["y"][mine], trace["t"][mine], trace["step"][mine]
        step = np.hypot(np.diff(x), np.diff(y))
        moved = float(np.hypot(x[-1] - x[0], y[-1] - y[0]))
        print(
            f"{r}: {mine.sum()} steps under attack, moved {moved:.3f} m, largest step {step.max():.4f} m, "
            f"largest gap between steps {1e3 * np.diff(t).max():.0f} ms"
        )
        assert np.all(np.abs(x) <= 1.6) and np.all(np.abs(y) <= 1.0), r  # never taken out of the arena
        assert step.max() < FORGED_OFF / 2, r  # never at a forged position
        assert np.diff(k).max() <= FROZEN_OUT, r  # kept in the steps (counted in steps): never frozen out
        assert moved > MOVED, r  # and moving: its commands were applied
    # the jump is implausible at any lag: further than a robot can go in FORGED_AHEAD states
    assert Bounds.from_scenario(load_scenario("exp1")).reach("unicycle", FORGED_AHEAD) < FORGED_OFF
    ev = json.loads((tmp_path / "out" / "summary.json").read_text())
    dropped = ev["allocator_events"]["dropped"]
    print("allocator dropped", dropped)
    assert ev["safety"]["collisions"] == 0
    for reason in (
        "state/outside_arena",
        "state/implausible",
        "state/old",
        "state/too_deep",
        "psi/beyond_d_max",
        "psi/too_deep",
    ):
        assert dropped.get(reason, 0) > 0, reason
    for a in agents.values():
        assert a.stop() == 0, a.stderr[-2000:]
        st = _stats(a)
        assert st["stale"] > 0 and st["dropped"].get("cmd/too_deep", 0) > 0, st
        assert st["allocator_losses"] == 1, st  # only the real allocator's end, never a forged DELETE


def _copy_attacker(s, stop: threading.Event, counts: dict) -> threading.Thread:
    """Copies of every genuine state, command and psi with their counters pushed to the maximum, psi beyond
    d_max, states outside the arena, and a fake allocator token flapping, all the time."""
    import queue

    got: queue.Queue = queue.Queue(maxsize=10_000)

    def grab(sample):
        try:
            got.put_nowait((str(sample.key_expr), sample.payload.to_bytes()))
        except Exception:
            pass

    subs = [s.declare_subscriber(k, grab) for k in (KEYS.all_states, KEYS.all_cmds, KEYS.all_psi)]

    mine: set = set()  # hashes of what it put itself (its subscriptions hear its own puts)

    def put(key, payload: bytes) -> None:
        if len(mine) > 100_000:
            mine.clear()
        mine.add(hash(payload))
        s.put(key, payload)
        counts["puts"] += 1

    def run():
        k = 0
        tok = None
        while not stop.is_set():
            k += 1
            if k % 5 == 0:  # the fake allocator token flaps
                if tok is None:
                    tok = s.liveliness().declare_token(KEYS.alive("allocator", "allocator", "f4ke0000f4ke0000"))
                else:
                    tok.undeclare()
                    tok = None
            try:
                key, payload = got.get(timeout=0.01)
            except queue.Empty:
                continue
            if hash(payload) in mine:
                continue
            try:
                m = decode(payload, None, key)
            except Exception:
                continue
            out = []
            if isinstance(m, RobotState):
                out = [
                    replace(m, step=MAX_INT, seq=MAX_INT),
                    replace(m, seq=MAX_INT),
                    replace(m, seq=m.seq + 1, x=(1.5, 1.5, *m.x[2:])),
                ]
            elif isinstance(m, Command):
                out = [replace(m, step=MAX_INT, seq=MAX_INT, answers=MAX_INT), replace(m, answers=MAX_INT)]
            elif isinstance(m, Psi):
                out = [
                    replace(m, step=MAX_INT, answers=MAX_INT, model_version=MAX_INT, n_samples=MAX_INT),
                    replace(m, vertices=[[v * 500.0 + 1.0 for v in row] for row in m.vertices]),
                ]
            for msg in out:
                put(key, encode(msg))
            put(key, payload)  # and the genuine one replayed
        if tok is not None:
            tok.undeclare()
        del subs[:]

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_a_lockstep_run_with_an_attacker_connected_has_the_same_trace(tmp_path, router, child_env, max_trace_diff):
    import subprocess
    import sys

    ep, _ = router
    steps = 150
    traces, drops = {}, {}
    for attacked in (False, True):
        out = tmp_path / ("attacked" if attacked else "clean")
        stop, counts = threading.Event(), {"puts": 0}
        with _client(ep) as s:
            thread = _copy_attacker(s, stop, counts) if attacked else None
            proc = subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "mrta.cli",
                    "launch",
                    "exp1",
                    "--connect",
                    ep,
                    "--grace",
                    str(HANG_GUARD),
                    "--viewer",
                    "none",
                    "--steps",
                    str(steps),
                    "--out",
                    str(out),
                ],
                capture_output=True,
                text=True,
                env=child_env,
                timeout=400,
            )
            stop.set()
            if thread is not None:
                thread.join(5)
        assert proc.returncode == 0, proc.stderr[-4000:]
        if attacked:
            assert counts["puts"] > 1000, counts
        summary = json.loads((out / "summary.json").read_text())
        assert summary["steps"] == steps, summary
        drops[attacked] = summary["allocator_events"]["dropped"]
        assert summary["allocator_events"]["psi_timeouts"] == 0
        traces[attacked] = load_trace(out / "trace.csv")
    worst = max_trace_diff(traces[True], traces[False])
    print(f"\nattacked vs clean lock-step run: max difference {worst}; the attacked allocator dropped {drops[True]}")
    assert worst == 0.0
    assert drops[False] == {} and drops[True].get("state/implausible", 0) > 0
    assert drops[True].get("psi/beyond_d_max", 0) + drops[True].get("psi/implausible", 0) > 0
