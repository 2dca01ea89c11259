"""`mrta task` against a secured team, every process real (docs/missions.md sec. 3): a robot's identity cannot put
an operation (nothing changes); the operator made by `mrta secure init --operator` and one added later by `mrta
secure add --operator` can; once revoked (and the router restarted), an operator cannot connect at all."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time

import pytest

from mrta.wire.session import free_tcp_port

CLI = [sys.executable, "-m", "mrta.cli"]
HANG_GUARD = 60.0  # s: a stop, a step, an answer; never a speed bound
pytestmark = pytest.mark.timeout(12 * HANG_GUARD)


def _mrta(args, env, timeout=HANG_GUARD * 2):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, env=env, timeout=timeout)


def _states(listed: str) -> dict:
    """task id -> state, from `mrta task list`'s table."""
    rows = [ln.split() for ln in listed.splitlines()[1:] if ln and not ln.startswith("(")]
    return {r[0]: r[2] for r in rows}


def _launch(mrta_child, team, ep, out, grace):
    launcher = mrta_child(
        ["launch", "exp1", "--secure", str(team), "--listen", ep, "--realtime", "--mode", "baseline"]
        + ["--viewer", "none", "--out", str(out), "--grace", str(grace), "--steps", "100000"],
        "launch",
    )
    while not any("allocator ready" in line for line in launcher.out):
        assert launcher.running, launcher.stderr[-3000:]
        time.sleep(0.1)
    return launcher


def test_only_an_operator_changes_the_tasks_of_a_secured_team(tmp_path, mrta_child, grace, child_env):
    team = tmp_path / "team"
    made = _mrta(["secure", "init", team, "--scenario", "exp1", "--operator", "alice"], child_env)
    assert made.returncode == 0, made.stderr
    added = _mrta(["secure", "add", team, "--operator", "bob"], child_env)
    assert added.returncode == 0, added.stderr
    ep = f"tls/127.0.0.1:{free_tcp_port()}"

    def task(name, *args, timeout=HANG_GUARD):
        return _mrta(
            ["task", args[0], "--connect", ep, "--secure", team, "--name", name, *args[1:], "--timeout", timeout],
            child_env,
        )

    launcher = _launch(mrta_child, team, ep, tmp_path / "out1", grace)
    # a robot's identity: the router drops its put (no ACL row), so no allocator ever answers it
    robot = task("r1", "add", "t6", "--goal", "0.3,0", timeout=5)
    assert robot.returncode == 2 and "no answer from an allocator" in robot.stderr, robot
    ok = task("alice", "add", "t5", "--goal", "0.3,0", "--pi-star", "0.5")
    assert ok.returncode == 0 and "acknowledged" in ok.stdout, ok
    later = task("bob", "update", "t5", "--goal", "0.3,0.2")
    assert later.returncode == 0 and "acknowledged" in later.stdout, later
    listed = task("alice", "list")
    assert listed.returncode == 0, listed
    states = _states(listed.stdout)
    assert states["t5"] == "active" and "t6" not in states, listed.stdout  # r1's operation changed nothing
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]

    revoked = _mrta(["secure", "revoke", team, "alice"], child_env)
    assert revoked.returncode == 0, revoked.stderr
    shutil.copy(team / "revoked" / "alice.json5", team / "alice.json5")  # she kept a copy of her identity
    launcher = _launch(mrta_child, team, ep, tmp_path / "out2", grace)
    gone = task("alice", "cancel", "t1", timeout=5)
    assert gone.returncode == 2 and "error: zenoh:" in gone.stderr and len(gone.stderr.splitlines()) == 1, gone
    assert "Traceback" not in gone.stderr
    kept = task("bob", "cancel", "t1")  # the control: the operator not revoked, on the same router
    assert kept.returncode == 0 and "acknowledged" in kept.stdout, kept
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]
