"""Real-time `mrta launch` with batteries (docs/method.md sec. 13): persistent.toml across processes.

Judged by steps and the trace, never by time: the run lasts until this test's client hears r1 (it starts
low) charge at the station, then Ctrl-C, or the launcher's step budget, whichever first (a loaded machine
makes it later, never makes it fail on a clock). On the trace the allocator wrote: a charge rises only
where its robot is at the station; r1 took the station's charge task and charged there; the other robots
kept their tasks meanwhile; and every robot that its agent never stopped for want of a fresh command (no
watchdog warning in the launcher's log) kept a charge above 0. That holds at any load: the barrier's
guarantee is for a robot that applies its commands; a robot stopped by its watchdog drains where the
barrier assumed it drives home, budgeted only up to its `stall` margin (docs/method.md sec. 13, limits),
which a host starved long enough exceeds, so such a robot's charge is printed, not judged. The stall margin
itself is judged deterministically in tests/mrta/test_battery_stall.py, the least charges of the whole run
in lock-step (tests/system/test_distributed.py, equal to the embedded run), and a body's drain from its
first command in tests/agents/test_body_battery.py.
"""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np

from mrta.config import load_scenario
from mrta.run.trace import load_trace, robot_series

STEPS = 3000  # the launcher's budget: r1 reaches the station in ~400 steps when commands arrive on time
NEAR = 0.03  # m beyond the station's radius: the agent's body steps between the allocator's samples


class ChargeWatch:
    """r1's charge as a client hears it in the robots' states: whether it ever rose (it charged)."""

    def __init__(self, session, robot: str = "r1"):
        from mrta.wire import Keys, RobotState, decode

        self.lock, self.robot = threading.Lock(), robot
        self.low = self.now = float("nan")  # J: the least heard, the newest

        def on_state(sample):
            m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
            if m.robot != self.robot or m.charge is None:
                return
            with self.lock:
                self.low, self.now = np.fmin(self.low, m.charge), m.charge

        session.declare_subscriber(Keys().all_states, on_state)

    def charged(self) -> bool:
        """Whether r1's charge has risen 10 J above the least it reached (it charges at the station)."""
        with self.lock:
            return bool(self.now >= self.low + 10.0)


def test_realtime_persistent_charges_only_at_the_station(tmp_path, mrta_child, grace):
    from mrta.wire.session import loopback_endpoint, zenoh_config

    sc = load_scenario("persistent")
    ep = loopback_endpoint()
    args = ["launch", "persistent", "--mode", "baseline", "--realtime", "--viewer", "none", "--steps", str(STEPS)]
    launcher = mrta_child([*args, "--listen", ep, "--out", str(tmp_path), "--grace", str(grace)], "launch")
    while not any("allocator ready" in line for line in launcher.out):
        assert launcher.running, launcher.stderr[-3000:]
        time.sleep(0.1)
    import zenoh

    with zenoh.open(zenoh_config("client", [ep])) as s:
        watch = ChargeWatch(s)
        while launcher.running and not watch.charged():  # the step budget bounds it
            time.sleep(0.1)
    interrupted = launcher.running
    rc = launcher.stop(signal.SIGINT, 2 * grace) if interrupted else launcher.proc.wait()
    assert rc in (0, 130) and "Traceback" not in launcher.stderr, launcher.stderr[-3000:]
    data = load_trace(tmp_path / "trace.csv")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is interrupted and not summary["nan_in_trace"]
    assert summary["safety"]["collisions"] == 0
    station = next(t.task.place for t in sc.tasks if t.kind == "charge")
    for rid in sc.robot_ids:
        rs = robot_series(data, rid)
        e = rs["charge"].astype(float)
        d = np.hypot(rs["px"] - station.x, rs["py"] - station.y)
        rises = np.flatnonzero(np.diff(e) > 1e-9)
        near = (d[rises] <= station.radius + NEAR) | (d[rises + 1] <= station.radius + NEAR)
        assert near.all(), (rid, rises[~near][:5])  # a battery charges only at the station
    r1 = robot_series(data, "r1")
    at = np.flatnonzero(r1["task"] == "station")
    assert at.size, "r1 never took the station's charge task"
    e1 = r1["charge"].astype(float)
    assert e1[at[0] :].max() >= e1[at[0] :].min() + 10.0, "r1 did not charge at the station"
    others = [robot_series(data, r)["task"] for r in ("r2", "r3", "r4")]
    assert all(np.all(t[at] != "") for t in others)  # the others kept a task while r1 charged
    stopped = {r for r in sc.robot_ids if f"agent {r}: WARNING watchdog" in launcher.stderr}
    least = {r: float(np.min(robot_series(data, r)["charge"])) for r in sc.robot_ids}
    print(f"{len(data['step']) // len(sc.robot_ids)} steps (interrupted: {interrupted}); least charges "
          + ", ".join(f"{r} {e:.1f} J" for r, e in least.items()) + f"; stopped by a watchdog: {sorted(stopped)}")  # fmt: skip
    assert all(e > 0.0 for r, e in least.items() if r not in stopped), (least, stopped)
