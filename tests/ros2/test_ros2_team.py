"""A ROS 2 robot as a team member: the TurtleBot-like rclpy robot of conftest.py is exp1's r4.

`mrta launch exp1 --realtime --skip-agent r4 --listen tcp/127.0.0.1:PORT` runs the router, the
learner, the allocator and r1-r3; `mrta agent --id r4 --body ros2 --realtime --connect ...` bridges
the ROS 2 robot in. Measured: r4 holds a task throughout and reaches it (as the simulated r4 of the
embedded run does: 0.05 m from its goal at 80 s), every Twist the robot got equals a command the
allocator sent it (latency through the bridge reported), and when its odometry goes silent the
robot gets zero Twists only, the agent stops reporting it, and the allocator leaves it out.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh

from mrta.run.trace import load_trace
from mrta.wire import Command, Keys, decode
from mrta.wire.session import free_tcp_port, zenoh_config

DT = 0.033
STEPS = 3200  # 105.6 s
MUTE_AT = 100.0  # s after the allocator's start: the robot's odometry goes silent
REACHED = 0.10  # m from the goal of the task it holds, at some step before the pose is lost


@pytest.mark.system
def test_a_ros2_robot_joins_a_realtime_exp1_run_reaches_its_task_and_stops_when_its_pose_is_lost(
        fake_turtle, ros_domain, mrta_child, child_env, tmp_path, grace):
    turtle = fake_turtle("r4")
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    out = tmp_path / "out"
    launch = mrta_child(["launch", "exp1", "--realtime", "--skip-agent", "r4", "--listen", ep, "--viewer", "none",
                         "--out", str(out), "--steps", str(STEPS), "--grace", str(grace)], "launch")
    sent: list = []  # (u, issued_at wall clock, receipt) of every command for r4

    def seen(text: str) -> bool:
        return any(text in line for line in launch.out + launch.err)

    deadline = time.monotonic() + 120  # a hang guard for the start
    while not seen("allocator ready"):
        assert launch.running and time.monotonic() < deadline, launch.stderr[-3000:]
        time.sleep(0.1)
    with zenoh.open(zenoh_config("client", [ep])) as session:
        def on_cmd(sample):
            c = decode(sample.payload.to_bytes(), Command)
            sent.append((c.u, c.issued_at, time.time()))

        session.declare_subscriber(Keys("default").cmd("r4"), on_cmd)
        ros_env = dict(child_env, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        agent = mrta_child(["agent", "--id", "r4", "--scenario", "exp1", "--realtime", "--body", "ros2",
                            "--body-option", "v_max=0.22", "--body-option", "omega_max=2.84",  # a TurtleBot3
                            "--connect", ep], "agent r4", env=ros_env)
        while not seen("running"):
            assert launch.running and time.monotonic() < deadline, launch.stderr[-3000:]
            time.sleep(0.1)
        t_start = time.monotonic()
        time.sleep(max(0.0, t_start + MUTE_AT - time.monotonic()))
        turtle.muted = True
        t_mute = time.monotonic()
        assert launch.proc.wait(timeout=STEPS * DT + 60) == 0, launch.stderr[-3000:]
    # the allocator plans with the model r4's body announced (a TurtleBot3's limits), not the scenario kind's
    assert seen("r4 announces its body: Unicycle(l_p=0.05, v_max=0.22, omega_max=2.84)"), launch.stderr[-3000:]
    assert max(abs(v) for _, v, _ in turtle.commands) <= 0.22 + 1e-9
    assert max(abs(w) for _, _, w in turtle.commands) <= 2.84 + 1e-9
    tr = load_trace(out / "trace.csv")
    r4 = tr["robot"] == "r4"
    assert np.any(r4), "r4 never joined: " + agent.stderr[-3000:]
    t, task, energy = tr["t"][r4], tr["task"][r4], tr["energy"][r4]
    assert np.all(task[t > 1.0] != ""), "r4 held no task for a while"
    before = t < MUTE_AT - 0.5
    dist = np.sqrt(energy[before])  # to the goal of the task held at each step
    k = int(np.argmax(dist < REACHED)) if np.any(dist < REACHED) else None
    print(f"r4 (ROS 2): tasks held {sorted(set(task[before]) - {''})}; final {dist[-1]:.3f} m from the goal of "
          f"{task[before][-1]}" + ("" if k is None else f"; within {REACHED} m of {task[before][k]}'s goal "
                                                        f"from t = {t[before][k]:.1f} s"))
    assert k is not None, f"closest {dist.min():.3f} m"
    # the pose went silent: once stale (stale_after = 3 dt) the body sends zero Twists, and only those from
    # then on (no time bound on when a loaded machine gets there: the first zero Twist after it, then all)
    late = turtle.last_command_since(t_mute + 3 * DT)
    zero = next((i for i, (_, v, w) in enumerate(late) if v == 0.0 and w == 0.0), None)
    assert zero is not None and all(v == 0.0 and w == 0.0 for _, v, w in late[zero:]), late[:5]
    # no more states, left out: r4's last row is before the mute plus its state age limit (0.5 s), printed
    # (the allocator's clock starts after the test's); the others go on for seconds without it
    print(f"r4's last row at t = {float(t.max()):.2f} s (muted at {MUTE_AT} s on the test's clock)")
    assert float(tr["t"].max()) > float(t.max()) + 3.0
    # every Twist the robot obeyed was a command the allocator sent for r4
    twists = {(round(v, 12), round(w, 12)) for _, v, w in turtle.commands if (v, w) != (0.0, 0.0)}
    commanded = {(round(u[0], 12), round(u[1], 12)) for u, _, _ in sent}
    assert twists and twists <= commanded
    # latency through the bridge: the allocator's put (issued_at) -> the Twist at the robot (same host clock)
    offset = time.time() - time.monotonic()
    issued = {}
    for u, at, _ in sent:
        issued.setdefault((round(u[0], 12), round(u[1], 12)), at)
    seen, lat = set(), []
    for mono, v, w in turtle.commands:
        key = (round(v, 12), round(w, 12))
        if key in issued and key not in seen and key != (0.0, 0.0):
            seen.add(key)
            lat.append(mono + offset - issued[key])
    print(f"command latency allocator -> Twist at the ROS 2 robot: p50 {np.median(lat) * 1e3:.1f} ms, "
          f"p99 {np.percentile(lat, 99) * 1e3:.1f} ms over {len(lat)} commands")
