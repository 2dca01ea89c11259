"""Fixtures of the system tests: a launch with scripted faults (docs/faults.md), the difference of two traces."""
from __future__ import annotations

import json

import pytest


@pytest.fixture
def launch_faults(mrta_child, tmp_path, grace):
    """launch_faults(faults_toml, steps, *extra, scenario="exp1", timeout=240) -> summary.json as a dict.

    `mrta launch SCENARIO --mode baseline --realtime --viewer none --steps N --faults FILE` (extra
    arguments last: `--mode robust` overrides); asserts it exits 0 without a traceback and prints
    its fault table. The figures are in summary["faults"], one dict per fault.
    """
    def run(faults: str, steps: int, *extra: str, scenario: str = "exp1", timeout: float = 240.0) -> dict:
        plan, out = tmp_path / "faults.toml", tmp_path / "out"
        plan.write_text(faults, encoding="utf-8")
        launch = mrta_child(["launch", scenario, "--mode", "baseline", "--realtime", "--viewer", "none", "--steps",
                             str(steps), "--out", str(out), "--faults", str(plan), "--grace", str(grace), *extra],
                             "launch")
        rc = launch.proc.wait(timeout)
        launch.close()
        assert rc == 0 and "Traceback" not in launch.stderr, launch.stderr[-3000:]
        text = "".join(launch.out)
        print("\n" + text[text.find("faults ("):])
        return json.loads((out / "summary.json").read_text())

    return run


def _max_trace_diff(got: dict, ref: dict) -> float:
    """The largest difference over every numeric column of two traces (text columns must be equal)."""
    import numpy as np

    assert len(got["step"]) == len(ref["step"])
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        if v.dtype == object:
            assert np.array_equal(v, got[col]), col
        elif len(v):
            worst = max(worst, float(np.max(np.abs(v.astype(float) - got[col].astype(float)))))
    return worst


@pytest.fixture(scope="session")
def max_trace_diff():
    """max_trace_diff(got, ref) -> the largest numeric difference of two loaded traces; text columns equal."""
    return _max_trace_diff
