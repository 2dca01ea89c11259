"""Online learning, the paper's future work: exp1, robust, the GPs learned from NO data while the team works.

`mrta run exp1 --online` (embedded) learns each robot's GPs from the states the
team produces, on a step schedule: the state of step k carries the sample of the
interval k-1 -> k, and a refit started at step k is used from step k + d
([learner] refit_delay, 3 steps). Nothing depends on the machine's speed, so the
run is deterministic: two runs are identical, and lock-step `mrta launch --online`
(the learner process follows the same schedule, its answers waiting for a due fit)
writes the same trace, max difference 0. Compared with the baseline (no
disturbance model, embedded); the a-priori figures are in test_experiments.py.

Measured (this schedule, seed 0): final energy sum 3.6e-5, below 1e-3 from ~100 s;
r1 holds t1 over the whole last 30 s with s = 1.0; r1's specialization never falls
to ~0 (baseline: 3 episodes, the last at 61 s). The schedule matters (issue 11):
with d = 1, 5, 10, 20, 33 steps the final sum is 2e-5 .. 1e-4, but r1 falls once at
~38 s for most d (its GPs have not seen the slope yet when it enters it), the
allocation flips at the control rate between near-tied assignments for tens of
seconds (d = 5: 585 task changes of r1 between 27 and 87 s; d = 3: 10), and with
d = 20 r1 ends on another task with s = 0.28. The claims below hold with margins
for d = 3; the flipping is what `[miqp] switch_cost` removes.

The real-time online run (background refits on a timer, `mrta launch --realtime
--online`) is not deterministic: its figures are a benchmark (`mrta bench online`),
not a test.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mrta.config import load_scenario
from mrta.run.embedded import run_embedded

# The thresholds (mrta.run.summary, shared with `mrta bench online`): final energy sum < ONLINE_DONE (1e-3)
# and BASELINE_FACTOR (100x) below the baseline's; r1 holds its task over the last FOCUS_TAIL_S (30 s) with
# s > FOCUS_TAIL_FLOOR (0.5); r1's s falls to ~0 in at most MAX_FALLS (2) episodes, all before LEARNED_BY_S (60 s).
from mrta.run.summary import (
    BASELINE_FACTOR,
    FOCUS_TAIL_FLOOR,
    FOCUS_TAIL_S,
    LEARNED_BY_S,
    MAX_FALLS,
    ONLINE_DONE,
    fall_episodes,
    zero_hits,
)
from mrta.run.trace import energy_sum_series, load_trace, own_task_specialization, robot_series

PREFIX_STEPS = 900  # a second, shorter run equals the first one's first steps (27 s: refits, first slope crossing)
LOCKSTEP_STEPS = 400  # lock-step launch vs embedded (13 s: ~6 refits per robot, optimising ones among them)


@pytest.fixture(scope="module")
def online_run(tmp_path_factory, child_env):
    """`mrta run exp1 --online`, started (not awaited): the baseline runs in this process meanwhile (two cores;
    both runs are deterministic, so side by side changes nothing but the wall time)."""
    out = tmp_path_factory.mktemp("online")
    with open(out / "stderr.txt", "w") as err:  # a file: a full pipe would stall the run
        proc = subprocess.Popen(
            [sys.executable, "-m", "mrta.cli", "run", "exp1", "--online", "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=child_env,
        )
    yield proc, out
    if proc.poll() is None:
        proc.kill()
        proc.wait()


@pytest.fixture(scope="module")
def online(online_run, baseline, prefix):
    """The online run's trace and summary (the in-process prefix run first, while it runs)."""
    proc, out = online_run
    assert proc.wait(timeout=900) == 0, (out / "stderr.txt").read_text()[-4000:]
    return {"data": load_trace(out / "trace.csv"), "summary": json.loads((out / "summary.json").read_text())}


@pytest.fixture(scope="module")
def baseline(online_run, paper_runs):
    """exp1's baseline trace: test_experiments.py's run (tests/system/conftest.py), made once per session."""
    return paper_runs["exp1", "baseline"][0]


@pytest.fixture(scope="module")
def prefix(online_run):
    """A second online run, in this process, of the first PREFIX_STEPS steps."""
    return run_embedded(_short(PREFIX_STEPS), "robust", 0, online=True).trace.arrays()


def _short(steps: int):
    sc = load_scenario("exp1")
    return replace(sc, duration=steps * sc.dt)


def max_difference(got: dict, ref: dict, rows: int | None = None) -> float:
    """The largest difference between two traces over their first `rows` rows (text columns must be equal)."""
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        a, b = got[col][:rows], v[:rows]
        assert len(a) == len(b), (col, len(a), len(b))
        if v.dtype.kind in "fi":
            worst = max(worst, float(np.max(np.abs(a.astype(float) - b.astype(float)))))
        else:
            assert np.array_equal(a, b), col
    return worst


def test_the_learner_learned_every_robots_disturbance_online(online):
    s = online["summary"]
    learning = s["online_learning"]
    assert learning["share"] == "robot" and learning["refit_delay"] == 3
    assert learning["fit_errors"] == 0 and learning["late"] == 0
    for rid in s["robots"]:
        m = learning["models"][rid]
        assert m["version"] >= 4 and m["samples"] > 20, (rid, m)  # refit from the stream, from nothing
    assert s["steps"] == 3636 and s["mode"] == "robust"
    assert s["safety"]["collisions"] == 0 and not s["nan_in_trace"]


def test_focus_robot_ends_on_its_task_and_falls_only_while_learning(online, baseline):
    data = online["data"]
    rs = robot_series(data, "r1")
    tail = rs["t"] >= rs["t"][-1] - FOCUS_TAIL_S
    assert np.all(rs["task"][tail] == rs["task"][0]), sorted(set(rs["task"][tail]))
    _, s = own_task_specialization(data, "r1")
    assert np.nanmin(s[tail]) > FOCUS_TAIL_FLOOR, np.nanmin(s[tail])
    falls = fall_episodes(zero_hits(data, "r1"))
    assert len(falls) <= MAX_FALLS, falls
    assert all(ep[-1] < LEARNED_BY_S for ep in falls), falls
    assert len(fall_episodes(zero_hits(baseline, "r1"))) > MAX_FALLS  # the claim separates the two modes


def test_online_run_completes_its_tasks_far_below_the_baseline(online, baseline):
    _, e = energy_sum_series(online["data"])
    _, eb = energy_sum_series(baseline)
    assert e[-1] < ONLINE_DONE, f"final energy sum {e[-1]:.3g}"
    assert e[-1] * BASELINE_FACTOR < eb[-1], (e[-1], eb[-1])
    below = online["summary"]["energy_sum"]["stays_below_threshold_from_s"]
    assert below is not None and below < online["summary"]["duration_s"]  # below 1e-3 and stays there


def test_two_embedded_online_runs_are_identical(online, prefix):
    """A second run (in this process, shorter) repeats the first one's steps exactly: the schedule is causal."""
    again = prefix
    rows = len(again["step"])
    assert rows == PREFIX_STEPS * 4
    assert max_difference(online["data"], again, rows) == 0.0


@pytest.mark.parametrize("share", ["robot", "kind"])
def test_lockstep_online_launch_equals_the_embedded_online_run(tmp_path, child_env, share, grace):
    """Per kind, the four robots feed one model: the samples of a step go in in robot order on both sides."""
    scenario = "exp1"
    if share == "kind":
        text = Path(load_scenario("exp1").source).read_text(encoding="utf-8")
        assert "[learner]\n" in text
        scenario = str(tmp_path / "exp1_kind.toml")
        Path(scenario).write_text(text.replace("[learner]\n", '[learner]\nshare = "kind"\n'), encoding="utf-8")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrta.cli",
            "launch",
            scenario,
            "--online",
            "--grace",
            str(grace),
            "--viewer",
            "none",
            "--steps",
            str(LOCKSTEP_STEPS),
            "--out",
            str(tmp_path / "out"),
            "-v",
        ],
        capture_output=True,
        text=True,
        env=child_env,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    (line,) = [ln for ln in proc.stderr.splitlines() if "learner: INFO stats {" in ln]
    stats = json.loads(line.split(" stats ", 1)[1])
    assert stats["schedule"]["late"] == 0 and stats["errors"] == 0, stats
    assert all(r["model_version"] >= 3 for r in stats["robots"].values()), stats["robots"]  # it learned
    sc = _short(LOCKSTEP_STEPS)
    ref = run_embedded(replace(sc, learner=replace(sc.learner, share=share)), "robust", 0, online=True)
    assert list(ref.learner["models"]) == (sc.robot_ids if share == "robot" else ["unicycle"])
    got = load_trace(tmp_path / "out" / "trace.csv")
    assert max_difference(got, ref.trace.arrays()) == 0.0
    ev = json.loads((tmp_path / "out" / "summary.json").read_text())["allocator_events"]
    assert ev["psi_timeouts"] == 0 and ev["psi_nominal"] == 0 and ev["psi_last_used"] == 0, ev
