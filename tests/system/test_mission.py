"""Live missions from the outside (docs/missions.md): a scenario's timeline gives the same trace embedded and in a
lock-step launch; `mrta task` against a running real-time team."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from mrta.config import load_scenario
from mrta.config.scenario import SCENARIO_DIR
from mrta.run.embedded import run_embedded
from mrta.run.trace import load_trace

CLI = [sys.executable, "-m", "mrta.cli"]
STEPS = 240  # 7.9 s: the events retimed to fall inside it


def short_mission(tmp_path, steps: int = STEPS):
    """mission.toml with its events at 2, 4 and 6 s and the run `steps` long: a file the processes read too."""
    text = (SCENARIO_DIR / "mission.toml").read_text(encoding="utf-8")
    for old, new in (("at = 20.0", "at = 2.0"), ("at = 40.0", "at = 4.0"), ("at = 60.0", "at = 6.0")):
        assert old in text
        text = text.replace(old, new)
    text = text.replace("duration = 90.0", f"duration = {steps * 0.033!r}")
    path = tmp_path / "mission_short.toml"
    path.write_text(text, encoding="utf-8")
    return path


def same_trace(got: dict, ref: dict) -> float:
    """Every column equal (text) or its largest difference (numbers; nan where both are nan: an inactive task)."""
    assert len(got["step"]) == len(ref["step"]) and got["_tasks"] == ref["_tasks"]
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        if v.dtype == object:
            assert np.array_equal(v, got[col]), col
            continue
        a, b = v.astype(float), got[col].astype(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), col
        if len(a) and not np.all(np.isnan(a)):
            worst = max(worst, float(np.nanmax(np.abs(a - b))))
    return worst


@pytest.mark.system
@pytest.mark.parametrize("mode", ["robust", "baseline"])
def test_lockstep_launch_applies_the_timeline_at_the_embedded_runs_steps(tmp_path, mode, child_env):
    path = short_mission(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.run(
        CLI + ["launch", str(path), "--mode", mode, "--viewer", "none", "--out", str(out), "--grace", "30"],
        capture_output=True,
        text=True,
        env=child_env,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "exited with status" not in proc.stderr and "r4 left the team" in proc.stderr, proc.stderr[-3000:]
    sc = load_scenario(str(path))
    ref = run_embedded(sc, mode, 0).trace.arrays()
    got = load_trace(out / "trace.csv")
    assert same_trace(got, ref) == 0.0
    dt = sc.dt
    k_add, k_cancel, k_remove = (int(np.ceil(at / dt - 1e-9)) for at in (2.0, 4.0, 6.0))
    steps, robots, task = got["step"], got["robot"], got["task"]
    assert np.all(np.isnan(got["s_t5"][steps < k_add])) and not np.any(np.isnan(got["s_t5"][steps >= k_add]))
    assert "t5" in set(task[steps >= k_add]) and "t2" not in set(task[steps >= k_cancel])
    assert "r4" not in set(robots[steps >= k_remove]) and "r4" in set(robots[steps == k_remove - 1])
