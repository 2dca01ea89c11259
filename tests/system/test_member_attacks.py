"""Issue 20 from the outside, real processes on a loopback router: what an authenticated member could do to the
whole team before, tried again (the in-process figures: `python -m mrta.bench.peers`).

- r3 announcing a model with l_p = 1e-13 (its own info key): before, the team filter failed for everyone and
  r1, r2, r4 moved 0.000 m; now the message is outside the kind's plausible range, dropped and counted, and the
  others keep moving;
- commands with u = 1e200 (and other huge inputs) in an allocator's name: before, OverflowError in the robot's
  filter and every agent exited with status 1; now each is clipped to the robot's limits, nobody exits.

Counted in allocator steps and robot states, never timed: a loaded machine makes the phases longer, not different.
"""

from __future__ import annotations

import json
import math
import threading
import time

import msgpack
import zenoh
from kit import READY_GUARD

from mrta.wire import VERSION, Allocation, Command, Keys, RobotState, decode, encode
from mrta.wire.session import zenoh_config

KEYS = Keys()
ROBOTS = ("r1", "r2", "r3", "r4")
HANG_GUARD = 120.0  # s a counted phase may take before the test fails (a hang, never a speed bound)
ATTACK_STEPS = 90  # allocator steps the l_p announcement lasts (3 s at 30 Hz)
MOVED = 0.02  # m each other robot moves meanwhile (exp1's robots drive ~0.1 m/s: ~0.3 m in 90 steps)
STATES = 90  # states of every robot the huge commands last
HUGE = [(1e200, 0.0), (0.0, -1e200), (-1e200, 1e200), (1.7e308, 1.7e308), (1e200, 1e-300), (-1e-320, 1e100)]


class Heard:
    """The states of every robot and the allocations this test's session hears (thread-safe)."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.states: dict[str, list] = {r: [] for r in ROBOTS}
        self.allocs: list = []
        session.declare_subscriber(KEYS.all_states, self._state)
        session.declare_subscriber(KEYS.allocation, self._alloc)

    def _state(self, sample) -> None:
        m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
        with self.lock:
            self.states[m.robot].append(m)

    def _alloc(self, sample) -> None:
        decode(sample.payload.to_bytes(), Allocation)
        with self.lock:
            self.allocs.append(time.monotonic())

    def last(self, r: str):
        with self.lock:
            return self.states[r][-1] if self.states[r] else None

    def count(self, r: str) -> int:
        with self.lock:
            return len(self.states[r])

    def steps_since(self, t: float) -> int:
        with self.lock:
            return sum(1 for a in self.allocs if a >= t)

    def since(self, r: str, k: int) -> list:
        with self.lock:
            return list(self.states[r][k:])


def _agents(mrta_child, ep: str) -> dict:
    agents = {
        r: mrta_child(["agent", "--id", r, "--scenario", "exp1", "--realtime", "--connect", ep], r) for r in ROBOTS
    }
    for a in agents.values():
        a.wait_ready(READY_GUARD)
    return agents


def _wait(cond, what: str) -> None:
    deadline = time.monotonic() + HANG_GUARD
    while not cond():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def test_a_robot_announcing_a_singular_model_leaves_the_others_moving(tmp_path, router, mrta_child):
    ep, _ = router
    agents = _agents(mrta_child, ep)
    out = tmp_path / "out"
    alloc = mrta_child(
        ["allocator", "--scenario", "exp1", "--realtime", "--mode", "baseline", "--steps", "100000", "--out", str(out)]
        + ["--connect", ep],
        "allocator",
    ).wait_ready(READY_GUARD)
    with zenoh.open(zenoh_config("client", [ep])) as s:
        heard = Heard(s)
        _wait(
            lambda: heard.steps_since(0.0) > 30 and all(heard.last(r) and any(heard.last(r).u) for r in ROBOTS), "start"
        )
        pub = s.declare_publisher(KEYS.info("r3"))
        # what r3 put before: a valid message of the protocol but for its value (built by hand: RobotInfo refuses it)
        bad = msgpack.packb(
            {
                "v": VERSION,
                "type": "robot_info",
                "robot": "r3",
                "kind": "unicycle",
                "params": ["l_p"],
                "values": [1e-13],
            }
        )
        first = {r: heard.count(r) for r in ROBOTS}
        t0, puts = time.monotonic(), 0
        while heard.steps_since(t0) < ATTACK_STEPS or puts < 4:
            assert time.monotonic() < t0 + HANG_GUARD, "the allocator stopped allocating"
            pub.put(bad)  # 1 a second, as r3's own: with them within the key's budget (a burst may go over it)
            puts += 1
            time.sleep(1.0)
        moved = {}
        for r in ("r1", "r2", "r4"):
            rows = heard.since(r, first[r])
            moved[r] = math.dist(rows[0].x[:2], rows[-1].x[:2])
    print(
        f"\nr3 announced l_p = 1e-13 {puts} times over {heard.steps_since(t0)} allocator steps: "
        + ", ".join(f"{r} moved {m:.3f} m" for r, m in moved.items())
    )
    assert alloc.stop() == 0 and all(a.stop() == 0 for a in agents.values())
    dropped = json.loads((out / "summary.json").read_text())["allocator_events"]["dropped"]
    print("allocator dropped", dropped)
    refused = dropped.get("info/out_of_range", 0) + dropped.get("info/over_budget", 0)
    assert dropped.get("info/out_of_range", 0) > 0 and refused >= puts - 1  # the last may be in flight at the stop
    assert all(m > MOVED for m in moved.values()), moved


def test_huge_commands_in_an_allocators_name_stop_no_agent(router, mrta_child):
    ep, _ = router
    agents = _agents(mrta_child, ep)
    with zenoh.open(zenoh_config("client", [ep])) as s:
        heard = Heard(s)
        instance = "b4dc0ffee0000020"
        token = s.liveliness().declare_token(KEYS.alive("allocator", "evil", instance))
        pubs = {r: s.declare_publisher(KEYS.cmd(r)) for r in ROBOTS}
        first = {r: heard.count(r) for r in ROBOTS}
        seq, deadline = 0, time.monotonic() + HANG_GUARD
        while min(heard.count(r) - first[r] for r in ROBOTS) < STATES:
            assert time.monotonic() < deadline, "the robots stopped publishing"
            for r in ROBOTS:
                last = heard.last(r)
                if last is not None:
                    u = HUGE[seq % len(HUGE)]
                    pubs[r].put(encode(Command(r, -1, u, instance, seq, last.seq, time.time())))
                    seq += 1
            time.sleep(0.03)
        token.undeclare()
        rows = {r: heard.since(r, first[r]) for r in ROBOTS}
    running = [r for r, a in agents.items() if a.running]
    print(f"\n{seq} commands with |u| up to 1.7e308 to {len(ROBOTS)} agents: {len(running)} still running")
    assert running == list(ROBOTS)
    for r, a in agents.items():
        assert a.stop() == 0, a.stderr[-2000:]
        st = a.stats
        print(
            f"{r}: {len(rows[r])} states meanwhile, stats { ({k: st[k] for k in ('corrected', 'applied') if k in st}) }"
        )
        for m in rows[r]:
            assert all(math.isfinite(v) for v in (*m.x, *m.u)), m
            assert abs(m.x[0]) <= 1.7 and abs(m.x[1]) <= 1.1, m  # inside the arena (and its margin)
