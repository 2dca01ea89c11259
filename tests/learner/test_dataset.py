"""The sample buffer: bounded, coverage-keeping, deterministic; the residual label."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.learner.dataset import SampleBuffer, residual_label
from mrta.learner.gp import features
from mrta.sim.robots import SingleIntegrator, Unicycle


def _crossing(n=100):
    """A unicycle driving along y = 0 across the arena, through |x| <= 0.4."""
    return [np.array([s, 0.0, 0.0]) for s in np.linspace(-1.5, 1.5, n)]


def test_keeps_early_region_after_thousands_of_parked_samples():
    rng = np.random.default_rng(0)
    buf = SampleBuffer.for_kind("unicycle", capacity=50)
    for x in _crossing():
        buf.add(x, np.zeros(3))
    in_region = lambda b: int((np.abs(b.X[:, 0]) <= 0.4).sum())
    before = in_region(buf)
    assert before >= 10
    goal = np.array([1.4, 0.8, 0.5])
    for _ in range(5000):  # parked at the goal: pose jitter of 1 mm / 1 mrad
        assert len(buf) <= buf.capacity
        buf.add(goal + rng.normal(0, 1e-3, 3), np.zeros(3))
    # A FIFO window of 50 would now hold only goal samples.
    assert (np.linalg.norm(buf.X[:, :2] - goal[:2], axis=1) < 0.05).sum() == 1
    # The crossing can lose at most half its points, in the one re-thin the goal's
    # first sample triggers (a regular chain halves when the spacing grows).
    assert in_region(buf) >= before // 2
    assert buf.n_offered == 5100


def test_parked_robot_costs_one_slot():
    buf = SampleBuffer.for_kind("unicycle", capacity=10)
    for k in range(1000):
        buf.add(np.array([0.3, 0.2, 1.0 + 1e-4 * np.sin(k)]), np.full(3, float(k)))
    assert len(buf) == 1 and buf.Y[0, 0] == 0.0  # the first label stays; later ones are dropped


def test_heading_wraps():
    buf = SampleBuffer.for_kind("unicycle", capacity=10)
    assert buf.add(np.array([0.0, 0.0, np.pi]), np.zeros(3))
    assert not buf.add(np.array([0.0, 0.0, -np.pi]), np.zeros(3))  # the same state


def test_deterministic():
    rng = np.random.default_rng(3)
    X, Y = rng.normal(size=(2000, 3)), rng.normal(size=(2000, 3))
    a, b = SampleBuffer.for_kind("unicycle", 64), SampleBuffer.for_kind("unicycle", 64)
    a.extend(X, Y)
    b.extend(X, Y)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.Y, b.Y) and np.array_equal(a.ages, b.ages)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), capacity=st.integers(1, 40), n=st.integers(1, 400), step=st.floats(0.001, 0.5))
def test_bounded_pairs_consistent_and_covering(seed, capacity, n, step):
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0, step, (n, 3)), axis=0)  # random walk, SI states in 3-D
    labels = rng.normal(size=(n, 3))
    buf = SampleBuffer(3, capacity)
    for x, y in zip(walk, labels):
        buf.add(x, y)
        assert 1 <= len(buf) <= capacity
    ages = buf.ages
    assert np.all(np.diff(ages) > 0)  # oldest first, no duplicates
    assert np.array_equal(buf.X, walk[ages]) and np.array_equal(buf.Y, labels[ages])  # pairs intact
    d = np.sqrt(((walk[:, None, :] - buf.X[None]) ** 2).sum(-1)).min(axis=1)
    assert d.max() <= buf.cover_radius_bound * (1 + 1e-9)  # every visited state stays covered
    if len(buf) > 1:
        pair = np.sqrt(((buf.X[:, None] - buf.X[None]) ** 2).sum(-1))
        np.fill_diagonal(pair, np.inf)
        assert pair.min() >= buf.spacing * (1 - 1e-9)  # and spread: an r-net


def test_rejects_bad_samples():
    buf = SampleBuffer.for_kind("single_integrator", 5)
    for x, y in [(np.zeros(3), np.zeros(2)), (np.zeros(2), np.zeros(3)), (np.array([np.nan, 0]), np.zeros(2))]:
        try:
            buf.add(x, y)
        except ValueError:
            continue
        raise AssertionError("accepted a bad sample")


def test_residual_label_recovers_input_disturbance():
    uni, a = Unicycle(), 0.02
    x, u = np.array([0.1, -0.2, 0.7]), np.array([0.1, 0.5])
    xdot = uni.f(x) + uni.g(x) @ (u + a * np.cos(x[2]) * np.array([1.0, 0.0]))
    c, s = np.cos(x[2]), np.sin(x[2])
    assert np.allclose(residual_label(uni, x, u, xdot), a * c * np.array([c, s, 0.0]), atol=1e-15)
    si = SingleIntegrator()
    assert np.allclose(residual_label(si, np.zeros(2), np.array([0.1, 0.0]), np.array([0.12, 0.01])), [0.02, 0.01])


def test_features_are_gp_features():
    x = np.array([0.5, -0.5, 2.0])
    buf = SampleBuffer.for_kind("unicycle", 3)
    assert np.allclose(buf._featurize(x), features("unicycle", x))
