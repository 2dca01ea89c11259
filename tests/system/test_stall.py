"""A subscriber that stops reading stalls nobody: real processes on a loopback router.

A process subscribed to mrta/<team>/** (what a recorder does) is SIGSTOPped for 10 s in the middle of
a real-time exp1 run. Its link's queue fills; with congestion control drop everywhere in real time and
the bounded drop wait (docs/protocol.md sec. 6), the router drops for that peer only. Measured by this
test's own session: every robot keeps receiving commands (the largest gap per robot while the subscriber
is stopped, and the command rate). Generous bounds from the design: no gap above 0.5 s (15 periods;
a stall of the team would be the whole 10 s), the rate at least half the control rate. The allocator's
period p99 against an unperturbed run is a benchmark figure (`mrta bench loop`: the stall case).
"""
from __future__ import annotations

import signal
import sys
import threading
import time

import numpy as np
import pytest

from mrta.wire import Command, Keys, decode

DT = 0.033
STALL = 10.0  # s (issue 8)


@pytest.mark.system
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
        a.wait_ready(120)
    sub = Child("recorder", [sys.executable, "-c", SUBSCRIBER_SCRIPT, ep, keys.everything], child_env, echo=False,
                stderr=KEEP)
    try:
        sub.wait_ready(60)
        mrta_child(["allocator", "--scenario", "exp1", "--mode", "baseline", "--realtime", "--steps", "100000",
                    "--out", str(tmp_path / "out")] + zen, "allocator").wait_ready(120)
        lock, cmds = threading.Lock(), []

        def on_cmd(sample):
            t = time.monotonic()
            m = decode(sample.payload.to_bytes(), Command)
            with lock:
                cmds.append((t, m.robot))

        with zenoh.open(zenoh_config("client", [ep])) as s:
            s.declare_subscriber(keys.all_cmds, on_cmd)
            deadline = time.monotonic() + 60
            while len({r for _, r in cmds}) < len(robots):
                assert time.monotonic() < deadline, "the team never started"
                time.sleep(0.1)
            time.sleep(1.0)
            t0 = time.monotonic()
            sub.proc.send_signal(signal.SIGSTOP)
            time.sleep(STALL)
            t1 = time.monotonic()
            sub.proc.send_signal(signal.SIGCONT)
            time.sleep(0.5)
        with lock:
            during = [(t, r) for t, r in cmds if t0 <= t <= t1]
    finally:
        sub.proc.send_signal(signal.SIGCONT)
        sub.proc.kill()
        sub.proc.wait(10)
    for r in robots:
        times = np.array([t for t, rr in during if rr == r])
        gaps = np.diff(np.concatenate([[t0], times, [t1]]))
        rate = len(times) / (t1 - t0)
        print(f"{r}: {len(times)} commands in the {STALL:.0f} s the recorder was stopped ({rate:.1f} Hz), "
              f"largest gap {1e3 * gaps.max():.0f} ms")
        assert gaps.max() <= 0.5, r
        assert rate >= 0.5 / DT, r
