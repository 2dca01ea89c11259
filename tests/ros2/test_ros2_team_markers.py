"""`mrta ros2-team`: the team's allocation and goals as ROS 2 messages (RViz), from the zenoh topics.

A router and the bridge (mrta.agents.ros2_team.main on a thread) in this process; the test publishes an
Allocation and robot states over zenoh and reads the MarkerArray and PoseArray back with rclpy.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh

from mrta.agents.ros2_team import main as team_main
from mrta.config import load_scenario
from mrta.wire import Allocation, Keys, RobotState, encode
from mrta.wire.session import loopback_endpoint, open_router, zenoh_config

SC = load_scenario("exp1")


def test_markers_show_goals_robots_and_their_assignment(ros_domain):
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from visualization_msgs.msg import Marker, MarkerArray

    ep = loopback_endpoint()
    got: dict = {}
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_domain)
    node = rclpy.create_node("rviz_stand_in", context=ctx)
    node.create_subscription(MarkerArray, "/mrta/default/markers", lambda m: got.__setitem__("markers", m), 1)
    node.create_subscription(PoseArray, "/mrta/default/goals", lambda m: got.__setitem__("goals", m), 1)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    stop = threading.Event()
    ready = threading.Event()
    with open_router(ep):
        bridge = threading.Thread(
            target=team_main,
            args=(zenoh_config("client", [ep]), SC),
            kwargs=dict(rate=20.0, stop=stop, ready=lambda _: ready.set()),
            daemon=True,
        )
        bridge.start()
        assert ready.wait(30)  # hang guards (30 s): ms quiet, seconds at load; never a speed bound
        keys = Keys("default")
        with zenoh.open(zenoh_config("client", [ep])) as s:
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                s.put(
                    keys.allocation,
                    encode(Allocation(-1, 1.0, SC.robot_ids, SC.task_ids, ["t2", "t1", "", "t4"], "optimal", 1.0)),
                )
                s.put(
                    keys.state("r1"),
                    encode(RobotState("r1", -1, 1, 1.0, "unicycle", [0.5, 0.5, 0.0], [0.0] * 3, [0.0, 0.0])),
                )
                s.put(keys.state("r1"), b"\x00garbage")  # counted and dropped, never drawn
                m = got.get("markers")
                if m is not None and any(k.ns == "robots" and k.action == Marker.ADD for k in m.markers):
                    break
                time.sleep(0.05)
        stop.set()
        bridge.join(5)
    ex.shutdown()
    node.destroy_node()
    ctx.try_shutdown()
    markers = {(k.ns, k.id): k for k in got["markers"].markers}
    goals = SC.task_set().marker_points(0.0)
    for j, tid in enumerate(SC.task_ids):  # every goal, where the scenario puts it, labelled
        g = markers[("goals", j)]
        assert (g.pose.position.x, g.pose.position.y) == tuple(goals[j])
        assert markers[("goal_labels", j)].text == tid
    r1 = markers[("robots", 0)]
    assert r1.action == Marker.ADD and r1.text == "r1: t2" and (r1.pose.position.x, r1.pose.position.y) == (0.5, 0.5)
    line = markers[("assignment", 0)]  # r1 -> t2's goal, in t2's colour
    assert [(p.x, p.y) for p in line.points] == [(0.5, 0.5), tuple(goals[1])]
    assert np.allclose(
        [line.color.r, line.color.g, line.color.b],
        [markers[("goals", 1)].color.r, markers[("goals", 1)].color.g, markers[("goals", 1)].color.b],
    )
    assert markers[("robots", 1)].action == Marker.DELETE  # r2: no state heard: not drawn
    assert [(p.position.x, p.position.y) for p in got["goals"].poses] == [tuple(g) for g in goals]
