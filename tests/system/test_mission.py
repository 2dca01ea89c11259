"""Live missions from the outside (docs/missions.md): a scenario's timeline gives the same trace embedded and in a
lock-step launch; `mrta task` against a running real-time team."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from mrta.config import load_scenario
from mrta.config.scenario import SCENARIO_DIR
from mrta.run.embedded import run_embedded
from mrta.run.trace import load_trace

CLI = [sys.executable, "-m", "mrta.cli"]
STEPS = 240  # 7.9 s: the events retimed to fall inside it


def short_mission(tmp_path, steps: int = STEPS):
    """mission.toml with its events at 2, 4 and 6 s and the run `steps` long: a file the processes read too."""
    text = (SCENARIO_DIR / "mission.toml").read_text(encoding="utf-8")
    for old, new in (("at = 20.0", "at = 2.0"), ("at = 40.0", "at = 4.0"), ("at = 60.0", "at = 6.0")):
        assert old in text
        text = text.replace(old, new)
    text = text.replace("duration = 90.0", f"duration = {steps * 0.033!r}")
    path = tmp_path / "mission_short.toml"
    path.write_text(text, encoding="utf-8")
    return path


def same_trace(got: dict, ref: dict) -> float:
    """Every column equal (text) or its largest difference (numbers; nan where both are nan: an inactive task)."""
    assert len(got["step"]) == len(ref["step"]) and got["_tasks"] == ref["_tasks"]
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        if v.dtype == object:
            assert np.array_equal(v, got[col]), col
            continue
        a, b = v.astype(float), got[col].astype(float)
        assert np.array_equal(np.isnan(a), np.isnan(b)), col
        if len(a) and not np.all(np.isnan(a)):
            worst = max(worst, float(np.nanmax(np.abs(a - b))))
    return worst


@pytest.mark.parametrize("mode", ["robust", "baseline"])
def test_lockstep_launch_applies_the_timeline_at_the_embedded_runs_steps(tmp_path, mode, child_env):
    path = short_mission(tmp_path)
    out = tmp_path / "out"
    proc = subprocess.run(
        CLI + ["launch", str(path), "--mode", mode, "--viewer", "none", "--out", str(out), "--grace", "30"],
        capture_output=True,
        text=True,
        env=child_env,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "exited with status" not in proc.stderr and "r4 left the team" in proc.stderr, proc.stderr[-3000:]
    sc = load_scenario(str(path))
    ref = run_embedded(sc, mode, 0).trace.arrays()
    got = load_trace(out / "trace.csv")
    assert same_trace(got, ref) == 0.0
    dt = sc.dt
    k_add, k_cancel, k_remove = (int(np.ceil(at / dt - 1e-9)) for at in (2.0, 4.0, 6.0))
    steps, robots, task = got["step"], got["robot"], got["task"]
    assert np.all(np.isnan(got["s_t5"][steps < k_add])) and not np.any(np.isnan(got["s_t5"][steps >= k_add]))
    assert "t5" in set(task[steps >= k_add]) and "t3" not in set(task[steps >= k_cancel])
    assert "r4" not in set(robots[steps >= k_remove]) and "r4" in set(robots[steps == k_remove - 1])


def _task(args, env, timeout=60):
    return subprocess.run(CLI + ["task", *args], capture_output=True, text=True, env=env, timeout=timeout)


class MissionWatch:
    """What a client hears: the first allocation in which a robot holds `tid`, and the task lists."""

    def __init__(self, session, tid: str):
        import threading
        import time

        from mrta.wire import Allocation, Keys, decode
        from mrta.wire.tasks import TaskList

        self.tid, self.lock, self.first_held, self.lists = tid, threading.Lock(), None, []
        keys = Keys()

        def on_alloc(sample):
            m = decode(sample.payload.to_bytes(), Allocation, str(sample.key_expr))
            with self.lock:
                if self.first_held is None and tid in m.top:
                    self.first_held = time.monotonic()

        def on_list(sample):
            m = decode(sample.payload.to_bytes(), TaskList, str(sample.key_expr))
            with self.lock:
                self.lists.append((time.monotonic(), m))

        session.declare_subscriber(keys.allocation, on_alloc)
        session.declare_subscriber(keys.tasks, on_list)

    def newest(self):
        with self.lock:
            return self.lists[-1][1] if self.lists else None

    def reached(self, below: float):
        """The monotonic time of the first task list in which a holder of the task is within `below` (V, m^2)."""
        with self.lock:
            for at, m in self.lists:
                if self.tid in m.tasks:
                    i = m.tasks.index(self.tid)
                    if m.holders[i] and 0 <= m.energy[i] < below:
                        return at
        return None


REACHED = 1e-2  # V = |p - goal|^2 below this (10 cm): the robot is at the task


def test_mrta_task_against_a_realtime_team(tmp_path, mrta_child, grace, child_env):
    """`mrta task add` while `mrta launch exp1 --realtime` runs: a robot holds the new task within 1 s of its
    first step (steps counted in the trace) and reaches it; refusals give their reason and change nothing;
    `mrta task cancel`: nobody holds it from the step that applied it; `mrta task list` shows both states."""
    import signal
    import time

    import zenoh

    from mrta.wire.session import loopback_endpoint, zenoh_config

    sc = load_scenario("exp1")
    ep = loopback_endpoint()
    out = tmp_path / "out"
    launcher = mrta_child(
        # four times exp1's horizon of steps: the test ends the run (a loaded machine makes the robots slower)
        ["launch", "exp1", "--realtime", "--viewer", "none", "--listen", ep, "--out", str(out), "--grace", str(grace)]
        + ["--steps", str(4 * sc.steps)],
        "launch",
    )
    while not any("allocator ready" in line for line in launcher.out):
        assert launcher.running, launcher.stderr[-3000:]
        time.sleep(0.1)
    conn = ["--connect", ep]
    with zenoh.open(zenoh_config("client", [ep], [])) as s:
        watch = MissionWatch(s, "t5")
        while watch.newest() is None:  # the team is stepping
            assert launcher.running, launcher.stderr[-3000:]
            time.sleep(0.1)
        t_cmd = time.monotonic()
        # twice the others' weight: 5 tasks on 4 robots would tie otherwise (the allocation flipping)
        add = _task(["add", *conn, "t5", "--goal", "0.3,0", "--pi-star", "0.5"], child_env)
        t_ack = time.monotonic()
        assert add.returncode == 0 and "acknowledged" in add.stdout, add.stderr
        version = watch.newest().version
        for args, reason in (
            (["add", *conn, "t5", "--goal", "0,0"], "duplicate_task"),
            (["cancel", *conn, "nope"], "unknown_task"),
            (["add", *conn, "t6", "--goal", "5,0"], "bad_parameters: goal"),
            (["update", *conn, "t1", "--param", "colour=1"], "bad_parameters: colour"),
        ):
            bad = _task(args, child_env)
            assert bad.returncode == 2 and reason in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad
        time.sleep(1.5)  # a periodic list after the refusals
        assert watch.newest().version == version  # nothing changed
        while watch.reached(REACHED) is None:
            assert launcher.running, launcher.stderr[-3000:]
            time.sleep(0.1)
        t_reach = watch.reached(REACHED)
        listed = _task(["list", *conn], child_env)
        assert listed.returncode == 0 and "t5" in listed.stdout and "t1" in listed.stdout, listed
        assert [ln.split()[2] for ln in listed.stdout.splitlines() if ln.startswith("t5")] == ["active"]
        cancel = _task(["cancel", *conn, "t5"], child_env)
        assert cancel.returncode == 0, cancel.stderr
        after = _task(["list", *conn], child_env)
        assert [ln.split()[2] for ln in after.stdout.splitlines() if ln.startswith("t5")] == ["cancelled"], after
    print(add.stdout.strip())
    print(
        f"mrta task add (its process started) -> ack {t_ack - t_cmd:.2f} s, -> first allocation holding t5 {watch.first_held - t_cmd:.2f} s, "
        f"-> arrival (V < {REACHED:g}) {t_reach - t_cmd:.2f} s"
    )
    time.sleep(1.5)  # steps after the cancel
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]  # Ctrl-C: 130, nothing killed
    data = load_trace(out / "trace.csv")
    steps, task = data["step"], data["task"]
    active = steps[~np.isnan(data["s_t5"])]
    k_add, k_cancel = int(active.min()), int(active.max()) + 1
    held = steps[task == "t5"]
    assert held.size and (held.min() - k_add) * sc.dt <= 1.0  # a robot holds it within 1 s of its first step
    assert held.max() < k_cancel and steps.max() >= k_cancel  # nobody holds it from the step that cancelled it
    t_of = {int(k): float(t) for k, t in zip(steps, data["t"])}
    arrived = steps[(task == "t5") & (data["energy"] < REACHED)]
    print(
        f"t5 active from step {k_add} (t = {t_of[k_add]:.2f} s on the allocator's clock), first held at step "
        f"{held.min()} (+{t_of[int(held.min())] - t_of[k_add]:.2f} s), within {REACHED:g} m^2 at step "
        f"{arrived.min() if arrived.size else None}"
        + (f" (+{t_of[int(arrived.min())] - t_of[k_add]:.2f} s)" if arrived.size else "")
        + f", cancelled at step {k_cancel}; {len(set(steps))} steps"
    )


def test_a_removed_robots_agent_exits_in_real_time(tmp_path, mrta_child, grace):
    """`mrta launch MISSION --realtime`: at its remove_robot event r4 is out of the allocation and its agent,
    told to leave, exits 0 with its line while the others run on (no count of steps or seconds asserted: the test
    waits for the line, then ends the run)."""
    import signal
    import time

    path = short_mission(tmp_path)
    sc = load_scenario(str(path))
    out = tmp_path / "out"
    launcher = mrta_child(
        ["launch", str(path), "--realtime", "--mode", "baseline", "--viewer", "none", "--out", str(out)]
        + ["--grace", str(grace), "--steps", str(20 * sc.steps)],  # long enough for any load: the test ends it
        "launch",
    )
    while not any("agent r4 left the team" in line for line in launcher.err):
        assert launcher.running, launcher.stderr[-3000:]
        time.sleep(0.2)
    assert launcher.running  # the team runs on without it
    assert launcher.stop(signal.SIGINT, 2 * grace) == 130, launcher.stderr[-3000:]
    err = launcher.stderr
    assert "removed from the team" in err and "r4 exited with status" not in err, err[-3000:]
    data = load_trace(out / "trace.csv")
    robots, t = data["robot"], data["t"]
    assert t[robots == "r4"].max() < 6.0 <= t.max()  # in the allocation up to its event's time, never after
    assert {"r1", "r2", "r3"} <= set(robots[t >= 6.0])
