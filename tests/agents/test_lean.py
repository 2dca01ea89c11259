"""An agent process imports only what it uses: no scikit-learn, matplotlib, rerun or scipy.

The agent runs as a user starts it (`python -m mrta.cli agent`, the simulated body) against
a loopback router, under `-X importtime`, which lists on stderr every module the process
imports, the lazy ones included; the test stops it after it has run for a while and reads
the list.
"""
from __future__ import annotations

import signal
import sys
import time

from mrta.launch.supervisor import KEEP, Child

HEAVY = ("sklearn", "matplotlib", "rerun", "scipy")


def imported_modules(stderr: str) -> set:
    """Top-level package names of the `import time: ... | module` lines of -X importtime."""
    names = set()
    for line in stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            name = line.rsplit("|", 1)[1].strip()
            if name and name != "package":
                names.add(name.split(".")[0])
    return names


def test_agent_process_imports_no_heavy_package(router, child_env):
    endpoint, _ = router
    argv = [sys.executable, "-X", "importtime", "-m", "mrta.cli", "agent", "--id", "r1", "--scenario", "exp1",
            "--realtime", "--connect", endpoint]
    agent = Child("agent", argv, child_env, echo=False, stderr=KEEP, grace=5.0)
    try:
        agent.wait_ready(60.0)
        time.sleep(1.0)  # its loop runs: states published, body stepped
        assert agent.running, agent.stderr[-2000:]
    finally:
        agent.stop(signal.SIGINT)
    names = imported_modules(agent.stderr)
    assert {"zenoh", "numpy", "agents"} <= names, sorted(names)  # the list is really the agent's
    assert not names & set(HEAVY), f"an agent imported {sorted(names & set(HEAVY))}"
