"""`mrta bench loop`: a tiny real run end to end, plain and secured (the arithmetic: tests/mrta/test_bench_loop_analysis.py).

The real run (team4, 3 s measured) checks that every figure of the table is
finite, that the table and the target line are printed and the JSON written,
that each command was paired with the state its step used, and that no child
process outlives the bench. It asserts no timing figure: the machine is shared.
"""

from __future__ import annotations

import io
import json
import math

import pytest

from mrta.bench.loop import (
    run_bench,
)

TABLE_KEYS = ("rate_hz_per_robot_mean", "period_ms_p99", "latency_ms_p50", "latency_ms_p99", "miqp_ms_median")


def test_bench_loop_secure_runs_the_team_plain_and_secured(tmp_path, child_pids):
    import os

    before = set(child_pids(os.getpid()))
    out = io.StringIO()
    figures = run_bench(["team4"], duration=2.0, warmup=0.5, out=out, secure=True, schedules=("event",))
    text = out.getvalue()
    assert set(child_pids(os.getpid())) <= before, "a child process outlived the bench"
    (plain,), (tls,) = figures["teams"], figures["secure"]
    assert plain["secure"] is False and tls["secure"] is True and "teardown_problems" not in tls
    assert tls["robots_measured"] == 4 and tls["pairs"] >= 0.9 * tls["commands"] > 0  # the ACL let it all through
    assert "plain against secured" in text and "target: secured 4 robots" in text, text


def test_bench_loop_tiny_run_end_to_end(tmp_path, child_pids):
    import os

    before = set(child_pids(os.getpid()))
    out = io.StringIO()
    figures = run_bench(["team4"], duration=3.0, warmup=0.5, json_path=str(tmp_path / "loop.json"), out=out)
    text = out.getvalue()
    assert set(child_pids(os.getpid())) <= before, "a child process outlived the bench"
    assert [t["schedule"] for t in figures["teams"]] == ["free", "event"]  # the team with both schedules
    f = figures["teams"][0]
    assert all(0.0 <= t["late_frac"] <= 1.0 for t in figures["teams"])
    assert f["robots"] == f["robots_measured"] == 4 and "teardown_problems" not in f, f.get("teardown_problems")
    for key in TABLE_KEYS + ("age_ms_p50", "reaction_ms_p99", "step_compute_ms_p99"):
        assert math.isfinite(f[key]), (key, f[key])
    assert 0.0 < f["latency_ms_p50"] <= f["latency_ms_p99"]  # how small: the bench's PASS/MISS, not a test
    assert f["age_ms_p50"] > -1.0 and f["reaction_ms_p50"] > 0.0
    assert f["pairs"] >= 0.9 * f["commands"] > 0  # nearly every command paired with its state
    assert f["steps"] > 0  # it stepped (how many in 3 s: the rate the bench reports, not a test)
    cpu = f["cpu"]
    assert 0.0 < cpu["machine_busy_frac"] <= 1.0 and cpu["allocator_cores"] > 0.0
    header = text.splitlines()
    assert any(line.startswith("robots | schedule | rate Hz (target 30)") for line in header), text
    row = next(line for line in header if line.strip().startswith("4 |") and " free |" in line)
    assert f"{f['latency_ms_p99']:.1f}" in row and "cores" in row
    assert "target: 30 Hz held with p99 latency <= 5 ms at 16 robots: not measured" in text
    saved = json.loads((tmp_path / "loop.json").read_text())
    assert saved["teams"][0]["latency_ms_p99"] == pytest.approx(f["latency_ms_p99"])
    assert f["agent_states_heard_per_period_median"] >= 0.0  # team4's robots are too far apart to hear each other
