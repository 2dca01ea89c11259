"""mrta.learner.online: the online learner on a synthetic stream from a known disturbance.

A unicycle drives random waypoints through mrta.sim.world.World with the paper's slope
(u_d = u + a cos(theta) [1, 0] inside |p_x| <= 0.4), and its samples are fed in as a
learner process gets them; refits run whenever the learner says one is due.

Calibration (measured, seeds 0-5, 6000 steps, xdot measured with 2 mm/s noise): the learned
box holds the true disturbance at 91-94% of all visited states and 90-93% of the last 1000,
96-98% of those more than 5 cm from the region's edge; at the edge (a step the smooth RBF
cannot follow) only 40-55%. So the last 200 states alone (a segment that may cross the
edge) range 0.73-0.95 across seeds: the test states its thresholds on the last 1000 states.
With noiseless measurements the GP learns a near-zero noise level and rings at the edge
(64-88% of all states): hence the measurement noise, which real robots have anyway.

Run with OPENBLAS_NUM_THREADS=1.
"""

import numpy as np
import pytest

from mrta.learner.apriori import waypoint_drive
from mrta.learner.gp import DisturbanceGP
from mrta.learner.online import OnlineLearner, interval_start
from mrta.sim.robots import SingleIntegrator, Unicycle
from mrta.sim.world import Arena, DisturbanceRegion, World

REGION_X = 0.4
DT = 0.033


def stream(steps, seed=0, a=0.02, noise=0.002):
    """(x, u, xdot, D): state where u acted, applied input, measured xdot, true state-space D(x)."""
    rng = np.random.default_rng(seed)
    m, arena = Unicycle(), Arena()
    region = DisturbanceRegion(-REGION_X, REGION_X, arena.y_min, arena.y_max, a)
    low = np.array([arena.x_min, arena.y_min]) + 0.2
    high = np.array([arena.x_max, arena.y_max]) - 0.2
    world = World(["r1"], [m], [m.state_from_output(rng.uniform(low, high), rng.uniform(-np.pi, np.pi))], [region])
    for x, res in waypoint_drive(m, world, low, high, rng, DT, steps):
        push = res.u_disturbed[0, 0] - res.u_applied[0, 0]  # a cos(theta) inside, else 0
        D = push * np.array([np.cos(x[2]), np.sin(x[2]), 0.0])  # through g(x)
        yield x, res.u_applied[0], res.xdot[0] + rng.normal(0.0, noise, 3), D


def run(learner, samples, robot="r1"):
    """Feed samples, refitting whenever due (as the node's trainer does); returns visited (X, D) and fit sizes."""
    X, D, fit_sizes = [], [], []
    for x, u, xdot, d in samples:
        learner.add(robot, x, u, xdot)
        if learner.needs_refit():
            jobs = learner.plan()
            fit_sizes += [j.n_samples for j in jobs]
            learner.swap({j.key: j.run() for j in jobs})
        X.append(x)
        D.append(d)
    return np.array(X), np.array(D), fit_sizes


def inside(P, D):
    """Is D (B, n) inside the box spanned by the corners P (B, 2^n, n)?"""
    return ((P.min(axis=1) <= D) & (D <= P.max(axis=1))).all(axis=1)


@pytest.fixture(scope="module")
def slope():
    learner = OnlineLearner({"r1": "unicycle"}, k_c=2.0, d_max=0.10, capacity=200)
    X, D, sizes = run(learner, stream(6000, seed=0))
    return learner, X, D, sizes


def test_untrained_learner_gives_zero_psi():
    learner = OnlineLearner({"r1": "unicycle", "q1": "single_integrator"})
    for rid, n in (("r1", 3), ("q1", 2)):
        est = learner.psi(rid, np.zeros(n) + 0.3)
        assert est.vertices.shape == (2**n, n)
        assert np.array_equal(est.vertices, np.zeros((2**n, n)))
        assert (est.model_version, est.n_samples) == (0, 0)
    assert learner.needs_refit(1) == [] and learner.plan() == []


def test_learned_box_holds_true_disturbance(slope):
    learner, X, D, _ = slope
    model, version = learner.model("r1")
    assert version > 10 and 0 < model.n_samples <= 200
    P = learner.psi("r1", X[-1]).vertices
    assert np.array_equal(P, model.psi(X[-1]))
    ok = inside(model.psi(X), D)
    p_x = X[:, 0] + Unicycle().l_p * np.cos(X[:, 2])
    away = np.abs(np.abs(p_x) - REGION_X) > 0.05
    last = slice(-1000, None)
    # measured on this stream: 0.934 of all, 0.926 of the last 1000, 0.965 away from the edge
    assert ok[last].mean() >= 0.88
    assert ok[last][away[last]].mean() >= 0.93
    assert ok.mean() >= 0.88


def test_learned_box_is_informative(slope):
    """Not just wide: deep inside the region, heading along +-x, the x-box excludes zero."""
    learner, X, D, _ = slope
    model, _ = learner.model("r1")
    p_x = X[:, 0] + Unicycle().l_p * np.cos(X[:, 2])
    deep = (np.abs(p_x) < REGION_X - 0.1) & (np.abs(np.cos(X[:, 2])) > 0.8)
    assert deep.sum() > 100
    P = model.psi(X[deep])
    lo, hi = P[:, :, 0].min(axis=1), P[:, :, 0].max(axis=1)
    assert ((lo > 0) | (hi < 0)).mean() >= 0.8
    # and outside the region the box is narrow around zero
    far = np.abs(p_x) > REGION_X + 0.2
    assert np.median(np.abs(model.psi(X[far])).max(axis=(1, 2))) < 0.015  # measured 0.006-0.008


def test_psi_never_exceeds_d_max():
    """Experiment 2's slope, a = 0.2 > d_max: the corners are clipped, never beyond d_max."""
    learner = OnlineLearner({"r1": "unicycle"}, d_max=0.10)
    X, D, _ = run(learner, stream(2500, seed=1, a=0.2))
    learner.swap(learner.refit())
    rng = np.random.default_rng(0)
    Q = np.column_stack([rng.uniform(-1.6, 1.6, 3000), rng.uniform(-1, 1, 3000), rng.uniform(-np.pi, np.pi, 3000)])
    P = learner.model("r1")[0].psi(np.vstack([X, Q]))
    assert np.abs(P).max() <= 0.10
    assert np.isclose(np.abs(P).max(), 0.10)  # the cap is reached: the disturbance is larger


def test_buffer_and_fit_size_stay_bounded():
    learner = OnlineLearner({"r1": "unicycle"}, capacity=100)
    _, _, sizes = run(learner, stream(20_000, seed=2))
    s = learner.stats()["r1"]
    assert s["offered"] == 20_000 and s["buffer"] <= 100
    assert sizes and max(sizes) <= 100
    assert s["last_fit"] is None  # refits ran through plan/run, not refit(): no timing recorded
    assert learner.model("r1")[0].n_samples <= 100
    # a parked robot adds nothing new: no refit becomes due
    x, u = np.array([1.0, 0.5, 0.3]), np.zeros(2)
    learner.swap(learner.refit())
    for _ in range(1000):
        learner.add("r1", x, u, np.zeros(3))
    assert learner.stats()["r1"]["pending"] <= 1 and learner.needs_refit() == []


def test_deterministic_given_the_sequence():
    def go():
        learner = OnlineLearner({"r1": "unicycle"}, capacity=60, refit_samples=10)
        X, _, _ = run(learner, stream(1500, seed=3))
        return learner, X

    (a, X), (b, _) = go(), go()
    assert a.model("r1")[1] == b.model("r1")[1]
    assert np.array_equal(a.model("r1")[0].psi(X), b.model("r1")[0].psi(X))
    assert a.stats() == b.stats()


def test_refit_returns_models_and_swap_installs_them():
    learner = OnlineLearner({"r1": "unicycle", "r2": "unicycle"}, refit_samples=5)
    for x, u, xdot, _ in stream(200, seed=4):
        learner.add("r1", x, u, xdot)
    assert learner.needs_refit() == ["r1"]
    x = np.array([0.0, 0.0, 0.0])
    new = learner.refit()
    assert list(new) == ["r1"] and isinstance(new["r1"], DisturbanceGP)
    assert learner.psi("r1", x).model_version == 0  # not installed yet
    assert np.array_equal(learner.psi("r1", x).vertices, np.zeros((8, 3)))
    assert learner.stats()["r1"]["last_fit"]["n_samples"] == new["r1"].n_samples
    learner.swap(new)
    est = learner.psi("r1", x)
    assert (est.model_version, est.n_samples) == (1, new["r1"].n_samples)
    assert np.array_equal(est.vertices, new["r1"].psi(x))
    assert learner.refit("r2") == {}  # no data, no model
    with pytest.raises(ValueError):
        learner.swap({"r1": DisturbanceGP(new["r1"].config.__class__(kind="single_integrator"))})
    with pytest.raises(KeyError):
        learner.psi("nobody", x)


def test_optimisation_schedule():
    """Theta kept below min_optimize_samples; optimised at the first fit above it, then every
    optimize_every refits or when the data doubled."""
    learner = OnlineLearner({"r1": "unicycle"}, refit_samples=1, optimize_every=3, min_optimize_samples=8)
    flags = []
    for x, u, xdot, _ in stream(3000, seed=5):
        if learner.add("r1", x, u, xdot) and learner.needs_refit():
            (job,) = learner.plan()
            flags.append((job.n_samples, job.optimize))
            if job.n_samples >= 40:
                break
    opt = [n for n, o in flags if o]
    assert all(not o for n, o in flags if n < 8)
    assert opt[0] == 8
    gaps = np.diff([i for i, (_, o) in enumerate(flags) if o])
    assert gaps.max() <= 3


def test_implausible_and_malformed_samples():
    learner = OnlineLearner({"r1": "unicycle", "q1": "single_integrator"})
    assert learner.add("r1", [0.0, 0.0, 0.0], [0.1, 0.0], [0.1, 0.0, 0.0]) is True
    assert learner.add("r1", [0.5, 0.0, 0.0], [0.1, 0.0], [1e6, 0.0, 0.0]) is False  # |label| > max_label
    assert learner.add("r1", [1e9, 0.0, 0.0], [0.1, 0.0], [0.1, 0.0, 0.0]) is False  # |x| > max_state
    assert learner.add("r1", [0.5, np.nan, 0.0], [0.1, 0.0], [0.1, 0.0, 0.0]) is False
    s = learner.stats()["r1"]
    assert (s["buffer"], s["rejected"], s["pending"]) == (1, 3, 1)
    with pytest.raises(ValueError):
        learner.add("q1", [0.0, 0.0, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(KeyError):
        learner.add("r9", [0.0, 0.0, 0.0], [0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        OnlineLearner({"r1": "tank"})


def test_single_integrator_learns_zero_where_nothing_acts():
    """The quadcopter of exp. 2 is not affected: its learned box stays narrow around zero."""
    learner = OnlineLearner({"q1": "single_integrator"})
    m = SingleIntegrator()
    rng = np.random.default_rng(6)
    x = np.array([0.0, 0.0])
    for _ in range(1500):
        u = rng.uniform(-0.2, 0.2, 2)
        xdot = u + rng.normal(0, 0.002, 2)
        learner.add("q1", x, u, xdot)
        if learner.needs_refit():
            learner.swap(learner.refit())
        x = np.clip(x + m.g(x) @ u * DT, [-1.5, -0.9], [1.5, 0.9])
    P = learner.psi("q1", np.array([0.1, 0.1])).vertices
    assert np.abs(P).max() < 0.01


def test_interval_start_inverts_the_step():
    m = Unicycle()
    world = World(["r1"], [m], [np.array([0.0, 0.0, np.pi - 0.01])])
    x0 = world.states[0].copy()
    res = world.step(np.array([[0.1, 2.0]]), DT)  # turns across +-pi
    assert res.states[0][2] < 0
    back = interval_start("unicycle", res.states[0], res.xdot[0], DT)
    assert np.allclose(back, x0, atol=1e-12)
    assert np.allclose(interval_start("single_integrator", [1.0, 2.0], [0.1, -0.2], 0.5), [0.95, 2.1])
