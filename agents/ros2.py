"""A ROS 2 robot as a team member: `mrta agent --id r1 --scenario exp1 --realtime --body ros2 --connect ...`.

The body bridges the agent's Body protocol (agents/body.py) to ROS 2 topics: the pose in on /<id>/odom
(nav_msgs/Odometry, TurtleBot style; or a geometry_msgs/PoseStamped, e.g. motion capture), the input out
on /<id>/cmd_vel (geometry_msgs/Twist: linear.x = v, angular.z = omega for a unicycle; linear.x, linear.y
for a single integrator). Its options (`--body-option KEY=VALUE`: topics, pose type, origin, QoS,
stale_after, start_timeout, domain_id, the robot's own limits) and their defaults: docs/driver.md.

Safety, in the body itself, whatever the agent does: a zero Twist on `stop()` (the agent's watchdog, its
shutdown, losing the team), on `close()`, and whenever the pose is older than `stale_after` (then `apply`
returns `measured=False` and commands nothing else until a fresh pose arrives). rclpy spins on its own
thread in its own context, so several bodies (tests) coexist.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import threading
import time

import numpy as np

from mrta.agents.body import BodyStep
from mrta.sim.kinds import ROBOT_KINDS, heading, make_model, wrap_angle, wrap_heading
from mrta.wire.timing import Timing

log = logging.getLogger("mrta.agent")

POSE_TYPES = ("odometry", "pose_stamped")
QOS_CHOICES = ("sensor", "reliable")


def _yaw(q) -> float:
    """Heading of a quaternion (rotation about z)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _qos(name: str, depth: int):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    if name == "sensor":
        return qos_profile_sensor_data
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


class Ros2Body:
    """Pose from a ROS 2 topic, input to a ROS 2 topic; see the module docstring for topics and options."""

    realtime_only = True  # a real robot cannot wait for a lock-step command: its physics does not pause

    def __init__(
        self,
        robot_id: str,
        model,
        x0,
        *,
        pose_topic: str,
        cmd_topic: str,
        pose_type: str = "odometry",
        origin: str = "start",
        pose_qos: str = "sensor",
        cmd_qos: str = "reliable",
        stale_after: float = 0.1,
        start_timeout: float = 10.0,
        domain_id: int | None = None,
    ):
        import rclpy
        from geometry_msgs.msg import PoseStamped, Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor

        if pose_type not in POSE_TYPES:
            raise ValueError(f"pose_type {pose_type!r} is not one of {', '.join(POSE_TYPES)}")
        if origin not in ("start", "world"):
            raise ValueError(f"origin {origin!r} is not start or world")
        for name, q in (("pose_qos", pose_qos), ("cmd_qos", cmd_qos)):
            if q not in QOS_CHOICES:
                raise ValueError(f"{name} {q!r} is not one of {', '.join(QOS_CHOICES)}")
        if not (stale_after > 0 and start_timeout > 0):
            raise ValueError("stale_after and start_timeout must be > 0 seconds")
        self.id, self.model, self.kind = robot_id, model, model.kind
        self.stale_after = float(stale_after)
        self._x0 = np.array(x0, dtype=float)
        self._origin = origin
        self._lock = threading.Lock()
        self._pose: tuple[np.ndarray, float] | None = None  # (arena state, monotonic receipt time)
        self._to_arena = None  # (R, offset, dtheta): ROS frame -> arena, fixed at the first pose (origin=start)
        self._last_apply: float | None = None
        self._stopped_for_stale = False
        self._Twist = Twist

        if domain_id is None:
            domain_id = int(os.environ.get("ROS_DOMAIN_ID", "0"))
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx, domain_id=int(domain_id))
        self._node = rclpy.create_node(f"mrta_{robot_id}", context=self._ctx)
        self._pub = self._node.create_publisher(Twist, cmd_topic, _qos(cmd_qos, 1))
        msg_type = Odometry if pose_type == "odometry" else PoseStamped
        self._node.create_subscription(msg_type, pose_topic, self._on_pose, _qos(pose_qos, 5))
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self._node)
        self._spin = threading.Thread(target=self._executor.spin, name=f"rclpy-{robot_id}", daemon=True)
        self._spin.start()
        log.info(
            "%s: ROS 2 body: pose %s (%s), Twist on %s, domain %d",
            robot_id,
            pose_topic,
            pose_type,
            cmd_topic,
            domain_id,
        )
        deadline = time.monotonic() + start_timeout
        while self._pose is None:
            if time.monotonic() > deadline:
                self.close()
                raise RuntimeError(f"no pose on {pose_topic} within {start_timeout:g} s")
            time.sleep(0.01)

    # --- ROS side (executor thread) --------------------------------------------------------------
    def _on_pose(self, msg) -> None:
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose  # Odometry wraps it once more
        p = np.array([pose.position.x, pose.position.y], dtype=float)
        th = _yaw(pose.orientation)
        if not (np.all(np.isfinite(p)) and math.isfinite(th)):
            return  # a broken sensor message is never a state
        with self._lock:
            if self._to_arena is None:
                if self._origin == "world":
                    self._to_arena = (np.eye(2), np.zeros(2), 0.0)
                else:  # the first pose is the scenario's initial pose
                    th0 = heading(self.model, self._x0)
                    d = th0 - th
                    R = np.array([[math.cos(d), -math.sin(d)], [math.sin(d), math.cos(d)]])
                    self._to_arena = (R, self._x0[:2] - R @ p, d)
            R, off, d = self._to_arena
            q = R @ p + off
            x = self.model.state_from_pose(q[0], q[1], wrap_angle(th + d))
            self._pose = (x, time.monotonic())

    def _twist(self, u) -> None:
        t = self._Twist()
        for name, value in zip(self.model.twist_fields, u):  # the kind says which fields its inputs are
            part, axis = name.split(".")
            setattr(getattr(t, part), axis, float(value))
        self._pub.publish(t)

    # --- the Body protocol -------------------------------------------------------------------------
    def pose_age(self) -> float:
        with self._lock:
            return math.inf if self._pose is None else time.monotonic() - self._pose[1]

    def state(self) -> np.ndarray:
        with self._lock:
            return self._pose[0].copy()

    def apply(self, u, dt: float) -> BodyStep:
        """Send u, hold it until dt has passed since the previous apply, then read the pose."""
        u = np.asarray(u, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)):
            raise ValueError(f"input must be 2 finite numbers, got {u!r}")
        u = np.clip(u, -self.model.u_max, self.model.u_max)  # the robot's own limits, whoever sent u
        x_before = self.state()
        fresh = self.pose_age() <= self.stale_after
        if fresh:
            if self._stopped_for_stale:
                log.info("%s: pose fresh again", self.id)
                self._stopped_for_stale = False
            self._twist(u)
        else:
            if not self._stopped_for_stale:
                log.warning(
                    "%s: pose %.3f s old > %.3f s: stopping the robot", self.id, self.pose_age(), self.stale_after
                )
                self._stopped_for_stale = True
            u = np.zeros(2)
            self._twist(u)
        now = time.monotonic()
        if self._last_apply is not None:
            wait = self._last_apply + dt - now
            if wait > 0:
                time.sleep(wait)
        t_end = time.monotonic()
        held = dt if self._last_apply is None else t_end - self._last_apply
        self._last_apply = t_end
        x = self.state()
        if not fresh or self.pose_age() > self.stale_after:
            return BodyStep(x, np.zeros_like(x), np.zeros(2), measured=False)
        d = wrap_heading(self.model, x - x_before)
        return BodyStep(x, d / max(held, 1e-6), u)

    def stop(self) -> None:
        self._twist(np.zeros(2))

    def close(self) -> None:
        """Zero Twist, then tear the ROS node down (idempotent)."""
        if self._ctx is None:
            return
        try:
            self.stop()
            time.sleep(0.02)  # let the reliable zero Twist leave before the node goes
        except Exception:
            pass
        self._executor.shutdown(timeout_sec=1.0)
        self._node.destroy_node()
        self._ctx.try_shutdown()
        self._spin.join(timeout=1.0)
        self._ctx = None


def ros2_body(
    scenario,
    robot_id: str,
    *,
    pose_topic: str | None = None,
    cmd_topic: str | None = None,
    pose_type: str = "odometry",
    origin: str | None = None,
    pose_qos: str = "sensor",
    cmd_qos: str = "reliable",
    stale_after: float | None = None,
    start_timeout: float = 10.0,
    domain_id: int | None = None,
    **limits,
) -> Ros2Body:
    """The `ros2` body factory: robot `robot_id` of `scenario` as a ROS 2 robot (options: module docstring)."""
    ids = scenario.robot_ids
    if robot_id not in ids:
        raise ValueError(f"robot {robot_id!r} is not in the scenario")
    k = ids.index(robot_id)
    cls = ROBOT_KINDS[scenario.robots[k].kind]
    known = {f.name for f in dataclasses.fields(cls) if f.name != "kind"}
    unknown = sorted(set(limits) - known)
    if unknown:
        raise TypeError(
            f"unknown option {unknown[0]!r} (a {cls().kind} takes {', '.join(sorted(known))} besides the topic options)"
        )
    try:
        model = make_model(cls.kind, limits)  # each within the kind's plausible range, as the team will check
    except ValueError as exc:
        raise ValueError(f"option {exc}") from None
    return Ros2Body(
        robot_id,
        model,
        scenario.initial_states()[k],
        pose_topic=pose_topic or f"/{robot_id}/{'odom' if pose_type == 'odometry' else 'pose'}",
        cmd_topic=cmd_topic or f"/{robot_id}/cmd_vel",
        pose_type=pose_type,
        origin=origin or ("start" if pose_type == "odometry" else "world"),
        pose_qos=pose_qos,
        cmd_qos=cmd_qos,
        stale_after=stale_after if stale_after is not None else Timing.of(scenario.dt).pose_stale,
        start_timeout=start_timeout,
        domain_id=domain_id,
    )
