"""mrta.run.plots: every figure is written, non-trivial, and matplotlib's global state is left alone."""

from __future__ import annotations

import struct
import sys

import numpy as np
import pytest

from mrta.run import plots
from mrta.run.trace import Trace, load_trace

STEPS = 200
DT = 0.033


def synthetic_trace(sc, swap: bool = True) -> Trace:
    """2 robots go left; with swap, they trade tasks half way (a's s for t1 has decayed to 0 by then)."""
    goals = {t.id: np.array(t.task.goal) for t in sc.tasks}
    tr = Trace(sc.task_ids)
    pos = {r.id: np.array([r.x, r.y]) for r in sc.robots}
    for k in range(STEPS):
        late = swap and k >= STEPS // 2
        held = {"a": "t2" if late else "t1", "q": "t1" if late else "t2"}
        for r in sc.robots:
            g = goals[held[r.id]]
            v = np.clip(0.8 * (g - pos[r.id]), -0.3, 0.3)
            pos[r.id] = pos[r.id] + v * DT
            s1 = max(0.0, 1.0 - k / (STEPS // 2)) if (r.id == "a" and not late and swap) else 1.0
            tr.add(
                {
                    "step": k,
                    "t": k * DT,
                    "robot": r.id,
                    "kind": r.kind,
                    "x": float(pos[r.id][0]),
                    "y": float(pos[r.id][1]),
                    "theta": float(np.arctan2(v[1], v[0])) if r.kind == "unicycle" else 0.0,
                    "px": float(pos[r.id][0]),
                    "py": float(pos[r.id][1]),
                    "task": held[r.id],
                    "energy": float(np.sum((pos[r.id] - g) ** 2)),
                    "u1": float(v[0]),
                    "u2": float(v[1]),
                    "wx": float(v[0]),
                    "wy": float(v[1]),
                    "solver": "optimal",
                    "s_t1": s1,
                    "s_t2": 1.0,
                }
            )
    return tr


def png_size(path) -> tuple:
    head = open(path, "rb").read(24)
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def assert_png(path, min_w=600, min_h=300, min_bytes=10_000):
    assert path.exists(), path
    assert path.stat().st_size > min_bytes, f"{path.name}: only {path.stat().st_size} bytes"
    w, h = png_size(path)
    assert w >= min_w and h >= min_h, f"{path.name}: {w}x{h}"


@pytest.fixture(scope="module")
def runs(scenario):
    return {
        "robust": synthetic_trace(scenario, swap=False).arrays(),
        "baseline": synthetic_trace(scenario, swap=True).arrays(),
    }


def _pyplot_figs():
    if "matplotlib.pyplot" in sys.modules:
        return list(sys.modules["matplotlib.pyplot"].get_fignums())
    return []


def test_plot_run_writes_three_pngs(tmp_path, scenario, runs):
    before = _pyplot_figs()
    paths = plots.plot_run(scenario, runs["baseline"], tmp_path / "run", "baseline")
    assert [p.name for p in paths] == ["arena.png", "energy.png", "specialization.png"]
    for p in paths:
        assert_png(p)
    assert _pyplot_figs() == before  # no pyplot figures left behind


def test_plot_comparison_writes_three_pngs(tmp_path, scenario, runs):
    paths = plots.plot_comparison(scenario, runs, tmp_path)
    assert [p.name for p in paths] == ["energy_comparison.png", "specialization_comparison.png", "arena_comparison.png"]
    for p in paths:
        assert_png(p)
    w_cmp, _ = png_size(tmp_path / "arena_comparison.png")
    w_one, _ = png_size(plots.plot_arena(scenario, runs["robust"], tmp_path / "one.png"))
    assert w_cmp > 1.3 * w_one  # side by side


def test_energy_with_threshold_and_linear_axis(tmp_path, runs):
    assert_png(plots.plot_energy(runs, tmp_path / "e_log.png", threshold=1e-3))
    assert_png(plots.plot_energy(runs, tmp_path / "e_lin.png", log=False, title="linear"))


def test_plots_from_a_trace_file(tmp_path, scenario):
    synthetic_trace(scenario).write(tmp_path / "trace.csv")
    data = load_trace(tmp_path / "trace.csv")
    for p in plots.plot_run(scenario, data, tmp_path / "csv", "baseline"):
        assert_png(p)


def test_task_colors_are_stable_and_named_colours_win():
    a = plots.task_colors(["t1", "t2", "t3"])
    assert a == plots.task_colors(["t1", "t2", "t3"])
    assert len(set(a.values())) == 3
    named = plots.task_colors(["orange", "blue"])
    assert named == {"orange": plots.NAMED_COLORS["orange"], "blue": plots.NAMED_COLORS["blue"]}
    assert plots.REGION_COLOR not in a.values() and plots.NO_TASK_COLOR not in a.values()


def test_held_intervals():
    tasks = np.array(["t1", "t1", "t2", "t2", "t2", "", "t1"], dtype=object)
    assert plots.held_intervals(tasks) == [(0, 2, "t1"), (2, 5, "t2"), (5, 6, ""), (6, 7, "t1")]
    assert plots.held_intervals(np.array([], dtype=object)) == []


def test_task_strips_show_who_takes_the_focus_robots_task_over(runs):
    """The swap run: q takes a's task t1 half way; its strip is drawn under a's, and per run."""
    rows = plots.strip_rows(runs, "a")
    assert rows == [("robust", "a"), ("baseline", "a"), ("baseline", "q")]  # robust: nobody holds a's t1


def test_task_strips_are_capped_per_run(scenario):
    tr = Trace(scenario.task_ids)
    for k in range(3):
        for i in range(12):  # 12 robots, all holding t1 at some step
            tr.add(
                {
                    "step": k,
                    "t": k * DT,
                    "robot": f"r{i}",
                    "kind": "unicycle",
                    "x": 0.0,
                    "y": 0.0,
                    "theta": 0.0,
                    "px": 0.0,
                    "py": 0.0,
                    "task": "t1",
                    "energy": 0.0,
                    "u1": 0.0,
                    "u2": 0.0,
                    "wx": 0.0,
                    "wy": 0.0,
                    "solver": "optimal",
                    "s_t1": 1.0,
                    "s_t2": 1.0,
                }
            )
    rows = plots.strip_rows({"run": tr.arrays()}, "r0")
    assert len(rows) == plots.MAX_STRIPS and rows[0] == ("run", "r0")
