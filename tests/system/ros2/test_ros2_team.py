"""A ROS 2 robot as a team member: the TurtleBot-like rclpy robot of conftest.py is exp1's r4.

`mrta launch exp1 --realtime --skip-agent r4 --listen tcp/127.0.0.1:PORT` runs the router, the
learner, the allocator and r1-r3; `mrta agent --id r4 --body ros2 --realtime --connect ...` bridges
the ROS 2 robot in. Measured: r4 holds a task throughout and reaches it, every Twist the robot got
equals a command the allocator sent it (latency through the bridge reported), and when its odometry
goes silent the robot gets zero Twists only, the agent stops reporting it, and the allocator leaves it out.

Scheduled by events, not by the clock: the test watches the allocations and r4's states, mutes the
robot once its output point has come within REACHED of the goal of the task it holds and
SETTLE_STEPS allocations more have passed, and stops the launch (Ctrl-C, exit status 130) when the
allocator's clock is AFTER_MUTE past the mute. A loaded machine only makes that later (it was a fixed
mute at 100 s of the wall clock, which a loaded machine missed: the team lagged and r4 was still 0.9
m from its goal). exp1 with its task gain doubled (GAIN: the energy decays twice as fast) and the
recommended switch cost: in the embedded run of that scenario the simulated r4 holds t4 throughout
and is within 0.10 m of its goal at 36.7 s (exp1: 0.05 m at 80 s); the ROS 2 run gets there in
about 35 s on a lightly loaded machine (the run was 106 s of real time, now about 45 s).
"""

from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path

import numpy as np
import zenoh

from mrta.config import load_scenario
from mrta.run.trace import load_trace
from mrta.sim.robotarium import LOOK_AHEAD
from mrta.wire import Allocation, Command, Keys, RobotState, decode
from mrta.wire.session import free_tcp_port, zenoh_config

DT = 0.033
GAIN = 0.16  # [gamma] gain of the scenario (exp1: 0.08)
SWITCH_COST = 1e-3  # [miqp] switch_cost (exp1: 0): the recommended value (issue 11)
REACHED = 0.10  # m from the goal of the task it holds, at some step before the pose is lost
SETTLE_STEPS = 15  # allocations with r4 after it is seen within REACHED, before the mute (counted)
AFTER_MUTE = 5.0  # s of the allocator's clock the run goes on after the mute (then Ctrl-C)
HANG_GUARD = 300.0  # s for r4 to get within REACHED (quiet: ~35 s), or for the run after the mute: a hang guard


def test_a_ros2_robot_joins_a_realtime_exp1_run_reaches_its_task_and_stops_when_its_pose_is_lost(
    fake_turtle, ros_domain, mrta_child, child_env, tmp_path, grace
):
    text = Path(load_scenario("exp1").source).read_text(encoding="utf-8")
    assert "gain = 0.08\n" in text and "delta_max = 10.0\n" in text
    scenario = tmp_path / "exp1.toml"  # exp1, its name and robots, with the faster task gain and a switch cost
    scenario.write_text(
        text.replace("gain = 0.08\n", f"gain = {GAIN}\n").replace(
            "delta_max = 10.0\n", f"delta_max = 10.0\nswitch_cost = {SWITCH_COST}\n"
        ),
        encoding="utf-8",
    )
    goals = {t.id: t.task.goal for t in load_scenario(str(scenario)).tasks}  # go-to-goal tasks
    turtle = fake_turtle("r4")
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    out = tmp_path / "out"
    launch = mrta_child(
        [
            "launch",
            str(scenario),
            "--realtime",
            "--skip-agent",
            "r4",
            "--listen",
            ep,
            "--viewer",
            "none",
            "--out",
            str(out),
            "--steps",
            "100000",
            "--grace",
            str(grace),
        ],
        "launch",
    )
    sent: list = []  # (u, issued_at wall clock, receipt) of every command for r4
    allocs: list = []  # (t, r4's top task or None) of every allocation
    near: list = []  # allocator t of the allocations after which r4's output point was within REACHED of its task

    def seen(text: str) -> bool:
        return any(text in line for line in launch.out + launch.err)

    def wait(what: str, pred) -> None:  # counted on the run's own messages; the hang guard only fails a hang
        deadline = time.monotonic() + HANG_GUARD
        while not pred():
            assert launch.running and time.monotonic() < deadline, f"{what}: " + launch.stderr[-3000:]
            time.sleep(0.05)

    wait("allocator ready", lambda: seen("allocator ready"))
    with zenoh.open(zenoh_config("client", [ep])) as session:
        keys = Keys("default")

        def on_cmd(sample):
            c = decode(sample.payload.to_bytes(), Command)
            sent.append((c.u, c.issued_at, time.time()))

        def on_alloc(sample):
            a = decode(sample.payload.to_bytes(), Allocation)
            allocs.append((a.t, a.top[a.robots.index("r4")] if "r4" in a.robots else None))

        def on_state(sample):  # the output point (the look-ahead point, as trace.csv's energy) near its task's goal
            x, y, th = decode(sample.payload.to_bytes(), RobotState).x
            task = allocs[-1][1] if allocs else None
            if (
                task
                and math.dist((x + LOOK_AHEAD * math.cos(th), y + LOOK_AHEAD * math.sin(th)), goals[task]) < REACHED
            ):
                near.append(allocs[-1][0])

        session.declare_subscriber(keys.cmd("r4"), on_cmd)
        session.declare_subscriber(keys.allocation, on_alloc)
        session.declare_subscriber(keys.state("r4"), on_state)
        ros_env = dict(child_env, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        agent = mrta_child(
            [
                "agent",
                "--id",
                "r4",
                "--scenario",
                str(scenario),
                "--realtime",
                "--body",
                "ros2",
                "--body-option",
                "v_max=0.22",
                "--body-option",
                "omega_max=2.84",  # a TurtleBot3
                "--connect",
                ep,
            ],
            "agent r4",
            env=ros_env,
        )
        wait("running", lambda: seen("running"))
        # r4 reaches its task (on a loaded machine later: no time bound), drives on SETTLE_STEPS allocations; muted
        wait(f"r4 within {REACHED} m of its task", lambda: bool(near))
        wait("settle", lambda: sum(1 for t, task in allocs if t > near[0] and task) >= SETTLE_STEPS)
        turtle.muted = True
        t_mute, muted_at = time.monotonic(), allocs[-1][0]
        wait("the run after the mute", lambda: allocs[-1][0] >= muted_at + AFTER_MUTE)
        assert launch.stop(signal.SIGINT, grace=2 * grace) == 130, launch.stderr[-3000:]
    # the allocator plans with the model r4's body announced (a TurtleBot3's limits), not the scenario kind's
    assert seen("r4 announces its body: Unicycle(l_p=0.05, v_max=0.22, omega_max=2.84)"), launch.stderr[-3000:]
    assert max(abs(v) for _, v, _ in turtle.commands) <= 0.22 + 1e-9
    assert max(abs(w) for _, _, w in turtle.commands) <= 2.84 + 1e-9
    tr = load_trace(out / "trace.csv")
    print("allocator events", json.loads((out / "summary.json").read_text())["allocator_events"])  # for reading
    r4 = tr["robot"] == "r4"
    assert np.any(r4), "r4 never joined: " + agent.stderr[-3000:]
    t, task, energy = tr["t"][r4], tr["task"][r4], tr["energy"][r4]
    assert np.all(task[t > 1.0] != ""), "r4 held no task for a while"
    before = t <= muted_at
    dist = np.sqrt(energy[before])  # to the goal of the task held at each step
    k = int(np.argmax(dist < REACHED)) if np.any(dist < REACHED) else None
    print(
        f"r4 (ROS 2): tasks held {sorted(set(task[before]) - {''})}; final {dist[-1]:.3f} m from the goal of "
        f"{task[before][-1]}"
        + ("" if k is None else f"; within {REACHED} m of {task[before][k]}'s goal from t = {t[before][k]:.1f} s")
    )
    assert k is not None, f"closest {dist.min():.3f} m"
    # the pose went silent: once stale (stale_after = 3 dt) the body sends zero Twists, and only those from
    # then on (no time bound on when a loaded machine gets there: the first zero Twist after it, then all)
    late = turtle.last_command_since(t_mute + 3 * DT)
    zero = next((i for i, (_, v, w) in enumerate(late) if v == 0.0 and w == 0.0), None)
    assert zero is not None and all(v == 0.0 and w == 0.0 for _, v, w in late[zero:]), late[:5]
    # no more states, left out: r4's last row is before the mute plus its state age limit (0.5 s), printed
    # (the allocator's clock starts after the test's); the others go on for seconds without it
    print(f"r4's last row at t = {float(t.max()):.2f} s (muted at {muted_at:.2f} s)")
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
    print(
        f"command latency allocator -> Twist at the ROS 2 robot: p50 {np.median(lat) * 1e3:.1f} ms, "
        f"p99 {np.percentile(lat, 99) * 1e3:.1f} ms over {len(lat)} commands"
    )
