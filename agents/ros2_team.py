"""`mrta ros2-team`: the team's allocation and goals for ROS 2 tools (RViz), from the team's zenoh topics.

    mrta ros2-team --scenario exp1 [--rate HZ] --connect tcp/HOST:7447

Subscribes to the allocation, the task list and every robot's state (read only) and publishes, at `--rate` (5 Hz):
- `/mrta/<team>/markers`, visualization_msgs/MarkerArray in frame `--frame` (default "map", the arena
  frame): a sphere per active task's goal with its id (tasks added at run time too; a done or cancelled one
  deleted), a label per robot with its task (robots that joined beyond the scenario too), and a line from each
  robot to its task's goal, coloured by task (the plots' and the Rerun view's colours);
- `/mrta/<team>/goals`, geometry_msgs/PoseArray: the active tasks' goals in order of addition, where the
  allocator's task list (docs/protocol.md sec. 3.8) last put them; before the first list, the scenario's (a
  moving goal where it is, on this process's clock since it started).
Malformed messages are counted and dropped (mrta.wire.DropCounter), as in every mrta process.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

log = logging.getLogger("mrta.ros2_team")

RATE = 5.0  # Hz


MAX_DRAWN = 256  # robots drawn at most: the scenario's, then those an allocation names (joined, in order of sight)


def team_markers(tasks, robots, top: dict, positions: dict, stamp, frame: str = "map"):
    """MarkerArray for `tasks` [(id, (x, y), active)], every task of the mission in order of addition (a marker id is
    its index: a done or cancelled one is deleted), the robots `robots` (ids in a fixed order: a marker id is its
    index), the allocation {robot: task id or ""} and robot positions {robot: (x, y)}."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    from mrta.run.plot_style import NO_TASK_COLOR, hex_to_rgb, task_colors

    colors = task_colors([tid for tid, _, _ in tasks])
    goal_of = {tid: g for tid, g, active in tasks if active}
    out = MarkerArray()

    def marker(ns: str, mid: int, mtype: int, color: str) -> Marker:
        m = Marker()
        m.header.frame_id, m.header.stamp = frame, stamp
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        r, g, b = hex_to_rgb(color)
        m.color.r, m.color.g, m.color.b, m.color.a = r / 255.0, g / 255.0, b / 255.0, 1.0
        m.pose.orientation.w = 1.0
        return m

    for j, (tid, g, active) in enumerate(tasks):
        m = marker("goals", j, Marker.SPHERE, colors[tid])
        m.pose.position.x, m.pose.position.y = float(g[0]), float(g[1])
        m.scale.x = m.scale.y = m.scale.z = 0.08
        label = marker("goal_labels", j, Marker.TEXT_VIEW_FACING, colors[tid])
        label.pose.position.x, label.pose.position.y, label.pose.position.z = float(g[0]), float(g[1]), 0.1
        label.scale.z, label.text = 0.08, tid
        if not active:
            m.action = label.action = Marker.DELETE  # done or cancelled: no longer drawn
        out.markers += [m, label]
    for i, rid in enumerate(robots):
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
            g = goal_of.get(task)
            if g is not None:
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
    from mrta.wire.tasks import TaskList

    stop = stop if stop is not None else stop_event()
    ready = ready or say_ready
    keys, drops, lock = Keys(team), DropCounter(), threading.Lock()
    top: dict = {}
    positions: dict = {}
    known = {rid: rid for rid in scenario.robot_ids}  # drawn, in order: the scenario's, then those that joined
    live: list = []  # the newest task list's [(id, (x, y), active)]; empty: none heard, the scenario's tasks

    def on_allocation(sample) -> None:
        msg = drops.decode_sample(sample, Allocation, topic="allocation")
        if msg is not None:
            with lock:
                top.clear()
                top.update(zip(msg.robots, msg.top))
                for rid in msg.robots:
                    if rid not in known and len(known) < MAX_DRAWN:
                        known[rid] = rid

    def on_tasks(sample) -> None:
        msg = drops.decode_sample(sample, TaskList, topic="tasks")
        if msg is not None:
            with lock:
                live[:] = [(t, p, st == "active") for t, p, st in zip(msg.tasks, msg.points, msg.states)]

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
            session.declare_subscriber(keys.tasks, on_tasks)
            ready(f"ros2-team ready: /mrta/{team}/markers, /mrta/{team}/goals")
            while not stop.wait(1.0 / rate):
                stamp = node.get_clock().now().to_msg()
                with lock:
                    now = live[:] or [
                        (tid, g, True)
                        for tid, g in zip(scenario.task_ids, np.nan_to_num(tasks.marker_points(time.monotonic() - t0)))
                    ]
                    msg = team_markers(now, list(known), dict(top), dict(positions), stamp, frame)
                markers_pub.publish(msg)
                goals_pub.publish(goal_poses([g for _, g, active in now if active], stamp, frame))
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    log.info("stopped; dropped %s", {f"{t}/{r}": n for (t, r), n in sorted(drops.snapshot().items())} or "none")
    return 0


def cmd_ros2_team(args) -> int:
    """`mrta ros2-team`."""
    from mrta.config import load_scenario
    from mrta.errors import UserError
    from mrta.wire.process import default_router, log_level, setup_logging
    from mrta.wire.session import config_from_args

    setup_logging("ros2-team", log_level(args))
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
