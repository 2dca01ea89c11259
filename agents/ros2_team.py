"""`mrta ros2-team`: the team's allocation and goals for ROS 2 tools (RViz), from the team's zenoh topics.

    mrta ros2-team --scenario exp1 [--rate HZ] --connect tcp/HOST:7447

Subscribes to the allocation and every robot's state (read only) and publishes, at `--rate` (5 Hz):
- `/mrta/<team>/markers`, visualization_msgs/MarkerArray in frame `--frame` (default "map", the arena
  frame): a sphere per task goal with its id, a label per robot with its task, and a line from each
  robot to its task's goal, coloured by task (the plots' and the Rerun view's colours);
- `/mrta/<team>/goals`, geometry_msgs/PoseArray: the task goals in scenario order (a moving goal where it
  is, on this process's clock since it started).
Malformed messages are counted and dropped (mrta.wire.DropCounter), as in every mrta process.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

log = logging.getLogger("mrta.ros2_team")

RATE = 5.0  # Hz


def team_markers(scenario, goals, top: dict, positions: dict, stamp, frame: str = "map"):
    """MarkerArray for the goals (M, 2), the allocation {robot: task id or ""} and robot positions {robot: (x, y)}."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    from mrta.run.plot_style import NO_TASK_COLOR, hex_to_rgb, task_colors

    colors = task_colors(scenario.task_ids)
    out = MarkerArray()

    def marker(ns: str, mid: int, mtype: int, color: str) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = frame, stamp
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        r, g, b = hex_to_rgb(color)
        m.color.r, m.color.g, m.color.b, m.color.a = r / 255.0, g / 255.0, b / 255.0, 1.0
        m.pose.orientation.w = 1.0
        return m

    for j, tid in enumerate(scenario.task_ids):
        m = marker("goals", j, Marker.SPHERE, colors[tid])
        m.pose.position.x, m.pose.position.y = float(goals[j][0]), float(goals[j][1])
        m.scale.x = m.scale.y = m.scale.z = 0.08
        out.markers.append(m)
        label = marker("goal_labels", j, Marker.TEXT_VIEW_FACING, colors[tid])
        label.pose.position.x, label.pose.position.y, label.pose.position.z = (
            float(goals[j][0]),
            float(goals[j][1]),
            0.1,
        )
        label.scale.z, label.text = 0.08, tid
        out.markers.append(label)
    for i, rid in enumerate(scenario.robot_ids):
        task = top.get(rid, "")
        color = colors.get(task, NO_TASK_COLOR)
        p = positions.get(rid)
        label = marker("robots", i, Marker.TEXT_VIEW_FACING, color)
        line = marker("assignment", i, Marker.LINE_STRIP, color)
        line.scale.x = 0.015
        if p is None:
            label.action = line.action = Marker.DELETE  # not heard from: nothing drawn for it
        else:
            label.pose.position.x, label.pose.position.y, label.pose.position.z = float(p[0]), float(p[1]), 0.15
            label.scale.z, label.text = 0.07, f"{rid}: {task or '-'}"
            if task:
                g = goals[scenario.task_ids.index(task)]
                line.points = [Point(x=float(p[0]), y=float(p[1])), Point(x=float(g[0]), y=float(g[1]))]
            else:
                line.action = Marker.DELETE
        out.markers += [label, line]
    return out


def goal_poses(goals, stamp, frame: str = "map"):
    from geometry_msgs.msg import Pose, PoseArray

    arr = PoseArray()
    arr.header.frame_id, arr.header.stamp = frame, stamp
    for g in goals:
        pose = Pose()
        pose.position.x, pose.position.y, pose.orientation.w = float(g[0]), float(g[1]), 1.0
        arr.poses.append(pose)
    return arr


def main(
    conf,
    scenario,
    team: str = "default",
    rate: float = RATE,
    frame: str = "map",
    stop: threading.Event | None = None,
    ready=None,
) -> int:
    """Bridge the team's allocation and goals to ROS 2 until SIGINT/SIGTERM (or `stop`)."""
    import rclpy
    import zenoh
    from geometry_msgs.msg import PoseArray
    from visualization_msgs.msg import MarkerArray

    from mrta.wire import Allocation, DropCounter, Keys, RobotState
    from mrta.wire.process import say_ready, stop_event

    stop = stop if stop is not None else stop_event()
    ready = ready or say_ready
    keys, drops, lock = Keys(team), DropCounter(), threading.Lock()
    top: dict = {}
    positions: dict = {}
    known = {rid: rid for rid in scenario.robot_ids}

    def on_allocation(sample) -> None:
        msg = drops.decode_sample(sample, Allocation, topic="allocation")
        if msg is not None:
            with lock:
                top.clear()
                top.update(zip(msg.robots, msg.top))

    def on_state(sample) -> None:
        msg = drops.decode_sample(sample, RobotState, topic="state", known_robots=known)
        if msg is not None:
            with lock:
                positions[msg.robot] = (msg.x[0], msg.x[1])

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("mrta_team", context=ctx)
    try:
        markers_pub = node.create_publisher(MarkerArray, f"/mrta/{team}/markers", 1)
        goals_pub = node.create_publisher(PoseArray, f"/mrta/{team}/goals", 1)
        tasks, t0 = scenario.task_set(), time.monotonic()
        with zenoh.open(conf) as session:
            session.declare_subscriber(keys.allocation, on_allocation)
            session.declare_subscriber(keys.all_states, on_state)
            ready(f"ros2-team ready: /mrta/{team}/markers, /mrta/{team}/goals")
            while not stop.wait(1.0 / rate):
                stamp = node.get_clock().now().to_msg()
                goals = np.nan_to_num(tasks.marker_points(time.monotonic() - t0))
                with lock:
                    msg = team_markers(scenario, goals, dict(top), dict(positions), stamp, frame)
                markers_pub.publish(msg)
                goals_pub.publish(goal_poses(goals, stamp, frame))
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    log.info("stopped; dropped %s", {f"{t}/{r}": n for (t, r), n in sorted(drops.snapshot().items())} or "none")
    return 0


def cmd_ros2_team(args) -> int:
    """`mrta ros2-team`."""
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.process import default_router, setup_logging
    from mrta.wire.session import config_from_args

    setup_logging("ros2-team", args.verbose)
    scenario = load_scenario(args.scenario)
    if not args.rate > 0:
        raise UserError("--rate must be > 0")
    try:
        import rclpy  # noqa: F401 (imported only to learn whether the ros2 extra is installed)
        import visualization_msgs.msg  # noqa: F401 (the same)
    except ImportError as exc:
        raise UserError(f"ros2-team needs the ros2 extra (pip install 'mrta[ros2]'): {exc}") from exc
    conf = config_from_args(default_router(args), name=args.name or "viewer")  # read only: the viewer identity
    return main(conf, scenario, args.team, args.rate, args.frame)
