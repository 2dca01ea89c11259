"""`mrta team status --connect EP` lists a running agent process with its heartbeat."""

from __future__ import annotations

import subprocess
import sys

from kit import READY_GUARD


def test_the_command_lists_a_running_agent(router, mrta_child):
    ep, _ = router
    agent = mrta_child(["agent", "--id", "r1", "--scenario", "exp1", "--connect", ep, "--team", "green"], "agent")
    agent.wait_ready(READY_GUARD)
    out = subprocess.run(
        # --wait: a hang guard (the listing ends once the one process is heard); the default 1.5 s is a person's
        # wait, and a loaded host may take longer to route a fresh subscription and beat
        [sys.executable, "-m", "mrta.cli", "team", "status", "--connect", ep, "--team", "green", "--wait", "60"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 2 and lines[1].split()[:2] == ["agent", "r1"] and "seq" in lines[1]
