"""The `ros2` body against a TurtleBot-like robot written with rclpy (tests/ros2/conftest.py), no zenoh.

- the first odometry pose is the scenario's initial pose (odometry starts at the origin);
- a commanded [v, omega] reaches the robot as a Twist, and the robot's motion comes back as the state;
- the body passes the driver contract check (agents/check.py), motion included;
- a pose older than stale_after stops the robot (zero Twist) and apply reports measured=False;
- stop() and close() send a zero Twist; bad options are one-line errors.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mrta.agents.bodies import BodyError, make_body
from mrta.agents.check import check_body
from mrta.config import load_scenario

SC = load_scenario("exp1")


def _wait_for(pred, timeout: float = 30.0) -> bool:
    """pred() true within `timeout` s: a hang guard (ms quiet, seconds at load), never a speed bound."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def turtle_and_body(fake_turtle):
    turtle = fake_turtle("r4")
    body = make_body("ros2", SC, "r4", {"start_timeout": 5.0})
    yield turtle, body
    body.close()


def test_first_pose_is_the_scenario_start_and_a_command_moves_the_robot(turtle_and_body):
    turtle, body = turtle_and_body
    x0 = body.state()
    assert np.allclose(x0, SC.initial_states()[3], atol=1e-9)  # r4 at (1.2, -0.75), facing -x
    t0 = time.monotonic()
    xdots = []
    for _ in range(30):  # 1 s at 0.1 m/s (at least: apply holds each input for dt or longer)
        step = body.apply(np.array([0.1, 0.0]), SC.dt)
        assert step.measured
        xdots.append(step.xdot[0])
    assert any(abs(v - 0.1) < 1e-12 and w == 0.0 for _, v, w in turtle.last_command_since(t0))
    x = body.state()
    assert x[0] < x0[0] - 0.07 and abs(x[1] - x0[1]) < 0.01  # moved ~0.1 m towards -x, as its heading says
    assert np.mean(xdots[-15:]) == pytest.approx(-0.1, abs=0.03)  # measured, from the poses
    body.stop()
    assert _wait_for(lambda: turtle.cmd == (0.0, 0.0))


def test_the_body_passes_the_driver_contract_check(turtle_and_body):
    _, body = turtle_and_body
    results = check_body(body, SC.dt)
    failed = [r for r in results if not r[1]]
    assert not failed, failed
    assert {"moves as commanded", "apply holds the input for dt"} <= {name for name, _, _ in results}


def test_a_stale_pose_stops_the_robot_and_is_not_a_measurement(turtle_and_body):
    turtle, body = turtle_and_body
    for _ in range(5):
        body.apply(np.array([0.1, 0.5]), SC.dt)
    assert _wait_for(lambda: turtle.cmd == (0.1, 0.5))
    turtle.muted = True
    time.sleep(body.stale_after + 0.05)
    t_lost = time.monotonic()
    step = body.apply(np.array([0.1, 0.5]), SC.dt)
    assert not step.measured and np.all(step.u == 0.0)
    assert _wait_for(lambda: turtle.cmd == (0.0, 0.0))
    assert all(v == 0.0 and w == 0.0 for _, v, w in turtle.last_command_since(t_lost))
    turtle.muted = False
    assert _wait_for(lambda: body.pose_age() < body.stale_after)
    assert body.apply(np.array([0.1, 0.0]), SC.dt).measured  # fresh pose: it obeys again


def test_close_sends_a_zero_twist(fake_turtle):
    turtle = fake_turtle("r2")
    body = make_body("ros2", SC, "r2", {"start_timeout": 5.0})
    body.apply(np.array([0.15, 0.0]), SC.dt)
    assert _wait_for(lambda: turtle.cmd == (0.15, 0.0))
    body.close()
    assert _wait_for(lambda: turtle.cmd == (0.0, 0.0))


def test_options_are_checked(ros_domain):
    with pytest.raises(BodyError, match="unknown option 'speed'"):
        make_body("ros2", SC, "r1", {"speed": 1.0})
    with pytest.raises(BodyError, match="pose_type"):
        make_body("ros2", SC, "r1", {"pose_type": "tf"})
    with pytest.raises(BodyError, match="no pose on /r1/odom"):
        make_body("ros2", SC, "r1", {"start_timeout": 0.3})


def test_limits_declared_by_the_body_are_its_model(fake_turtle):
    fake_turtle("r3")
    body = make_body("ros2", SC, "r3", {"v_max": 0.22, "omega_max": 2.84, "start_timeout": 5.0})
    try:
        assert (body.model.v_max, body.model.omega_max) == (0.22, 2.84)
        assert math.isclose(body.apply(np.array([1.0, 9.0]), SC.dt).u[1], 2.84)
    finally:
        body.close()
