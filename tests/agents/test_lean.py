"""An agent process imports only what it uses: no scikit-learn, matplotlib, rerun or scipy, and with the
simulated body and its own safety filter no numpy or PIQP either (issue 12: ~48 -> ~20 MB at import).

The agent runs as a user starts it (`python -m mrta.cli agent`, the simulated body) against
a loopback router, under `-X importtime`, which lists on stderr every module the process
imports, the lazy ones included; the test stops it after it has run for a while and reads
the list. No allocator commands it there, so a second test drives the same code in a fresh
interpreter: the scenario loaded, the body stepped, commands through the safety filter
(corrected ones among them) with other robots' states decoded off the wire.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from kit import CHILD_GUARD, READY_GUARD

from mrta.launch.supervisor import KEEP, Child

HEAVY = ("sklearn", "matplotlib", "rerun", "scipy", "numpy", "piqp")
# and what a running agent does not need either: _hashlib maps libcrypto (3.4 MB resident; secrets and hmac
# import it), email comes with importlib.metadata (entry points, ~1.3 MB: only for a body not built in)
AVOIDED = ("_hashlib", "email")


def imported_modules(stderr: str) -> set:
    """Top-level package names of the `import time: ... | module` lines of -X importtime (mrta's by subpackage)."""
    names = set()
    for line in stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            name = line.rsplit("|", 1)[1].strip()
            if name and name != "package":
                parts = name.split(".")
                names.add(".".join(parts[:2]) if parts[0] == "mrta" else parts[0])
    return names


def test_agent_process_imports_no_heavy_package(router, child_env):
    endpoint, _ = router
    argv = [
        sys.executable,
        "-X",
        "importtime",
        "-m",
        "mrta.cli",
        "agent",
        "--id",
        "r1",
        "--scenario",
        "exp1",
        "--realtime",
        "--connect",
        endpoint,
    ]
    agent = Child("agent", argv, child_env, echo=False, stderr=KEEP, grace=5.0)
    try:
        agent.wait_ready(READY_GUARD)  # a hang guard: a loaded host starts it late, never wrongly
        time.sleep(1.0)  # its loop runs: states published, body stepped
        assert agent.running, agent.stderr[-2000:]
        threads = sorted(
            Path(f"/proc/{agent.proc.pid}/task/{t}/comm").read_text().strip()
            for t in os.listdir(f"/proc/{agent.proc.pid}/task")
        )
        assert "rx-0" in threads and "rx-1" not in threads, threads  # one rx worker (lean_runtime; zenoh's is 2)
    finally:
        agent.stop(signal.SIGINT)
    names = imported_modules(agent.stderr)
    assert {"zenoh", "msgpack", "mrta.agents", "mrta.sim"} <= names, sorted(names)  # the list is really the agent's
    assert not names & set(HEAVY + AVOIDED), f"an agent imported {sorted(names & set(HEAVY + AVOIDED))}"


DRIVE = """
import math
import sys
from mrta.agents.bodies import make_body
from mrta.agents.guard import RobotGuard
from mrta.config import load_scenario
from mrta.wire import RobotState
from mrta.sim.kinds import ROBOT_KINDS

sc = load_scenario("exp2")
(me, _), (other, kind) = [(r.id, r.kind) for r in sc.robots[:2]]
body = make_body("sim", sc, me, {})
guard = RobotGuard(me, sc, realtime=True)
x = body.state()
th = x[2] if len(x) == 3 else 0.0
state = ROBOT_KINDS[kind].pose_state(x[0] + 0.15 * math.cos(th), x[1] + 0.15 * math.sin(th), 0.0)  # just ahead, at rest
guard.offer(RobotState(other, -1, 1, 0.0, kind, state, (0.0,) * len(state), (0.0, 0.0)))
for k in range(60):
    body.apply(guard((10.0, 0.0), body.state()), sc.dt)  # far beyond the box (clipped to it), at the other robot
print(min(guard.corrected, guard.clipped), " ".join(sorted({".".join(m.split(".")[:2]) if m.startswith("mrta.") else m.split(".")[0]
                                       for m in sys.modules})))
"""


def test_the_agents_body_and_safety_filter_run_without_numpy(child_env):
    out = subprocess.run(
        [sys.executable, "-c", DRIVE], env=child_env, capture_output=True, text=True, timeout=CHILD_GUARD
    )
    assert out.returncode == 0, out.stderr[-2000:]
    corrected, *names = out.stdout.split()
    assert int(corrected) == 60  # every command was clipped to the box and corrected: the filter's QP really ran
    assert {"mrta.agents", "mrta.sim", "mrta.allocator", "mrta"} <= set(names), names
    assert not set(names) & set(HEAVY + AVOIDED), names
