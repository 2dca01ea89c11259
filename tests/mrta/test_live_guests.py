"""The live Rerun view of a live mission (docs/missions.md): a robot that joins beyond the scenario and a task added
at run time are drawn from the step they appear in (the allocator's LiveView, recorded to a file and read back)."""

from __future__ import annotations

import pytest
from kit import scalars_by_step

from mrta.allocator.tasks import GoToGoal, TaskSet
from mrta.run import viz, viz_live
from mrta.run.live import LiveView

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402 (after the importorskip)


def _temporal(path) -> dict:
    """{entity path: temporal rows} of a recording file."""
    out: dict = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if not chunk.is_static:
            key = chunk.entity_path.lstrip("/")
            out[key] = out.get(key, 0) + chunk.num_rows
    return out


def _row(rid, kind, x, task, tids):
    return {"robot": rid, "kind": kind, "px": x, "py": 0.1, "theta": 0.0, "task": task, "energy": 0.01} | {
        f"s_{t}": 1.0 for t in tids
    }


def test_a_robot_that_joined_and_a_task_added_are_drawn_from_their_step(tmp_path, scenario):
    path = tmp_path / "live.rrd"
    view = LiveView(scenario, "live-guests", None, str(path), block=True)
    before = scenario.task_set()
    after = TaskSet([*before, GoToGoal("t5", (0.3, 0.0))])  # added at step 10
    tids = list(before.ids)
    n = 20
    for k in range(n):
        rows = [_row("a", "unicycle", 0.5, tids[0], tids), _row("q", "single_integrator", -0.5, tids[1], tids)]
        tasks = None
        if k >= 10:
            ids = [*tids, "t5"]
            tasks = after
            rows = [_row(r["robot"], r["kind"], r["px"], r["task"], ids) for r in rows]
            rows.append(_row("r9", "single_integrator", 0.2, "t5", ids))  # joined beyond the scenario
        view.log(k, 0.033 * k, rows, "optimal", tasks)
    view.close(30.0)
    ents = _temporal(path)
    energy = scalars_by_step(path, viz.LIVE_ENERGY)  # one line per robot: r9's from the step it joined
    assert {len(v) for k, v in energy.items() if k < 10} == {2} and {len(v) for k, v in energy.items() if k >= 10} == {
        3
    }
    held = scalars_by_step(path, viz.LIVE_HELD)  # the others' held tasks: q's and r9's (of the task added)
    assert all(len(v) == 2 for k, v in held.items() if k >= 10) and any(k >= 10 for k in held)
    assert ents[viz.ROBOTS] == len(range(0, n, viz_live.LIVE_POSE_EVERY))
