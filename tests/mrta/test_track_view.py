"""A moving goal in the plots and the Rerun view: its path as a static line strip, its position per step."""

import numpy as np
import pytest

from mrta.config import parse_scenario
from mrta.run import viz, viz_live, viz_sinks, viz_trace
from mrta.run.arena_plot import plot_arena
from mrta.run.embedded import run_embedded

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)


@pytest.fixture(scope="module")
def run():
    sc = parse_scenario(
        {
            "name": "tiny_track",
            "duration": 1.0,
            "robots": [
                {"id": "a", "kind": "unicycle", "x": 0.6, "y": 0.0, "theta": 1.5708},
                {"id": "q", "kind": "single_integrator", "x": -1.0, "y": -0.6},
            ],
            "tasks": [
                {
                    "id": "loop",
                    "kind": "track",
                    "waypoints": [[0.3, -0.3], [0.3, 0.3], [-0.3, 0.3]],
                    "speed": 0.05,
                    "pi_star": 0.5,
                },
                {"id": "g", "goal": [-1.2, -0.7], "pi_star": 0.5},
            ],
        }
    )
    return sc, run_embedded(sc, mode="baseline")


def _entities(path):
    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        e = out.setdefault(chunk.entity_path.lstrip("/"), {"static": 0, "temporal": 0})
        e["static" if chunk.is_static else "temporal"] += chunk.num_rows
    return out


def test_recording_has_the_path_and_the_goal_per_step(run, tmp_path):
    sc, res = run
    path = viz_trace.write_trace_recording(sc, res.trace.arrays(), tmp_path / "r.rrd")
    ents = _entities(path)
    assert ents[viz.TASK_PATHS]["static"] >= 1
    assert ents[viz.MOVING_TASKS]["temporal"] == sc.steps  # one position per step
    assert ents[viz.TASKS]["static"] >= 1  # the fixed goal


def test_live_logging_moves_the_goal(run, tmp_path):
    sc, res = run
    rec = viz_sinks.open_recording(save_path=tmp_path / "live.rrd", scenario=sc)
    viz.log_static(rec, sc)
    tasks = sc.task_set()
    rows = res.trace.rows
    for k in range(5):
        step = [r for r in rows if r["step"] == k]
        viz_live.log_step(
            rec,
            k,
            step[0]["t"],
            [r["robot"] for r in step],
            [r["kind"] for r in step],
            [r["px"] for r in step],
            [r["py"] for r in step],
            [r["theta"] for r in step],
            [r["task"] for r in step],
            [r["energy"] for r in step],
            [[r[f"s_{t}"] for t in sc.task_ids] for r in step],
            tasks,
            "optimal",
        )
    viz_sinks.close_recording(rec)
    assert _entities(tmp_path / "live.rrd")[viz.MOVING_TASKS]["temporal"] == len(range(0, 5, viz_live.LIVE_POSE_EVERY))


def test_arena_plot_draws_the_moving_goal(run, tmp_path):
    sc, res = run
    path = plot_arena(sc, res.trace.arrays(), tmp_path / "arena.png")
    assert path.stat().st_size > 10000
    task = sc.tasks[0].task
    assert task.path().shape == (4, 2) and np.allclose(task.path()[0], task.path()[-1])  # closed
