"""`mrta learner` as a real process behind a real zenoh router on loopback.

The router is a router-mode session in this process (zenoh_config.open_router) on a free
port; the test talks to the learner through a client session; multicast and gossip
scouting are off everywhere. The learner is `python -m mrta.cli learner ...`.
A-priori mode: Psi equals disturbance_models(exp1, 0)[robot].psi(x) exactly, for the step
it answers; garbage, spoofed, unknown-robot and NaN states get no Psi, and the process
keeps serving. Online mode: zero Psi at first, a non-zero box after a few hundred samples
from inside the slope. SIGINT -> exit 130 by itself (not killed), with its stats line.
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

import msgpack
import numpy as np
import pytest
import zenoh
from kit import CHILD_GUARD, FakeSample, wait_matched

from mrta.config import load_scenario
from mrta.learner.apriori import waypoint_drive
from mrta.sim.robots import Unicycle
from mrta.sim.world import World
from mrta.wire import Heartbeat, Keys, Psi, RobotState, decode_sample, encode
from mrta.wire.session import loopback_endpoint, put_options, zenoh_config

pytestmark = pytest.mark.timeout(300)
KEYS = Keys("default")
# s a test waits for an answer (or a thread, or a refit) before it fails: a hang guard, never a speed bound
# (answers take ms quiet; at load 14 on 2 cores, with a fit running, seconds)
HANG_GUARD = 30.0


def start_learner(mrta_child, endpoint, *extra):
    """The learner subprocess (`mrta learner --scenario exp1`), stdout and stderr kept."""
    return mrta_child(["learner", "--scenario", "exp1", "--connect", endpoint, *extra], "learner")


def interrupt(learner) -> int:
    """SIGINT; the exit status (-9 if it was still running after the hang guard, conftest.GRACE, and killed).

    No bound on how fast: the time printed is for reading (0.2 s quiet, several s at load 14)."""
    rc = learner.stop(signal.SIGINT)
    print(f"learner exited {learner.stop_seconds} s after SIGINT")
    return rc


class Client:
    """A test client: publishes states, collects Psi (by (robot, step)) and heartbeats."""

    def __init__(self, session):
        self.session = session
        self.psi: queue.Queue = queue.Queue()
        self.heartbeats: queue.Queue = queue.Queue()
        session.declare_subscriber(KEYS.all_psi, self._on_psi)
        session.declare_subscriber(KEYS.all_heartbeats, self._on_hb)
        self.pubs = {}

    def _on_psi(self, sample):
        self.psi.put((time.perf_counter(), decode_sample(sample, Psi)))

    def _on_hb(self, sample):
        self.heartbeats.put(decode_sample(sample, Heartbeat))

    def put_raw(self, robot_key: str, payload: bytes):
        if robot_key not in self.pubs:
            self.pubs[robot_key] = self.session.declare_publisher(
                KEYS.state(robot_key), **put_options("state", lockstep=True)
            )
            wait_matched(self.pubs[robot_key])  # a put before the router routes it to the learner is lost
        self.pubs[robot_key].put(payload)

    def put(self, state: RobotState, key_robot: str | None = None):
        self.put_raw(key_robot or state.robot, encode(state))

    def wait_psi(self, robot: str, step: int, timeout=HANG_GUARD, seen=None) -> tuple[float, Psi]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                t, msg = self.psi.get(timeout=0.05)
            except queue.Empty:
                continue
            if seen is not None:
                seen.append(msg)
            if (msg.robot, msg.step) == (robot, step):
                return t, msg
        raise AssertionError(f"no Psi for {robot} step {step}")

    def request(self, state: RobotState, timeout=HANG_GUARD, seen=None) -> tuple[float, Psi]:
        t0 = time.perf_counter()
        self.put(state)
        t, msg = self.wait_psi(state.robot, state.step, timeout, seen)
        return t - t0, msg


def stats_of(stderr: str) -> dict:
    """The learner's exit line `learner: INFO stats {...}`."""
    (line,) = [ln for ln in stderr.splitlines() if " stats {" in ln]
    return json.loads(line.split(" stats ", 1)[1])


def state(step, x, robot="r1", xdot=(0.0, 0.0, 0.0), u=(0.0, 0.0)):
    return RobotState(robot, step, step, step * 0.033, "unicycle", tuple(x), tuple(xdot), tuple(u))


def jump() -> None:
    """Let the learner's track of a robot lapse (mrta.wire.bounds.TRACK_TIMEOUT): the next state may be anywhere.

    A robot cannot jump across the arena from one state to the next; a test that probes far-apart
    states of one robot waits this long in between, as a robot restarted elsewhere would."""
    from mrta.wire.bounds import TRACK_TIMEOUT

    time.sleep(TRACK_TIMEOUT + 0.05)


def connect(client: Client, first_step: int, x=(0.3, 0.2, 1.0), xdot=(0.0, 0.0, 0.0)) -> int:
    """Resend until the learner's subscription has propagated; returns the next free step."""
    step = first_step
    deadline = time.monotonic() + 2 * HANG_GUARD
    while time.monotonic() < deadline:
        try:
            client.request(state(step, x, xdot=xdot), timeout=0.3)
            return step + 1
        except AssertionError:
            step += 1
    raise AssertionError("the learner never answered")


@pytest.fixture
def network(router):
    ep, _ = router
    with zenoh.open(zenoh_config("client", [ep])) as session:
        yield ep, Client(session)


@pytest.fixture(scope="module")
def apriori():
    from mrta.run.embedded import disturbance_models

    return disturbance_models(load_scenario("exp1"), 0)


def test_apriori_psi_is_the_embedded_models_and_bad_states_are_dropped(network, mrta_child, apriori):
    ep, client = network
    learner = start_learner(mrta_child, ep)  # the first a-priori call trains the models (~10 s, then cached)
    try:
        learner.wait_ready(120.0)
        # liveliness token of the learner
        deadline, alive = time.monotonic() + HANG_GUARD, []
        while not alive and time.monotonic() < deadline:
            alive = [
                str(r.ok.key_expr)
                for r in client.session.liveliness().get(KEYS.all_alive("learner"), timeout=2)
                if r.ok is not None
            ]
        assert len(alive) == 1 and alive[0].startswith(KEYS.alive("learner", "learner", "x")[:-1])

        step = connect(client, 0)
        rng = np.random.default_rng(0)
        latencies = []
        x = (0.3, 0.2, 1.0)
        for k in range(60):  # a random walk (a robot moves at most ~7 mm per state), any heading
            x = (x[0] + rng.uniform(-0.015, 0.015), x[1] + rng.uniform(-0.015, 0.015), rng.uniform(-np.pi, np.pi))
            lat, msg = client.request(state(step + k, x))
            latencies.append(lat)
            want = apriori["r1"].psi(np.array(x))
            assert msg.robot == "r1" and msg.step == step + k and msg.x == x
            assert np.array_equal(np.array(msg.vertices), want)  # bit-identical
            assert msg.model_version == 0 and msg.n_samples == apriori["r1"].n_samples
        step += 60
        # inside the slope the a-priori box is not zero
        jump()
        assert np.abs(np.array(client.request(state(step, (-1.0, 0.0, 0.0)))[1].vertices)).max() > 0.01
        step += 1
        # another robot, another key
        _, msg = client.request(state(step, (0.9, -0.3, 2.0), robot="r3"))
        assert msg.robot == "r3"
        assert np.array_equal(np.array(msg.vertices), apriori["r3"].psi(np.array([0.9, -0.3, 2.0])))
        step += 1

        bad_steps = list(range(step, step + 5))
        client.put_raw("r1", b"\x00garbage\xff")  # undecodable
        # spoofed: r1's payload on r2's key
        client.put(state(bad_steps[0], (0.1, 0.1, 0.1), robot="r1"), key_robot="r2")
        client.put(state(bad_steps[1], (0.1, 0.1, 0.1), robot="r9"))  # not a robot of the scenario
        nan = {
            "v": 2,
            "type": "robot_state",
            "robot": "r1",
            "step": bad_steps[2],
            "seq": bad_steps[2],
            "t": 0.0,
            "kind": "unicycle",
            "x": [float("nan"), 0.0, 0.0],
            "xdot": [0.0, 0.0, 0.0],
            "u": [0.0, 0.0],
        }
        client.put_raw("r1", msgpack.packb(nan))  # non-finite
        wrong_kind = {
            "v": 2,
            "type": "robot_state",
            "robot": "r1",
            "step": bad_steps[3],
            "seq": bad_steps[3],
            "t": 0.0,
            "kind": "single_integrator",
            "x": [0.0, 0.0],
            "xdot": [0.0, 0.0],
            "u": [0.0, 0.0],
        }
        client.put_raw("r1", msgpack.packb(wrong_kind))  # r1 is a unicycle
        client.put_raw("r1", b"")  # empty
        seen: list = []
        time.sleep(0.3)
        _, msg = client.request(state(bad_steps[4], (-1.0, 0.01, -1.0)), seen=seen)  # still serving
        assert np.array_equal(np.array(msg.vertices), apriori["r1"].psi(np.array([-1.0, 0.01, -1.0])))
        time.sleep(0.3)
        while not client.psi.empty():
            seen.append(client.psi.get()[1])
        assert not [m for m in seen if m.step in bad_steps[:4]]
        assert learner.proc.poll() is None
        hb = client.heartbeats.get(timeout=HANG_GUARD)
        assert (hb.name, hb.role) == ("learner", "learner")

        assert interrupt(learner) == 130 and not learner.killed, learner.stderr
        stats = stats_of(learner.stderr)
        for reason in (
            "state:undecodable",
            "state:spoofed",
            "state:unknown_robot",
            "state:non_finite",
            "state:out_of_range",
            "state:empty",
        ):
            assert stats["drops"].get(reason, 0) >= 1, (reason, stats["drops"])
        assert stats["errors"] == 0
        print(
            "apriori round trip ms: median {:.2f} p99 {:.2f}; in-node {}".format(
                np.median(latencies) * 1e3, np.percentile(latencies, 99) * 1e3, stats["latency"]["idle"]
            )
        )
    finally:
        learner.kill()


def slope_drive(steps, seed=0):
    """r1 on random waypoints inside exp1's slope (x in [-1.6, -0.3]): RobotStates as an agent sends them."""
    sc = load_scenario("exp1")
    m = Unicycle()
    rng = np.random.default_rng(seed)
    low, high = np.array([-1.4, -0.8]), np.array([-0.5, 0.8])
    world = World(["r1"], [m], [m.state_from_output(rng.uniform(low, high), 0.0)], sc.world_regions())
    for k, (_, res) in enumerate(waypoint_drive(m, world, low, high, rng, sc.dt, steps)):  # at 0.2 m/s
        yield k + 1, res.states[0], res.xdot[0], res.u_applied[0]


def test_online_starts_at_zero_and_learns_the_slope(network, mrta_child):
    ep, client = network
    learner = start_learner(mrta_child, ep, "--online", "--refit-every", "0.5", "--verbose")
    try:
        learner.wait_ready(120.0)  # a hang guard: a fresh process at load 20 takes tens of s
        # Inside the slope, heading +x: D = (0.02, 0, 0). The learner learns from every state,
        # so even the probes must be physics: standing still there, the slope pushes at 0.02 m/s.
        probe, push = (-1.0, 0.0, 0.0), (0.02, 0.0, 0.0)
        step = connect(client, 0, probe, push)
        _, msg = client.request(state(step, probe, xdot=push))
        assert msg.model_version == 0 and msg.n_samples == 0
        assert np.array_equal(np.array(msg.vertices), np.zeros((8, 3)))
        step += 1
        versions, latencies = [], []
        jump()
        for k, x, xdot, u in slope_drive(400):
            lat, msg = client.request(
                RobotState("r1", step + k, step + k, (step + k) * 0.033, "unicycle", tuple(x), tuple(xdot), tuple(u))
            )
            versions.append(msg.model_version)
            latencies.append(lat)
        step += 401
        assert versions == sorted(versions)  # model_version never goes back
        jump()
        deadline = time.monotonic() + 2 * HANG_GUARD  # until a refit newer than the drive's is in
        while True:
            _, msg = client.request(state(step, probe, xdot=push))
            step += 1
            V = np.array(msg.vertices)
            if msg.model_version > versions[-1] or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert msg.model_version >= 1 and msg.n_samples > 20
        assert np.abs(V).max() <= 0.10
        assert V[:, 0].max() > 0.01  # the push along +x is learned ...
        assert V[:, 0].min() <= 0.02 <= V[:, 0].max() + 0.005  # ... about its true size
        assert learner.proc.poll() is None
        assert interrupt(learner) == 130 and not learner.killed, learner.stderr
        err = learner.stderr
        assert "refit r1 on" in err
        stats = stats_of(err)
        assert stats["robots"]["r1"]["buffer"] <= load_scenario("exp1").learner.capacity
        print(
            "online round trip ms: median {:.2f} p99 {:.2f}; in-node {}; fits {}".format(
                np.median(latencies) * 1e3,
                np.percentile(latencies, 99) * 1e3,
                stats["latency"],
                {k: v for k, v in stats.items() if k.startswith("fit_")},
            )
        )
    finally:
        learner.kill()


def test_bad_arguments_are_one_line_errors(tmp_path):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    for args in (
        ["--scenario", str(bad)],
        ["--scenario", "exp1", "--refit-every", "0"],
        ["--scenario", "exp1", "--team", "no/slash"],
    ):
        r = subprocess.run(
            [sys.executable, "-m", "mrta.cli", "learner", *args],
            capture_output=True,
            text=True,
            env=env,
            timeout=CHILD_GUARD,
        )
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.startswith("mrta learner: error:"), r.stderr
    # no router to connect to: a client fails at open, also as one line
    ep = loopback_endpoint()
    r = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "learner", "--scenario", "exp1", "--online", "--connect", ep],
        capture_output=True,
        text=True,
        env=env,
        timeout=CHILD_GUARD,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr


class _Pub:
    def __init__(self):
        self.sent = []

    def put(self, payload):
        self.sent.append(payload)


def test_node_logic_in_process_without_zenoh():
    """LearnerNode with fake samples and publishers: answers, drops, trainer thread, swap, stop."""
    from mrta.learner.node import LearnerNode
    from mrta.learner.online import OnlineLearner
    from mrta.wire import DropCounter, decode

    sc = load_scenario("exp1")
    kinds = {r.id: r.kind for r in sc.robots}
    learner = OnlineLearner(kinds, refit_samples=10)
    node = LearnerNode(sc, learner, KEYS, DropCounter(), online_learner=learner, refit_every=0.1)
    pubs = {rid: _Pub() for rid in kinds}
    node.publishers.update(pubs)
    now = [100.0]  # the receiver's clock, stepped a period per state: "at once" does not depend on the load
    node.clock = lambda: now[0]
    trainer = threading.Thread(target=node.train_loop, daemon=True)
    trainer.start()
    try:
        node.on_state(FakeSample(KEYS.state("r1"), b"\xc1"))
        node.on_state(FakeSample(KEYS.state("r1"), encode(state(1, (0.0, 0.0, 0.0), robot="r2"))))
        node.on_state(FakeSample(KEYS.state("r1"), b"", kind="SampleKind.DELETE"))
        assert all(not p.sent for p in pubs.values())
        for k, x, xdot, u in slope_drive(200):
            now[0] += sc.dt
            node.on_state(
                FakeSample(
                    KEYS.state("r1"),
                    encode(RobotState("r1", k, k, k * sc.dt, "unicycle", tuple(x), tuple(xdot), tuple(u))),
                )
            )
        rt = RobotState("r1", -1, 201, 0.0, "unicycle", tuple(x), (0.02, 0.0, 0.0), (0.0, 0.0))
        now[0] += sc.dt
        node.on_state(FakeSample(KEYS.state("r1"), encode(rt)))  # a new step (-1): answered
        node.on_state(FakeSample(KEYS.state("r1"), encode(replace(rt, seq=202))))  # re-published at once: not again
        first = decode(pubs["r1"].sent[0], Psi)
        assert first.step == 1 and first.answers == 1 and first.model_version == 0
        assert len(pubs["r1"].sent) == 201 and node.skipped == 1
        deadline = time.monotonic() + 30
        while learner.model("r1")[1] == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert learner.model("r1")[1] >= 1
        now[0] += sc.dt
        node.on_state(FakeSample(KEYS.state("r1"), encode(replace(rt, seq=203, x=(x[0], x[1], x[2] + 0.1)))))
        last = decode(pubs["r1"].sent[-1], Psi)
        assert last.model_version >= 1 and last.n_samples > 0
    finally:
        node.stop.set()
        trainer.join(timeout=2 * HANG_GUARD)
    assert not trainer.is_alive()
    st = node.stats()
    assert st["drops"] == {"state:undecodable": 1, "state:spoofed": 1, "state:empty": 1}
    assert st["errors"] == 0 and st["published"] == 202
    assert st["robots"]["r1"]["offered"] >= 199 and st["latency"]["idle"]["n"] + st["latency"]["during_fit"]["n"] == 202


def test_realtime_node_refits_on_the_trainer_thread_and_answers_at_once():
    """--realtime: Psi from the current model at once; the trainer learns from a queue and swaps fits in."""
    from mrta.learner.node import LearnerNode
    from mrta.learner.online import OnlineLearner
    from mrta.wire import DropCounter, decode

    sc = load_scenario("exp1")
    learner = OnlineLearner({r.id: r.kind for r in sc.robots}, refit_samples=10)
    node = LearnerNode(sc, learner, KEYS, DropCounter(), online_learner=learner, refit_every=0.1, realtime=True)
    assert node.stepped is None
    pubs = {rid: _Pub() for rid in learner.robots}
    node.publishers.update(pubs)
    trainer = threading.Thread(target=node.train_loop, daemon=True)
    trainer.start()
    clock = [1000.0]
    node.clock = lambda: clock[0]  # the robot's states a period apart on the receiver's clock, as they come
    try:
        for k, x, xdot, u in slope_drive(200):
            clock[0] += sc.dt
            node.on_state(
                FakeSample(
                    KEYS.state("r1"),
                    encode(RobotState("r1", k, k, k * sc.dt, "unicycle", tuple(x), tuple(xdot), tuple(u))),
                )
            )
        assert len(pubs["r1"].sent) + node.skipped == 200  # answered on the callback (or skipped: one per period)
        deadline = time.monotonic() + 30

        def learned():
            with node._learn_lock:
                return learner.model("r1")[1] >= 1 and learner.stats()["r1"]["offered"] == 200

        while not learned() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert learned(), learner.stats()["r1"]
    finally:
        node.stop.set()
        trainer.join(timeout=2 * HANG_GUARD)
        node.close()
    assert not trainer.is_alive()
    st = node.stats()
    assert st["errors"] == 0 and st.get("fit_theta_kept", {}).get("n", 0) + st.get("fit_optimised", {}).get("n", 0) >= 1
    assert "schedule" not in st
    assert decode(pubs["r1"].sent[0], Psi).model_version == 0


class _ClosedPub:
    def put(self, payload):
        raise zenoh.ZError("session closed")


def test_a_state_arriving_while_the_session_closes_is_no_error_but_one_before_the_stop_is(caplog):
    """The learner stops, then closes its session: a state arriving in between cannot be answered (its put fails).
    That is the shutdown, not an error (no ERROR line for the user); the same failure while running is counted."""
    from mrta.learner.node import LearnerNode
    from mrta.learner.online import OnlineLearner
    from mrta.wire import DropCounter

    caplog.set_level("DEBUG")
    sc = load_scenario("exp1")
    learner = OnlineLearner({r.id: r.kind for r in sc.robots})
    node = LearnerNode(sc, learner, KEYS, DropCounter(), online_learner=learner, refit_every=0.1)
    node.publishers.update({r.id: _ClosedPub() for r in sc.robots})
    msg = RobotState("r1", 0, 1, 0.0, "unicycle", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0))
    node.on_state(FakeSample(KEYS.state("r1"), encode(msg)))
    assert node.errors == 1  # running: a failed answer is an error
    assert [r.levelname for r in caplog.records if "ZError: session closed" in r.getMessage()] == ["ERROR"]
    node.stop.set()
    node.on_state(FakeSample(KEYS.state("r1"), encode(replace(msg, step=1, seq=2, t=sc.dt, x=(0.001, 0.0, 0.0)))))
    assert node.errors == 1  # shutting down: not counted, no ERROR line
    assert [r.levelname for r in caplog.records if "ZError: session closed" in r.getMessage()] == ["ERROR", "DEBUG"]
