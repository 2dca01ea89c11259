"""Robots beyond the scenario list from the outside (docs/missions.md sec. 4): `mrta agent --id r9 --kind K --pose
X,Y` started by hand next to a lock-step `mrta launch exp1`: it joins when the team is open (`--open`) and gets
commands; a closed team refuses it (counted); a secured open team lets in only an identity made for it (`mrta
secure add DIR --robot r9 --kind K`). No count of seconds is asserted: the tests wait for what they watch (a hang
guard only), then end the run."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import pytest
import zenoh

from mrta.run.trace import load_trace
from mrta.wire import Allocation, Keys, RobotState, decode
from mrta.wire.session import free_tcp_port, loopback_endpoint, zenoh_config

CLI = [sys.executable, "-m", "mrta.cli"]
HANG_GUARD = 120.0
pytestmark = pytest.mark.timeout(6 * HANG_GUARD)
AFTER = 30  # allocations a test watches after the event it waits for
GUEST = ["--kind", "single_integrator", "--pose", "0,0.5"]


class Watch:
    """The allocations' robots, and the robots whose states are seen, as a client hears them."""

    def __init__(self, session):
        self.lock, self.allocs, self.states = threading.Lock(), [], set()

        def on_alloc(sample):
            m = decode(sample.payload.to_bytes(), Allocation, str(sample.key_expr))
            with self.lock:
                self.allocs.append(set(m.robots))

        def on_state(sample):
            m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
            with self.lock:
                self.states.add(m.robot)

        keys = Keys()
        session.declare_subscriber(keys.allocation, on_alloc)
        session.declare_subscriber(keys.all_states, on_state)

    def until(self, cond, *alive) -> int:
        """Wait until cond(allocs, states) holds: the number of allocations then."""
        deadline = time.monotonic() + HANG_GUARD
        while True:
            with self.lock:
                if cond(self.allocs, self.states):
                    return len(self.allocs)
            for c in alive:
                assert c.running, c.stderr[-3000:]
            assert time.monotonic() < deadline, "hang guard"
            time.sleep(0.05)


def _launch(mrta_child, out, ep, grace, *extra):
    launcher = mrta_child(
        ["launch", "exp1", "--mode", "baseline", "--viewer", "none", "--listen", ep, "--out", str(out)]
        + ["--grace", str(grace), "--steps", "100000", *extra],
        "launch",
    )
    deadline = time.monotonic() + HANG_GUARD
    while not any("allocator ready" in line for line in launcher.out):
        assert launcher.running and time.monotonic() < deadline, launcher.stderr[-3000:]
        time.sleep(0.1)
    return launcher


def test_a_robot_beyond_the_list_joins_an_open_lockstep_team_and_gets_commands(tmp_path, mrta_child, grace):
    ep, out = loopback_endpoint(), tmp_path / "out"
    launcher = _launch(mrta_child, out, ep, grace, "--open")
    with zenoh.open(zenoh_config("client", [ep], [])) as s:
        watch = Watch(s)
        guest = mrta_child(["agent", "--id", "r9", "--scenario", "exp1", *GUEST, "--connect", ep], "guest")
        n = watch.until(lambda a, _: any("r9" in r for r in a), launcher, guest)
        watch.until(lambda a, _: len(a) >= n + AFTER, launcher, guest)
        guest.stop(signal.SIGINT, 2 * grace)
        stats = guest.stats
        m = watch.until(lambda a, _: a and "r9" not in a[-1], launcher)  # it went: out of the allocation
        watch.until(lambda a, _: len(a) >= m + 5, launcher)
        with watch.lock:
            assert all(r >= {"r1", "r2", "r3", "r4"} for r in watch.allocs[n - 1 :])  # the others stepped with it
    assert stats is not None and stats["applied"] >= AFTER, guest.stderr[-2000:]
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["allocator_events"]["guests"] == {"r9": "single_integrator"} and "r9" in summary["robots"]
    data = load_trace(out / "trace.csv")
    rows = data["robot"] == "r9"
    assert rows.sum() >= AFTER and set(data["kind"][rows]) == {"single_integrator"}
    assert abs(data["x"][rows][0]) < 0.05 and abs(data["y"][rows][0] - 0.5) < 0.05  # where it said it started


def test_a_closed_team_refuses_it_and_counts_it(tmp_path, mrta_child, grace):
    ep, out = loopback_endpoint(), tmp_path / "out"
    launcher = _launch(mrta_child, out, ep, grace)
    with zenoh.open(zenoh_config("client", [ep], [])) as s:
        watch = Watch(s)
        guest = mrta_child(["agent", "--id", "r9", "--scenario", "exp1", *GUEST, "--connect", ep], "guest")
        n = watch.until(lambda _, st: "r9" in st, launcher, guest)  # it is there, talking
        watch.until(lambda a, _: len(a) >= n + AFTER, launcher, guest)
        with watch.lock:
            assert not any("r9" in r for r in watch.allocs)
        guest.stop(signal.SIGINT, 2 * grace)
    assert guest.stats["applied"] == 0
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]
    dropped = json.loads((out / "summary.json").read_text())["allocator_events"]["dropped"]
    assert dropped.get("alive/unknown_robot", 0) >= 1 and dropped.get("info/unknown_robot", 0) >= 1, dropped
    assert "guests" not in json.loads((out / "summary.json").read_text())["allocator_events"]


def test_a_secured_open_team_lets_in_only_a_robot_with_its_own_identity(tmp_path, mrta_child, grace, child_env):
    team = tmp_path / "team"
    for args in (["init", team, "--scenario", "exp1"], ["add", team, "--robot", "r9", "--kind", "single_integrator"]):
        made = subprocess.run(CLI + ["secure", *map(str, args)], capture_output=True, text=True, env=child_env)
        assert made.returncode == 0, made.stderr
    ep, out = f"tls/127.0.0.1:{free_tcp_port()}", tmp_path / "out"
    launcher = _launch(mrta_child, out, ep, grace, "--open", "--secure", str(team))
    secure = ["--connect", ep, "--secure", str(team)]
    with zenoh.open(zenoh_config(None, [ep], (), str(team / "viewer.json5"))) as s:
        watch = Watch(s)
        # r8 has no identity of its own: it borrows r1's, whose rows do not reach r8's keys (the router drops it)
        intruder = mrta_child(["agent", "--id", "r8", "--scenario", "exp1", *GUEST, *secure, "--name", "r1"], "r8")
        guest = mrta_child(
            ["agent", "--id", "r9", "--scenario", "exp1", "--kind", "single_integrator", "--pose=-0.5,0.5"]
            + [*secure, "--name", "r9"],
            "r9",
        )
        n = watch.until(lambda a, _: any("r9" in r for r in a), launcher, guest, intruder)
        watch.until(lambda a, _: len(a) >= n + AFTER, launcher, guest, intruder)
        with watch.lock:
            assert not any("r8" in r for r in watch.allocs) and "r8" not in watch.states
        for c in (guest, intruder):
            c.stop(signal.SIGINT, 2 * grace)
    assert guest.stats["applied"] >= AFTER and intruder.stats["applied"] == 0
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]
    assert json.loads((out / "summary.json").read_text())["allocator_events"]["guests"] == {"r9": "single_integrator"}
