"""Ctrl-C or SIGTERM in the middle of `mrta run`: the steps done are written (trace, summary, plots), not lost.

The run is a child process that signals itself from inside its 6th step (counted, not timed), with the real
handlers of mrta.wire.process; the old `mrta run` died at SIGTERM (status 143, nothing written) and printed
"interrupted" at Ctrl-C (130, nothing written).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

CHILD = """
import os, signal, sys, threading
import mrta.run.embedded as embedded
from mrta import cli
from mrta.wire import process

real, calls = embedded.team_step, []

def team_step(*args, **kwargs):
    calls.append(1)
    if len(calls) == 6:
        os.kill(os.getpid(), signal.{sig})
        while not all(e.is_set() for e in process._SIGNALS.events):  # the handler's thread sets it: lock-step
            threading.Event().wait(0.001)
    return real(*args, **kwargs)

embedded.team_step = team_step
sys.exit(cli.main(["run", "exp1", "--mode", "both", "--quiet", "--out", sys.argv[1]]))
"""


@pytest.mark.parametrize("sig, status", [("SIGTERM", 0), ("SIGINT", 128 + signal.SIGINT)])
def test_a_stop_in_the_middle_of_a_run_writes_the_steps_done(tmp_path, sig, status):
    out = tmp_path / "out"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-c", CHILD.format(sig=sig), str(out)], capture_output=True, text=True, env=env, timeout=600
    )
    assert proc.returncode == status, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert "stopped at step 6 of 3636" in proc.stdout, proc.stdout
    summary = json.loads((out / "robust" / "summary.json").read_text())
    assert summary["steps_done"] == 6 and summary["steps"] == 3636
    steps = {line.split(",", 1)[0] for line in (out / "robust" / "trace.csv").read_text().splitlines()[1:]}
    assert steps == {str(k) for k in range(6)}
    assert (out / "robust" / "energy.png").is_file()
    assert not (out / "baseline").exists()  # the second mode is not started after the stop
