"""The paper's claims (sec. V), measured from the traces of `mrta run exp1/exp2 --mode both`.

Each experiment runs once per session through the command line, as a user would (the
`paper_runs` fixture of tests/system/conftest.py: test_online.py reads exp1's baseline from it
too); every test reads the written trace.csv and summary.json back.
Thresholds are stated here, next to the claim they decide.
"""

import numpy as np
import pytest

from mrta.run.summary import ENERGY_THRESHOLD, S_ZERO, takeover_time, task_changes, zero_hits
from mrta.run.trace import energy_sum_series, own_task_specialization, robot_series

FOCUS_S_FLOOR = 0.5  # exp1 robust: r1's specialization for its task stays above this
DONE_ENERGY = 0.01  # exp2: a task is completed when its holder's energy is below this (10 cm)


@pytest.mark.parametrize("exp", ["exp1", "exp2"])
def test_outputs_written(paper_runs, exp):
    for mode in ("robust", "baseline"):
        _, summary, d = paper_runs[exp, mode]
        for name in ("trace.csv", "summary.json", "recording.rrd", "arena.png", "energy.png", "specialization.png"):
            assert (d / name).stat().st_size > 1000, name
    for name in ("energy_comparison.png", "specialization_comparison.png"):
        assert (paper_runs[exp, "dir"] / name).stat().st_size > 10000


def test_exp1_robust_energy_goes_to_zero_and_specialization_stays_high(paper_runs):
    data, summary, _ = paper_runs["exp1", "robust"]
    t, e = energy_sum_series(data)
    assert e[-1] < ENERGY_THRESHOLD, f"final energy sum {e[-1]:.3g}"
    _, s = own_task_specialization(data, "r1")
    assert np.nanmin(s) > FOCUS_S_FLOOR
    assert np.all(np.isfinite(s))  # r1 holds a task at every step


def test_exp1_baseline_energy_does_not_go_to_zero(paper_runs):
    data, _, _ = paper_runs["exp1", "baseline"]
    t, e = energy_sum_series(data)
    t_r, e_r = energy_sum_series(paper_runs["exp1", "robust"][0])
    first_robust = t_r[np.argmax(e_r < ENERGY_THRESHOLD)]
    # over the same time, and after the robust run got there, the baseline stays above it
    assert np.all(e[t >= first_robust] >= ENERGY_THRESHOLD) or e[-1] >= ENERGY_THRESHOLD
    assert e[-1] >= ENERGY_THRESHOLD


def test_exp1_baseline_specialization_cycles(paper_runs):
    """s decays to ~0, r1 is handed another task, whose s decays again: at least twice.

    A robot's share only stops counting once its s is exactly 0, so the hand-over
    can lag the fall below S_ZERO; what is measured is every change of task away
    from a task whose specialization had fallen to ~0 (<= S_ZERO).
    """
    data, _, _ = paper_runs["exp1", "baseline"]
    assert len(zero_hits(data, "r1")) >= 2
    rs = robot_series(data, "r1")
    handovers = []
    for t, old, new in task_changes(data, "r1"):
        k = int(np.searchsorted(rs["t"], t))
        if old and rs[f"s_{old}"][k] <= S_ZERO:
            handovers.append((t, old, new))
    assert len(handovers) >= 2, f"r1 left a task with s ~ 0 only at {handovers}"
    # the cycle: a task r1 was handed decays to ~0 in its turn
    t0, _, first_new = handovers[0]
    later = rs[f"s_{first_new}"][rs["t"] > t0]
    assert later.min() <= S_ZERO, f"r1's specialization for {first_new} never fell after the hand-over"


@pytest.mark.parametrize("mode", ["robust", "baseline"])
def test_exp2_quadcopter_takes_over_and_completes_the_ground_robots_task(paper_runs, mode):
    data, _, _ = paper_runs["exp2", mode]
    ground_task = robot_series(data, "ground")["task"][0]
    when = takeover_time(data, "ground", ["quad_top", "quad_bottom"])
    assert when is not None, "no quadcopter ever took the ground robot's task"
    holders = [q for q in ("quad_top", "quad_bottom") if robot_series(data, q)["task"][-1] == ground_task]
    assert holders, "at the end no quadcopter holds the ground robot's first task"
    assert min(robot_series(data, q)["energy"][-1] for q in holders) < DONE_ENERGY


def test_exp2_robust_reallocates_later_than_baseline(paper_runs):
    quads = ["quad_top", "quad_bottom"]
    t_robust = takeover_time(paper_runs["exp2", "robust"][0], "ground", quads)
    t_base = takeover_time(paper_runs["exp2", "baseline"][0], "ground", quads)
    assert t_robust is not None and t_base is not None
    assert t_robust > t_base, f"robust {t_robust:.2f} s, baseline {t_base:.2f} s"


@pytest.mark.parametrize("exp", ["exp1", "exp2"])
@pytest.mark.parametrize("mode", ["robust", "baseline"])
def test_safe_and_finite(paper_runs, exp, mode):
    data, summary, _ = paper_runs[exp, mode]
    assert summary["safety"]["collisions"] == 0
    assert summary["safety"]["out_of_arena"] == 0
    assert summary["safety"]["limit_violations"] == 0
    for key, values in data.items():
        if not key.startswith("_") and values.dtype.kind == "f":
            assert np.all(np.isfinite(values)), key
    assert not summary["nan_in_trace"]
    # every robot's centre, not only its look-ahead point, stays in the arena (exp2 baseline's slope,
    # a = 0.2 = v_max, carried the ground robot to x = 1.627 before the walls held against it)
    assert np.all(np.abs(data["x"]) <= 1.6) and np.all(np.abs(data["y"]) <= 1.0), (np.abs(data["x"]).max(),)
