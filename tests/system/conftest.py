"""Fixtures of the system tests: a launch with scripted faults (docs/faults.md)."""
from __future__ import annotations

import json

import pytest


@pytest.fixture
def launch_faults(mrta_child, tmp_path):
    """launch_faults(faults_toml, steps, *extra, scenario="exp1", timeout=240) -> summary.json as a dict.

    `mrta launch SCENARIO --mode baseline --realtime --viewer none --steps N --faults FILE` (extra
    arguments last: `--mode robust` overrides); asserts it exits 0 without a traceback and prints
    its fault table. The figures are in summary["faults"], one dict per fault.
    """
    def run(faults: str, steps: int, *extra: str, scenario: str = "exp1", timeout: float = 240.0) -> dict:
        plan, out = tmp_path / "faults.toml", tmp_path / "out"
        plan.write_text(faults, encoding="utf-8")
        launch = mrta_child(["launch", scenario, "--mode", "baseline", "--realtime", "--viewer", "none", "--steps",
                             str(steps), "--out", str(out), "--faults", str(plan), *extra], "launch")
        rc = launch.proc.wait(timeout)
        launch.close()
        assert rc == 0 and "Traceback" not in launch.stderr, launch.stderr[-3000:]
        text = "".join(launch.out)
        print("\n" + text[text.find("faults ("):])
        return json.loads((out / "summary.json").read_text())

    return run
