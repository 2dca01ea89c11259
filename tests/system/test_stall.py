"""A subscriber that stops reading stalls nobody: real processes on a loopback router.

A process subscribed to mrta/<team>/** (what a recorder does) is SIGSTOPped for 10 s in the middle of
a real-time exp1 run. Its link's queue fills; with congestion control drop everywhere in real time and
the bounded drop wait (docs/protocol.md sec. 6), the router drops for that peer only. Measured by this
test's own session, counted by steps, not timed: the recorder stays stopped for STALL_STEPS allocator steps
(10 s of the control loop: its queue fills many times over), and over them every robot got exactly one command
per allocator step (the allocator's command seq advances by the team size between two of one robot's
commands). A team stalled by the recorder would not make those steps (the test fails at its hang guard); one
starved of CPU by other jobs just makes them later. The allocator runs with a large --state-max-age so that a
robot starved of CPU is not left out (another test's subject). The allocator's period p99 against an
unperturbed run is a benchmark figure (`mrta bench loop`: the stall case).
"""

from __future__ import annotations

import signal
import sys
import threading
import time

import numpy as np
from kit import READY_GUARD

from mrta.wire import Command, Keys, decode

STALL_STEPS = 300  # allocator steps the recorder stays stopped: 10 s of the control loop (issue 8)
HANG_GUARD = 120.0  # s for those steps (10 s quiet): only a stalled team fails on it


def test_a_sigstopped_wildcard_subscriber_stalls_no_one(tmp_path, router, mrta_child, child_env):
    import zenoh

    from mrta.bench.loop.perturb import SUBSCRIBER_SCRIPT
    from mrta.launch.supervisor import KEEP, Child
    from mrta.wire.session import zenoh_config

    ep, _ = router
    keys = Keys()
    zen = ["--connect", ep]
    robots = ("r1", "r2", "r3", "r4")
    agents = [mrta_child(["agent", "--id", r, "--scenario", "exp1", "--realtime"] + zen, r) for r in robots]
    for a in agents:
        a.wait_ready(READY_GUARD)
    sub = Child(
        "recorder", [sys.executable, "-c", SUBSCRIBER_SCRIPT, ep, keys.everything], child_env, echo=False, stderr=KEEP
    )
    try:
        sub.wait_ready(READY_GUARD)
        mrta_child(
            [
                "allocator",
                "--scenario",
                "exp1",
                "--mode",
                "baseline",
                "--realtime",
                "--steps",
                "100000",
                "--state-max-age",
                str(HANG_GUARD),
                "--out",
                str(tmp_path / "out"),
            ]
            + zen,
            "allocator",
        ).wait_ready(READY_GUARD)
        lock, cmds = threading.Lock(), []

        def on_cmd(sample):
            t = time.monotonic()
            m = decode(sample.payload.to_bytes(), Command)
            with lock:
                cmds.append((t, m.robot, m.seq))

        def steps_since(t0: float) -> int:  # the fewest commands any robot has received since t0
            with lock:
                return min(sum(1 for t, rr, _ in cmds if t >= t0 and rr == r) for r in robots)

        with zenoh.open(zenoh_config("client", [ep])) as s:
            s.declare_subscriber(keys.all_cmds, on_cmd)
            deadline = time.monotonic() + HANG_GUARD
            while len({r for _, r, _ in cmds}) < len(robots):
                assert time.monotonic() < deadline, "the team never started"
                time.sleep(0.1)
            time.sleep(1.0)
            t0 = time.monotonic()
            sub.proc.send_signal(signal.SIGSTOP)
            deadline = t0 + HANG_GUARD
            while steps_since(t0) < STALL_STEPS:
                assert time.monotonic() < deadline, f"{steps_since(t0)} of {STALL_STEPS} steps: the team stalled"
                time.sleep(0.05)
            t1 = time.monotonic()
            sub.proc.send_signal(signal.SIGCONT)
            time.sleep(0.5)
        with lock:
            during = [(t, r, seq) for t, r, seq in cmds if t0 <= t <= t1]
    finally:
        sub.proc.send_signal(signal.SIGCONT)
        sub.proc.kill()
        sub.proc.wait(10)
    for r in robots:
        times = np.array([t for t, rr, _ in during if rr == r])
        seqs = np.sort([seq for _, rr, seq in during if rr == r])
        print(
            f"{r}: {len(times)} commands in the {t1 - t0:.1f} s the recorder was stopped "
            f"({len(times) / (t1 - t0):.1f} Hz), largest gap {1e3 * np.diff(times).max():.0f} ms (not asserted)"
        )
        assert len(seqs) >= STALL_STEPS and np.all(np.diff(seqs) == len(robots)), (r, np.diff(seqs))
