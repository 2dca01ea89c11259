"""mrta.learner.refit: background refits (AsyncRefitter) and refits scheduled by step (SteppedLearner); per-kind models.

The stream: a unicycle driving random waypoints through a slope (|p_x| <= 0.4,
u_d = u + 0.02 cos(theta) [1, 0]). Run with OPENBLAS_NUM_THREADS=1.
"""

import threading
import time

import numpy as np
import pytest

from mrta.learner.apriori import waypoint_drive
from mrta.learner.gp import DisturbanceGP
from mrta.learner.online import OnlineLearner
from mrta.learner.refit import AsyncRefitter, SteppedLearner
from mrta.sim.robots import Unicycle
from mrta.sim.world import DisturbanceRegion, World

DT = 0.033


def stream(steps, seed=0):
    """(x where u acted, u applied, xdot measured, None) of a waypoint drive through the slope."""
    rng = np.random.default_rng(seed)
    m = Unicycle()
    world = World(
        ["r"],
        [m],
        [m.state_from_output(rng.uniform(-1.2, 1.2, 2) * [1, 0.6], rng.uniform(-3, 3))],
        [DisturbanceRegion(-0.4, 0.4, -1.0, 1.0, 0.02)],
    )
    for x, res in waypoint_drive(m, world, [-1.2, -0.72], [1.2, 0.72], rng, DT, steps):
        yield x, res.u_applied[0], res.xdot[0] + rng.normal(0.0, 0.002, 3), None


def _filled(n=300, seed=0, **kw) -> OnlineLearner:
    learner = OnlineLearner({"r1": "unicycle"}, **kw)
    for x, u, xdot, _ in stream(n, seed=seed):
        learner.add("r1", x, u, xdot)
    return learner


def test_async_refitter_fits_off_the_callers_thread_and_poll_installs():
    learner = _filled()
    threads = []
    with AsyncRefitter(learner, on_fit=lambda job, model, s: threads.append(threading.current_thread())) as rf:
        assert not rf.busy and rf.poll() == []
        refit = rf.submit(learner.plan())
        assert rf.busy
        deadline = time.monotonic() + 60
        while not refit.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert learner.model("r1")[1] == 0  # finished, but not installed until the caller polls
        assert rf.poll() == ["r1"] and not rf.busy
    model, version = learner.model("r1")
    assert version == 1 and model.n_samples == len(refit.jobs[0].X)
    assert threads == [threading.current_thread()]  # on_fit runs on the caller's thread (the poll)
    assert learner.stats()["r1"]["last_fit"]["n_samples"] == model.n_samples
    x = np.array([0.0, 0.0, 0.0])  # the same model as a synchronous fit of the same job
    assert np.array_equal(model.psi(x), refit.jobs[0].run().psi(x))


def test_async_refitter_result_does_not_install_and_a_failed_fit_keeps_the_old_model():
    learner = _filled()
    errors = []
    rf = AsyncRefitter(learner, on_error=lambda job, exc: errors.append((job.key, type(exc).__name__)))
    try:
        (job,) = learner.plan()
        models = rf.result(rf.submit([job]), timeout=60)
        assert list(models) == ["r1"] and learner.model("r1")[1] == 0 and not rf.busy
        learner.swap(models)

        class Broken:  # a job whose fit raises (e.g. a LinAlgError)
            key, n_samples, optimize = "r1", 1, False

            def run(self):
                raise np.linalg.LinAlgError("not positive definite")

        rf.submit([Broken()])
        deadline = time.monotonic() + 60  # a hang guard
        while rf.busy and time.monotonic() < deadline:
            rf.poll()
            time.sleep(0.01)
        assert errors == [("r1", "LinAlgError")] and rf.errors == 1
        assert learner.model("r1")[1] == 1  # still the model that was installed
    finally:
        rf.close()
    with pytest.raises(RuntimeError):
        rf.submit([])


def test_async_refitter_result_times_out_and_close_cancels_queued_fits():
    learner = _filled()
    gate = threading.Event()

    class Slow:
        key, n_samples, optimize = "r1", 1, False

        def run(self):
            gate.wait(10)
            return DisturbanceGP(learner.model("r1")[0].config)

    rf = AsyncRefitter(learner)
    first = rf.submit([Slow()])
    queued = rf.submit(learner.plan())
    with pytest.raises(TimeoutError):
        rf.result(first, timeout=0.05)
    rf.close()
    gate.set()
    assert queued.futures[0].cancelled()


def _drive(stepped: SteppedLearner, robots, steps: int, seed: int = 0):
    """Feed one stream per robot as a lock-step team does (offer step k, then Psi at step k); Psi per step."""
    streams = [stream(steps + 1, seed=seed + i) for i in range(len(robots))]
    out = []
    prev = [None] * len(robots)
    for k in range(steps):
        samples = [next(s) for s in streams]  # (x where u acted, u, xdot, D)
        xs = []
        for i, rid in enumerate(robots):
            x, u, xdot, _ = samples[i]
            if prev[i] is not None:  # the state of step k carries the interval k-1 -> k
                stepped.offer(rid, k, x, *prev[i])
            prev[i] = (u, xdot)
            xs.append(x)
        out.append(
            [(stepped.psi(rid, k, x).model_version, stepped.psi(rid, k, x).vertices) for rid, x in zip(robots, xs)]
        )
    return out


def test_a_refit_started_at_step_k_is_used_from_step_k_plus_d():
    learner = OnlineLearner({"r1": "unicycle"}, refit_samples=10)
    stepped = SteppedLearner(learner, delay=7, period=1000, dt=DT)
    versions, planned = [], {}
    streamed = stream(400, seed=0)
    prev = None
    for k in range(400):
        x, u, xdot, _ = next(streamed)
        if prev is not None:
            stepped.offer("r1", k, x, *prev)
        prev = (u, xdot)
        planned.update(stepped.pending())
        versions.append(stepped.psi("r1", k, x).model_version)
    changes = [k for k in range(1, 400) if versions[k] != versions[k - 1]]
    assert len(changes) >= 3
    assert sorted(planned)[: len(changes)] == changes  # each new version appears exactly at its ready step
    assert all(k - 7 >= 0 for k in changes)


def test_stepped_learning_is_the_same_inline_and_on_a_background_thread():
    """The schedule, not the machine, decides which model answers which step."""
    robots = ["r1", "r2"]

    def go(refitter_factory):
        learner = OnlineLearner({r: "unicycle" for r in robots}, refit_samples=15, share="kind")
        refitter = refitter_factory(learner)
        try:
            return _drive(SteppedLearner(learner, delay=2, period=40, dt=DT, refitter=refitter), robots, 500)
        finally:
            if refitter is not None:
                refitter.close()

    inline, threaded = go(lambda lrn: None), go(AsyncRefitter)
    assert [[v for v, _ in step] for step in inline] == [[v for v, _ in step] for step in threaded]
    assert all(np.array_equal(a, b) for sa, sb in zip(inline, threaded) for (_, a), (_, b) in zip(sa, sb))
    assert inline[-1][0][0] >= 5  # it learned


def test_the_first_state_offered_for_a_step_counts():
    learner = OnlineLearner({"r1": "unicycle"})
    stepped = SteppedLearner(learner, dt=DT)
    stepped.offer("r1", 1, [0.1, 0.0, 0.0], [0.1, 0.0], [0.1, 0.0, 0.0])
    assert learner.stats()["r1"]["offered"] == 1  # the only robot: step 1 is closed at once
    stepped.offer("r1", 1, [0.5, 0.5, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0])  # a re-published, "stopped" copy
    stepped.offer("r1", 0, [0.5, 0.5, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0])  # step 0: no interval behind it
    assert learner.stats()["r1"]["offered"] == 1
    with pytest.raises(KeyError):
        stepped.offer("nobody", 2, [0.0, 0.0, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        SteppedLearner(learner, delay=0)


def test_a_kind_model_is_fed_by_every_robot_of_the_kind():
    """r2 never enters the slope; with share="kind" its model knows the slope from r1's samples."""

    def learn(share):
        learner = OnlineLearner({"r1": "unicycle", "r2": "unicycle", "q1": "single_integrator"}, share=share)
        for x, u, xdot, _ in stream(3000, seed=0):
            learner.add("r1", x, u, xdot)
        flat = np.array([1.2, 0.5, np.pi])  # far from the slope (|p_x| <= 0.4)
        for _ in range(30):
            learner.add(
                "r2", flat + np.random.default_rng(len(learner.keys)).normal(0, 0.05, 3), [0.0, 0.0], [0.0, 0.0, 0.0]
            )
        learner.swap(learner.refit())
        return learner

    per_robot, per_kind = learn("robot"), learn("kind")
    assert per_robot.keys == ["r1", "r2", "q1"] and per_kind.keys == ["unicycle", "single_integrator"]
    assert per_kind.key_of("r2") == "unicycle" and per_kind.stats()["r2"]["model"] == "unicycle"
    inside = np.array([0.0, 0.0, 0.0])  # heading +x inside the slope: D = (0.02, 0, 0)
    kind_box, robot_box = per_kind.psi("r2", inside).vertices[:, 0], per_robot.psi("r2", inside).vertices[:, 0]
    assert 0 < kind_box.min() <= 0.02 <= kind_box.max() + 0.005  # the push along +x, learned from r1
    assert robot_box.min() < 0 < robot_box.max()  # r2's own model: the prior there, zero inside its box
    assert np.array_equal(per_kind.psi("r2", inside).vertices, per_kind.psi("r1", inside).vertices)
    assert per_kind.psi("q1", [0.0, 0.0]).model_version == 0  # its own kind's model, never fed
    with pytest.raises(ValueError):
        OnlineLearner({"r1": "unicycle"}, share="team")


def test_the_learner_package_exports_the_online_api():
    from mrta import learner

    assert (learner.OnlineLearner, learner.AsyncRefitter, learner.SteppedLearner) == (
        OnlineLearner,
        AsyncRefitter,
        SteppedLearner,
    )
    with pytest.raises(AttributeError):
        learner.NoSuchThing  # noqa: B018 (reading it is the test)


def test_apriori_models_per_kind_pool_the_drives_of_all_robots_of_the_kind():
    from mrta.learner.apriori import train_team
    from mrta.sim.robots import SingleIntegrator

    models = [Unicycle(), Unicycle(), SingleIntegrator()]
    region = [DisturbanceRegion(-0.4, 0.4, -1.0, 1.0, 0.02)]
    kw = dict(steps=300, seed=0, dt=DT, capacity=60, k_c=2.0, d_max=0.1)
    per_robot = train_team(["r1", "r2", "q1"], models, region, share="robot", **kw)
    per_kind = train_team(["r1", "r2", "q1"], models, region, share="kind", **kw)
    assert per_kind["r1"] is per_kind["r2"] and per_kind["q1"] is not per_kind["r1"]
    assert per_robot["r1"] is not per_robot["r2"]
    assert per_kind["r1"].n_samples <= 60  # one buffer of the capacity, holding samples of both drives
    kept = {tuple(row) for row in per_kind["r1"].X}
    for rid in ("r1", "r2"):
        assert kept & {tuple(row) for row in per_robot[rid].X}, rid
    x = np.array([0.6, 0.2, 0.3])  # the single integrator's model is its own, from its own drive
    assert np.array_equal(per_kind["q1"].psi(x[:2]), per_robot["q1"].psi(x[:2]))
