"""Fixtures of the system tests: the paper's two experiments, a launch with scripted faults (docs/faults.md), the
difference of two traces."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from mrta.run.trace import load_trace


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
        launch = mrta_child(
            [
                "launch",
                scenario,
                "--mode",
                "baseline",
                "--realtime",
                "--viewer",
                "none",
                "--steps",
                str(steps),
                "--out",
                str(out),
                "--faults",
                str(plan),
                "--grace",
                str(grace),
                *extra,
            ],
            "launch",
        )
        rc = launch.proc.wait(timeout)
        launch.close()
        assert rc == 0 and "Traceback" not in launch.stderr, launch.stderr[-3000:]
        text = "".join(launch.out)
        print("\n" + text[text.find("faults (") :])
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


@pytest.fixture(scope="session")
def paper_runs(tmp_path_factory):
    """`mrta run exp1|exp2 --mode both`, once per session: {(exp, mode): (trace, summary, dir), (exp, "dir"): dir}.

    Both experiments at once (one process each: two cores; the runs are deterministic, so running them
    side by side changes nothing but the wall time)."""
    out = tmp_path_factory.mktemp("experiments")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    result = {}
    procs = {}
    for exp in ("exp1", "exp2"):  # output to files: a full pipe would stall a run
        with open(out / f"{exp}.out", "w") as fo, open(out / f"{exp}.err", "w") as fe:
            procs[exp] = subprocess.Popen(
                [sys.executable, "-m", "mrta.cli", "run", exp, "--mode", "both", "--out", str(out / exp)],
                stdout=fo,
                stderr=fe,
                env=env,
            )
    try:
        for p in procs.values():
            p.wait(timeout=1200)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    for exp, p in procs.items():
        stdout, stderr = ((out / f"{exp}.{k}").read_text() for k in ("out", "err"))
        assert p.returncode == 0, stderr[-3000:]
        assert "E_sum final" in stdout  # the summary table
        for mode in ("robust", "baseline"):
            d = out / exp / mode
            result[exp, mode] = (load_trace(d / "trace.csv"), json.loads((d / "summary.json").read_text()), d)
        result[exp, "dir"] = out / exp
    return result
