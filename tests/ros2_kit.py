"""ROS 2 test fixtures: a unicycle robot written with rclpy (it integrates its own cmd_vel and publishes odom).

Used by tests/ros2/ and tests/system/ros2/ (their conftest.py imports the fixtures and skips the folder's
tests, with the reason printed, where the `ros2` extra (rclpy and the message packages) is missing).
Each test gets its own ROS_DOMAIN_ID and discovery stays on this host (ROS_AUTOMATIC_DISCOVERY_RANGE).
"""

from __future__ import annotations

import math
import os
import threading
import time

import pytest

try:
    import rclpy  # noqa: F401 (imported only to learn whether the ros2 extra is installed)
    from geometry_msgs.msg import Twist  # noqa: F401 (the same)
    from nav_msgs.msg import Odometry  # noqa: F401 (the same)

    HAVE_ROS2, WHY = True, ""
except ImportError as exc:  # pragma: no cover - depends on the machine
    HAVE_ROS2, WHY = False, f"the ros2 extra is not installed (pip install -e '.[ros2]'): {exc}"


def skip_without_ros2(items, folder: str) -> None:
    """Each test under `folder` skipped, saying why, when the ros2 extra is missing."""
    if HAVE_ROS2:
        return
    print(f"\nskipping ROS 2 tests: {WHY}")
    for item in items:
        if folder in str(item.fspath):
            item.add_marker(pytest.mark.skip(reason=WHY))


class FakeTurtle:
    """A TurtleBot-like robot: Twist on /<id>/cmd_vel in, Odometry on /<id>/odom out at `rate` Hz.

    It integrates v, omega like a unicycle over the real time between its timer ticks (a loaded
    machine delays ticks, not physics), in its own frame (it starts at the origin facing +x, as
    real odometry does), records every command (time, v, omega), and can go silent (`muted`).
    """

    def __init__(self, robot_id: str, domain_id: int, rate: float = 50.0):
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data

        self.pose = [0.0, 0.0, 0.0]
        self.cmd = (0.0, 0.0)
        self.commands: list = []  # (monotonic time, v, omega)
        self.muted = False
        self._lock = threading.Lock()
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx, domain_id=domain_id)
        self.node = rclpy.create_node(f"fake_{robot_id}", context=self._ctx)
        self.node.create_subscription(Twist, f"/{robot_id}/cmd_vel", self._on_cmd, 10)
        self._pub = self.node.create_publisher(Odometry, f"/{robot_id}/odom", qos_profile_sensor_data)
        self._Odometry = Odometry
        self._period = 1.0 / rate
        self._last_tick = time.monotonic()
        self.node.create_timer(self._period, self._tick)
        self._executor = SingleThreadedExecutor(context=self._ctx)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _on_cmd(self, msg) -> None:
        with self._lock:
            self.cmd = (msg.linear.x, msg.angular.z)
            self.commands.append((time.monotonic(), msg.linear.x, msg.angular.z))

    def _tick(self) -> None:
        with self._lock:
            v, w = self.cmd
            x, y, th = self.pose
            now = time.monotonic()
            dt, self._last_tick = now - self._last_tick, now
            self.pose = [x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th + w * dt]
            x, y, th = self.pose
        if self.muted:
            return
        m = self._Odometry()
        m.header.frame_id, m.child_frame_id = "odom", "base_link"
        m.pose.pose.position.x, m.pose.pose.position.y = x, y
        m.pose.pose.orientation.z, m.pose.pose.orientation.w = math.sin(th / 2), math.cos(th / 2)
        m.twist.twist.linear.x, m.twist.twist.angular.z = v, w
        self._pub.publish(m)

    def last_command_since(self, t: float):
        with self._lock:
            return [c for c in self.commands if c[0] >= t]

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._ctx.try_shutdown()
        self._thread.join(timeout=1.0)


_next_domain = [60 + os.getpid() % 40]


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID of its own (60..101) and discovery kept on this host, for this test and its children."""
    _next_domain[0] = 60 + (_next_domain[0] - 59) % 42
    monkeypatch.setenv("ROS_DOMAIN_ID", str(_next_domain[0]))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return _next_domain[0]


@pytest.fixture
def fake_turtle(ros_domain):
    robots = []

    def make(robot_id: str, rate: float = 50.0) -> FakeTurtle:
        robots.append(FakeTurtle(robot_id, ros_domain, rate))
        return robots[-1]

    yield make
    for r in robots:
        r.close()
