"""`mrta ros2-team`'s markers of a live mission (docs/missions.md): tasks added at run time drawn, a cancelled or
done one deleted, a robot that joined beyond the scenario labelled and linked to its task. The message classes only
(no ROS 2 graph): skipped where they are not installed."""

from __future__ import annotations

import pytest

markers_msgs = pytest.importorskip("visualization_msgs.msg")
pytest.importorskip("geometry_msgs.msg")

from mrta.agents.ros2_team import team_markers  # noqa: E402


def test_markers_follow_the_task_list_and_the_robots_that_joined():
    Marker = markers_msgs.Marker
    tasks = [("t1", (1.0, 0.5), True), ("t2", (-1.0, 0.5), False), ("t5", (0.3, 0.0), True)]  # t2 cancelled
    robots = ["r1", "r2", "r9"]  # r9: joined beyond the scenario
    top = {"r1": "t1", "r2": "t2", "r9": "t5"}  # r2 still says t2 (an allocation from before the cancel)
    positions = {"r1": (0.0, 0.0), "r2": (0.5, 0.5), "r9": (0.2, -0.1)}
    got = {(m.ns, m.id): m for m in team_markers(tasks, robots, top, positions, None).markers}
    assert got[("goals", 2)].action == Marker.ADD and got[("goal_labels", 2)].text == "t5"
    assert (got[("goals", 2)].pose.position.x, got[("goals", 2)].pose.position.y) == (0.3, 0.0)
    assert got[("goals", 1)].action == got[("goal_labels", 1)].action == Marker.DELETE
    r9 = got[("robots", 2)]
    assert r9.action == Marker.ADD and r9.text == "r9: t5"
    assert [(p.x, p.y) for p in got[("assignment", 2)].points] == [(0.2, -0.1), (0.3, 0.0)]
    assert got[("robots", 1)].text == "r2: t2" and got[("assignment", 1)].action == Marker.DELETE  # no line to it
    assert team_markers(tasks, ["r1", "r3"], top, positions, None).markers[-2].action == Marker.DELETE  # r3 unheard
    assert len(got) == 2 * len(tasks) + 2 * len(robots)
