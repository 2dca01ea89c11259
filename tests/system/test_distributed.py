"""The distributed system: real processes over a loopback zenoh router, multicast and gossip off.

- lock-step equivalence: `mrta launch --steps N` (router, learner, one agent per
  robot, allocator) writes the embedded run's trace.csv, every numeric column to
  1e-9 and every text column equal, for exp1 and exp2 in both modes (the robust
  mode with the real learner serving the a-priori models);
- real time: exp1 across processes completes its tasks, stated as: the energy sum
  falls by at least 90 % (the embedded run needs ~12 s of its 120 s for that), with
  no collision; the run lasts until then (at most the scenario's horizon), so a
  loaded machine makes it later, never makes it fail;
- team changes and faults during a lock-step run: a robot killed with -9 leaves
  the next step and rejoins when restarted; the learner killed and restarted:
  the allocator keeps commanding (last Psi, then nominal, then Psi again);
  malformed payloads on the state and psi topics are counted and dropped;
- clean shutdown: Ctrl-C (SIGINT) to the launcher stops every process (its
  children on SIGTERM, status 0), none killed, no orphans, and the launcher exits
  130; a lone agent and router stop on SIGTERM (0) and SIGINT (130) the same way
  (no time bound: conftest.GRACE is a hang guard).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from kit import READY_GUARD

from mrta.config import load_scenario
from mrta.launch.supervisor import shutdown
from mrta.run.embedded import run_embedded
from mrta.run.trace import energy_sum_series, load_trace
from mrta.wire import Keys, RobotState, encode
from mrta.wire.timing import Timing

CLI = [sys.executable, "-m", "mrta.cli"]
TOL = 1e-9
LOCKSTEP_STEPS = 300
DONE = 0.1  # real time: "completes its tasks" is the energy sum below DONE of its start


def _short(name: str, steps: int):
    sc = load_scenario(name)
    return replace(sc, duration=steps * sc.dt)


def assert_same_trace(got: dict, ref: dict, tol: float = TOL) -> float:
    """Every column of two traces: text equal, numbers within tol. Returns the largest difference."""
    assert len(got["step"]) == len(ref["step"]), (len(got["step"]), len(ref["step"]))
    worst = 0.0
    for col, v in ref.items():
        if col.startswith("_"):
            continue
        assert col in got, col
        if v.dtype == object:
            assert np.array_equal(v, got[col]), col
        else:
            d = float(np.max(np.abs(v.astype(float) - got[col].astype(float)))) if len(v) else 0.0
            assert d <= tol, f"{col}: max abs diff {d:.3g}"
            worst = max(worst, d)
    return worst


# --- real processes ------------------------------------------------------------------------------

# s the launcher gives its children after SIGINT (--grace): a hang guard like conftest.GRACE, not its 2 s
LAUNCH_GRACE = "30"


def _launch(args, env, timeout=240):
    proc = subprocess.run(
        CLI + ["launch", "--grace", LAUNCH_GRACE] + args, capture_output=True, text=True, env=env, timeout=timeout
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc


@pytest.mark.parametrize(
    "name,mode",
    [
        ("exp1", "robust"),
        ("exp1", "baseline"),
        ("exp2", "robust"),
        ("exp2", "baseline"),
        ("track", "baseline"),
        ("capabilities", "baseline"),
    ],
)  # track: a moving goal; capabilities: head counts, requirements, an idle robot
def test_lockstep_trace_equals_the_embedded_run(tmp_path, name, mode, child_env):
    proc = _launch(
        [name, "--mode", mode, "--viewer", "none", "--steps", str(LOCKSTEP_STEPS), "--out", str(tmp_path)], child_env
    )
    assert "killed" not in proc.stderr and "exited with status" not in proc.stderr, proc.stderr[-3000:]
    ref = run_embedded(_short(name, LOCKSTEP_STEPS), mode, 0)
    got = load_trace(tmp_path / "trace.csv")
    assert assert_same_trace(got, ref.trace.arrays()) <= TOL
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == LOCKSTEP_STEPS and summary["mode"] == mode and summary["interrupted"] is False
    safety = {k: v for k, v in summary["safety"].items() if k != "filter_fallbacks"}
    assert safety == ref.violations and summary["safety"]["filter_fallbacks"] == ref.filter_fallbacks
    ev = summary["allocator_events"]
    assert ev["state_timeouts"] == 0 and ev["psi_timeouts"] == 0 and ev["dropped"] == {}
    assert ev["psi_last_used"] == 0 and ev["psi_nominal"] == 0  # robust: the learner's Psi every step
    for f in ("trace.csv", "summary.json", "recording.rrd", "energy.png"):
        assert (tmp_path / f).stat().st_size > 1000, f


class EnergyWatch:
    """The team's energy sum (sum over robots of V of the held task, squared, as in the trace) as a client hears
    it: the newest state of each robot and the newest allocation's held tasks (thread-safe)."""

    def __init__(self, session, scenario):
        from mrta.wire import Allocation, decode

        self.models = dict(zip(scenario.robot_ids, scenario.models()))
        self.tasks, self.task_ids = scenario.task_set(), list(scenario.task_ids)
        self.lock, self.x, self.held = threading.Lock(), {}, {}
        keys = Keys()

        def on_state(sample):
            m = decode(sample.payload.to_bytes(), RobotState, str(sample.key_expr))
            with self.lock:
                self.x[m.robot] = np.array(m.x)

        def on_alloc(sample):
            m = decode(sample.payload.to_bytes(), Allocation, str(sample.key_expr))
            with self.lock:
                self.held.update(zip(m.robots, m.top))

        session.declare_subscriber(keys.all_states, on_state)
        session.declare_subscriber(keys.allocation, on_alloc)

    def energy_sum(self) -> float | None:
        """None until every robot's state and held task were heard."""
        from mrta.allocator.rows import energies

        with self.lock:
            x, held = dict(self.x), dict(self.held)
        if set(held) != set(self.models) or set(x) != set(self.models) or "" in held.values():
            return None
        return float(
            sum(energies(self.models[r], x[r], self.tasks)[self.task_ids.index(held[r])] ** 2 for r in self.models)
        )


def test_realtime_exp1_completes_its_tasks(tmp_path, mrta_child, grace):
    """Real-time exp1 across processes brings the energy sum below DONE of its start, with no collision.

    The run lasts until it is done, not a number of seconds: a loaded machine makes the robots stop by their
    watchdogs now and then (a correct reaction to late commands), so they get there later. It ends on the
    first of: this test's client hears the energy sum below 0.6 DONE of its start (then Ctrl-C), or the
    scenario's whole horizon of steps (the claim then fails on the trace). The assertions are on the trace
    the allocator wrote (its states, its clock): the median over its last second of steps (two robots sharing
    a task near its goal make the sum wobble from step to step by ~+-30 %). A quiet machine is done in ~20 s;
    at load 100 on 2 cores it took 60-90 s."""
    from mrta.wire.session import loopback_endpoint

    sc = load_scenario("exp1")
    ep = loopback_endpoint()
    launcher = mrta_child(
        [
            "launch",
            "exp1",
            "--realtime",
            "--viewer",
            "none",
            "--steps",
            str(sc.steps),
            "--listen",
            ep,
            "--out",
            str(tmp_path),
            "--grace",
            str(grace),
        ],
        "launch",
    )
    while not any("allocator ready" in line for line in launcher.out):  # the launcher's own ready waits bound it
        assert launcher.running, launcher.stderr[-3000:]
        time.sleep(0.1)
    with _client(ep) as s:
        watch = EnergyWatch(s, sc)
        e0 = None
        while launcher.running:  # the whole horizon's steps at most: the launcher ends the run then
            e = watch.energy_sum()
            e0 = e if e0 is None else e0
            if e is not None and e <= 0.6 * DONE * e0:
                break
            time.sleep(0.1)
    interrupted = launcher.running
    assert _stop(launcher, signal.SIGINT, grace=2 * grace) == 130, launcher.stderr[-3000:]
    data = load_trace(tmp_path / "trace.csv")
    summary = json.loads((tmp_path / "summary.json").read_text())
    t, e = energy_sum_series(data)
    end = float(np.median(e[t >= t[-1] - 1.0]))
    print(f"energy sum {e[0]:.3g} -> {end:.3g} in {len(t)} steps, {t[-1]:.1f} s (interrupted: {interrupted})")
    assert end <= DONE * e[0], f"energy sum {e[0]:.3g} -> {end:.3g} in the whole horizon"
    assert summary["interrupted"] is interrupted and summary["steps"] == len(t)
    # real time: step k starts at its grid point of the wall clock, (k + 1) dt after the start, or at most the
    # event schedule's early window before it (once every state of the step is in), never earlier
    early = Timing.of(sc.dt).event_early
    assert np.all(t >= (np.arange(len(t)) + 1) * sc.dt - early - 1e-6)
    assert summary["safety"]["collisions"] == 0 and not summary["nan_in_trace"]
    assert sorted(set(data["robot"])) == ["r1", "r2", "r3", "r4"]


def _client(ep):
    import zenoh

    from mrta.wire.session import zenoh_config

    return zenoh.open(zenoh_config("client", [ep]))


def test_team_changes_and_learner_restart_during_a_lockstep_run(tmp_path, router, mrta_child):
    """kill -9 of a robot: out within a step or two; restarted: back in; learner killed and restarted."""
    from mrta.wire import Allocation, decode

    ep, _ = router
    steps = 1500
    zen = ["--connect", ep]
    allocs: queue.Queue = queue.Queue()
    keys = Keys()
    procs = []
    with _client(ep) as s:
        s.declare_subscriber(keys.allocation, lambda smp: allocs.put(decode(smp.payload.to_bytes(), Allocation)))
        try:
            learner = mrta_child(["learner", "--scenario", "exp1"] + zen, "learner")
            agents = {
                r: mrta_child(["agent", "--id", r, "--scenario", "exp1"] + zen, r) for r in ("r1", "r2", "r3", "r4")
            }
            procs += [learner, *agents.values()]
            for p in procs:
                p.wait_ready(READY_GUARD)
            alloc = mrta_child(
                [
                    "allocator",
                    "--scenario",
                    "exp1",
                    "--steps",
                    str(steps),
                    "--out",
                    str(tmp_path),
                    "--psi-max-age",
                    "0.3",
                ]
                + zen,
                "allocator",
            )
            procs.append(alloc)
            alloc.wait_ready(READY_GUARD)

            def until(pred, timeout=60):
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    a = allocs.get(timeout=timeout)
                    if pred(a):
                        return a
                pytest.fail("condition not reached")

            until(lambda a: a.step >= 50)
            agents["r4"].kill()  # kill -9
            k_kill = until(lambda a: True).step
            gone = until(lambda a: "r4" not in a.robots)
            assert gone.step <= k_kill + 2, (k_kill, gone.step)
            until(lambda a: a.step >= gone.step + 20)
            learner.kill()
            junk = [
                (keys.state("r1"), b"\xff"),
                (keys.state("r9"), b"{}"),
                (keys.psi("r2"), b""),
                (keys.psi("r3"), encode(RobotState("r3", 1, 1, 0.0, "unicycle", [0, 0, 0], [0, 0, 0], [0, 0]))),
                (keys.state("r2"), encode(RobotState("r1", 1, 1, 0.0, "unicycle", [0, 0, 0], [0, 0, 0], [0, 0]))),
            ]
            for key, payload in junk:
                s.put(key, payload)
            until(lambda a: a.step >= gone.step + 60)  # > 0.3 s of simulated time without Psi: nominal
            agents["r4"] = mrta_child(["agent", "--id", "r4", "--scenario", "exp1"] + zen, "r4 again")
            learner = mrta_child(["learner", "--scenario", "exp1"] + zen, "learner again")
            procs += [agents["r4"], learner]
            back = until(lambda a: "r4" in a.robots)
            assert back.robots == ("r1", "r2", "r3", "r4")
            assert alloc.proc.wait(120) == 0, alloc.stderr[-3000:]
        finally:
            shutdown(procs)
    summary = json.loads((tmp_path / "summary.json").read_text())
    ev = summary["allocator_events"]
    assert summary["steps"] == steps
    assert ev["robots_left"] == 1 and ev["robots_joined"] == 5
    assert ev["psi_last_used"] > 0 and ev["psi_nominal"] > 0
    assert sum(ev["dropped"].values()) >= len(junk), ev["dropped"]
    err = alloc.stderr
    assert "robot r4 left" in err and "Psi from the learner again" in err
    data = load_trace(tmp_path / "trace.csv")
    r4_steps = data["step"][data["robot"] == "r4"]
    assert 0 < len(r4_steps) < steps and r4_steps.max() == steps - 1  # out, and back in at the end
    assert np.sum(data["step"] == steps - 1) == 4


def _stop(child, sig, grace=None) -> int:
    """`sig`; the exit status (-9 and `killed` if it was still running after its grace, the hang guard).

    No bound on how fast: the time is printed for reading (~0.3 s quiet, several s at load 14)."""
    rc = child.stop(sig, grace)
    print(f"{child.name} exited {child.stop_seconds} s after {signal.Signals(sig).name}")
    return rc


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_ctrl_c_stops_every_process_and_exits_130(tmp_path, mrta_child, child_pids, grace):
    launcher = mrta_child(
        ["launch", "exp1", "--viewer", "none", "--out", str(tmp_path), "--grace", str(grace)], "launch"
    )
    deadline = time.monotonic() + 120
    while not any("allocator ready" in line for line in launcher.out):
        assert launcher.running, launcher.stderr[-3000:]
        assert time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(2.0)  # let it run some steps
    kids = child_pids(launcher.proc.pid)
    assert len(kids) == 6  # learner, 4 agents, allocator
    assert _stop(launcher, signal.SIGINT, grace=2 * grace) == 130, launcher.stderr[-3000:]  # its children: `grace`
    err = launcher.stderr
    assert "killed" not in err and "exited with status" not in err, err[-3000:]
    assert [k for k in kids if _alive(k)] == []
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and 0 < summary["steps"] < load_scenario("exp1").steps
    assert len(load_trace(tmp_path / "trace.csv")["step"]) == 4 * summary["steps"]


def test_lone_agent_and_router_exit_0_on_sigterm_130_on_sigint(router, mrta_child):
    from mrta.wire.session import loopback_endpoint

    ep, _ = router
    for sig in (signal.SIGTERM, signal.SIGINT):
        agent = mrta_child(["agent", "--id", "r1", "--scenario", "exp1", "--realtime", "--connect", ep], "agent")
        agent.wait_ready(READY_GUARD)
        time.sleep(0.3)  # in its loop, the watchdog holding it at zero velocity
        assert _stop(agent, sig) == (130 if sig == signal.SIGINT else 0) and not agent.killed, agent.stderr[-2000:]
    r = mrta_child(["router", "--listen", loopback_endpoint()], "router").wait_ready(READY_GUARD)
    assert _stop(r, signal.SIGINT) == 130 and not r.killed


def test_lockstep_with_batteries_is_the_embedded_run_exactly(tmp_path, child_env):
    """persistent.toml (docs/method.md sec. 13): the charges travel in the robots' states and the barrier rows,
    the charging robot's lock and the charge column of the trace come out exactly as embedded (max difference 0)."""
    steps = 300  # r1 starts below its barrier's level: it leaves for the station within these
    proc = _launch(
        ["persistent", "--mode", "baseline", "--viewer", "none", "--steps", str(steps), "--out", str(tmp_path)],
        child_env,
    )
    assert "killed" not in proc.stderr, proc.stderr[-3000:]
    ref = run_embedded(_short("persistent", steps), "baseline", 0).trace.arrays()
    got = load_trace(tmp_path / "trace.csv")
    assert "charge" in got and "station" in set(ref["task"].tolist())
    assert assert_same_trace(got, ref, tol=0.0) == 0.0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["allocator_events"]["dropped"] == {}
