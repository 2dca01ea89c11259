"""The live view from every process: `mrta launch --record FILE` writes one recording in which the
allocator, every robot process and the learner have their own entities (mrta.run.viz's tree).

A short lock-step exp1 run (robust: the learner runs) with the viewer off and the recorder on; the
.rrd is read back with rerun.chunk.RrdReader.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter

from kit import CHILD_GUARD, READY_GUARD
from rerun.chunk import RrdReader

from mrta.agents.live_view import POSE_EVERY
from mrta.run.viz_live import LIVE_POSE_EVERY, LIVE_SERIES_STRIDE
from mrta.run.viz_processes import PSI

CLI = [sys.executable, "-m", "mrta.cli"]


def test_a_launch_recording_holds_every_process_entities(tmp_path):
    rrd = tmp_path / "launch.rrd"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    proc = subprocess.run(
        CLI
        + [
            "launch",
            "exp1",
            "--grace",
            "30",
            "--ready-timeout",  # the processes' imports and the learner's a-priori GPs, on a loaded host
            str(READY_GUARD),
            "--steps",
            "150",
            "--headless",
            "--agent-view",
            "--record",
            str(rrd),
            "--out",
            str(tmp_path / "out"),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=READY_GUARD + CHILD_GUARD,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    reader = RrdReader(str(rrd))
    rows = Counter()
    for chunk in reader.stream().to_chunks():
        rows[chunk.entity_path.lstrip("/")] += chunk.num_rows
    assert {(r.application_id) for r in reader.recordings()} == {"mrta"}
    assert len({r.recording_id for r in reader.recordings()}) == 1  # one recording, every process in it
    # the allocator, at the live view's rates
    assert rows["world/robots"] >= 150 // LIVE_POSE_EVERY and rows["energy/sum"] >= 150 // LIVE_SERIES_STRIDE
    every = 150 // POSE_EVERY - 1  # the live view's rate: a pose a second
    for rid in ("r1", "r2", "r3", "r4"):  # every robot process: its measured pose and applied input
        assert rows[f"world/agents/{rid}/pose"] >= every, sorted(rows)
        assert rows[f"processes/agent/{rid}/input"] >= every
    assert rows[PSI] >= 1  # the learner: every robot's Psi box, in one entity
    assert any(e.startswith("world/learner/field/") for e in rows)  # and the GP mean field
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["recording"] == str(rrd)
