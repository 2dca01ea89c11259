"""Nothing outlives a killed launcher, not even a child a scripted fault holds stopped (SIGSTOP).

The children run in their own process groups of the launcher's session (mrta.launch.supervisor): when the
launcher dies by SIGKILL, the kernel continues the orphaned group of a stopped child and sends it SIGHUP, which
stops it as Ctrl-C would; the others see the launcher gone (mrta.wire.process.stop_event).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mrta.wire.process import PARENT_ENV

pytestmark = pytest.mark.system


def _children_of(launcher: int) -> list[int]:
    """The processes started by launcher `launcher` (its pid in their environment), still alive."""
    out = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes().split(b"\0")
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if f"{PARENT_ENV}={launcher}".encode() in env and state != "Z":
            out.append(int(entry.name))
    return out


def test_a_killed_launcher_leaves_no_child_behind_not_even_a_stopped_allocator(tmp_path):
    if not Path("/proc/self/environ").exists():
        pytest.skip("needs /proc")
    plan = tmp_path / "faults.toml"
    plan.write_text('[[faults]]\nt = 1.0\nprocess = "allocator"\naction = "stop"\nduration = 25.0\n')
    argv = [sys.executable, "-m", "mrta.cli", "launch", "exp1", "--mode", "baseline", "--realtime"]
    argv += ["--viewer", "none", "--steps", "900", "--faults", str(plan), "--out", str(tmp_path / "out")]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    with open(tmp_path / "launch.err", "w") as err:
        launcher = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, env=env, stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while "fault: allocator stop" not in (tmp_path / "launch.err").read_text():
            assert launcher.poll() is None and time.monotonic() < deadline, (tmp_path / "launch.err").read_text()
            time.sleep(0.2)
        children = _children_of(launcher.pid)
        assert len(children) >= 5  # the allocator and the 4 agents (baseline: no learner)
        launcher.send_signal(signal.SIGKILL)
        launcher.wait()
        deadline = time.monotonic() + 60  # generous: a loaded machine; the stop itself lasts 25 s
        while _children_of(launcher.pid) and time.monotonic() < deadline:
            time.sleep(0.5)
        left = _children_of(launcher.pid)
        print(f"\n{len(children)} children; {len(left)} left {time.monotonic() - deadline + 60:.1f} s after the kill")
        assert not left, [Path(f"/proc/{p}/cmdline").read_bytes().replace(b"\0", b" ")[:120] for p in left]
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        for pid in _children_of(launcher.pid):
            os.kill(pid, signal.SIGKILL)
