"""The commands `mrta launch --print` prints run the team by hand: started in their order, each awaited by its
ready line (as one would on several hosts), they complete the run and write its outputs."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys

from kit import READY_GUARD

from mrta.launch.supervisor import KEEP, Child, shutdown


def test_the_printed_commands_run_the_team(tmp_path, child_env, grace):
    out = tmp_path / "out"
    printed = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "launch", "exp1", "--mode", "baseline", "--steps", "5", "--out", str(out)]
        + ["--print"],
        capture_output=True,
        text=True,
        timeout=120,
        env=child_env,
    )
    assert printed.returncode == 0, printed.stderr
    children = []
    try:
        for line in printed.stdout.splitlines():  # the router, the agents, the allocator: one by one
            argv = shlex.split(line)
            assert argv[0] == "mrta"
            c = Child(argv[1], [sys.executable, "-m", "mrta.cli", *argv[1:]], child_env, echo=False, stderr=KEEP)
            children.append(c)
            c.wait_ready(READY_GUARD)
        allocator = children[-1]
        assert allocator.proc.wait(180) == 0, allocator.stderr[-3000:]
    finally:
        shutdown(children, grace)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["steps"] == 5
