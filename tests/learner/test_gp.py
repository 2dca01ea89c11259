"""The disturbance GP: calibrated box on the paper's slope, clipped Psi, fast predictor
equal to sklearn, zero when untrained, exact save/load, malformed files rejected.

Run with OPENBLAS_NUM_THREADS=1 (GP fits are erratic with two BLAS threads on 2 cores).
"""

import dataclasses
import io
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.gaussian_process import GaussianProcessRegressor

from mrta.learner.gp import (
    VERSION,
    DisturbanceGP,
    GPConfig,
    box_corners,
    features,
    load_model,
    log_marginal_likelihood,
    make_kernel,
    model_from_bytes,
    model_to_bytes,
    save_model,
)

ARENA = ((-1.6, 1.6), (-1.0, 1.0))
REGION_X = 0.4  # the slope: |x| <= 0.4, full height of the arena


def slope_field(X, a):
    """The paper's input disturbance u_d = u + a cos(theta) [1, 0] inside the region,
    mapped to state space through g(x): a cos(theta) [cos(theta), sin(theta), 0]."""
    c, s = np.cos(X[:, 2]), np.sin(X[:, 2])
    inside = np.abs(X[:, 0]) <= REGION_X
    return (a * c * inside)[:, None] * np.stack([c, s, np.zeros_like(c)], axis=1)


def uniform_states(rng, n):
    return np.column_stack([rng.uniform(*ARENA[0], n), rng.uniform(*ARENA[1], n), rng.uniform(-np.pi, np.pi, n)])


def trained(a, n=200, noise=0.002, seed=0):
    rng = np.random.default_rng(seed)
    X = uniform_states(rng, n)
    Y = slope_field(X, a) + rng.normal(0.0, noise, X.shape)
    return DisturbanceGP().fit(X, Y), rng


@pytest.fixture(scope="module")
def slope():
    """Experiment 1's field (a = 0.02), 200 samples (the buffer's default capacity),
    label noise 2 mm/s (10% of the disturbance)."""
    return trained(0.02)


@pytest.fixture(scope="module")
def steep():
    """Experiment 2's field (a = 0.2): larger than d_max in places."""
    return trained(0.2)


def test_box_contains_true_disturbance(slope):
    model, rng = slope
    X = uniform_states(rng, 2000)  # held out
    D = slope_field(X, 0.02)
    mu, sd = model.box(X)
    k_c = model.config.k_c
    inside = (np.abs(D - mu) <= k_c * sd).all(axis=1)  # all 3 dims in the box
    # Threshold: 95% of held-out points (k_c = 2). Measured 0.967 here; over seeds 0-7
    # 0.950-0.971. The misses sit at the region's edges, a step that a smooth RBF
    # cannot resolve at this sample spacing: away from them coverage is ~99-100%.
    assert inside.mean() >= 0.95
    far = np.abs(np.abs(X[:, 0]) - REGION_X) > 0.1
    assert inside[far].mean() >= 0.98
    # ... and the box is informative, not just wide: half-width well below a, and the
    # mean finds the push inside the region (where cos^2(theta) > 1/2).
    assert (k_c * sd[:, :2]).mean() < 0.5 * 0.02
    core = (np.abs(X[:, 0]) < REGION_X - 0.1) & (np.cos(X[:, 2]) ** 2 > 0.5)
    assert mu[core, 0].mean() > 0.5 * 0.02
    assert np.abs(mu[~far | core, 2]).max() < 0.005  # no heading disturbance anywhere


def test_psi_never_exceeds_d_max(steep):
    model, rng = steep
    X = np.vstack([uniform_states(rng, 1000), 5 * uniform_states(rng, 200)])  # and far outside
    psi = model.psi(X)
    assert psi.shape == (1200, 8, 3)
    assert np.abs(psi).max() <= model.config.d_max  # exactly: corners are clipped
    assert np.isclose(np.abs(psi).max(), model.config.d_max)  # and the clip does bind here
    mu, sd = model.box(X)
    assert np.abs(mu + 2 * sd).max() > 0.15  # the unclipped box is bigger


def test_psi_corners_and_batch(slope):
    model, _ = slope
    X = np.array([[0.0, 0.1, 0.3], [1.0, -0.5, -2.0], [0.35, 0.9, 3.1]])
    psi = model.psi(X)
    for i, x in enumerate(X):
        mu, sd = model.box(x)
        assert np.allclose(model.psi(x), psi[i], rtol=0, atol=1e-14)  # batch == one by one
        assert np.allclose(model.box(X)[0][i], mu, atol=1e-15)
        assert np.allclose(psi[i], np.clip(mu + 2 * sd * box_corners(np.zeros(3), np.ones(3), 1, 9), -0.1, 0.1))
        # every combination of lower/upper bound appears once
        assert len({tuple(np.sign(p - mu)) for p in psi[i]}) == 8


def test_fast_predictor_equals_sklearn(slope):
    model, rng = slope
    X = np.vstack([uniform_states(rng, 300), model.X[:20]])  # include training points
    Z = features("unicycle", X)
    mu, sd = model.box(X)
    latent = dataclasses.replace(model.config, sigma_includes_noise=False)
    lat = DisturbanceGP(latent).fit(model.X, model.Y, optimize=False)  # config's initial theta
    for d, gpr in enumerate(model.sklearn_models):
        m_sk, s_sk = gpr.predict(Z, return_std=True)
        assert np.abs(mu[:, d] - m_sk).max() <= 1e-8
        assert np.abs(sd[:, d] - s_sk).max() <= 1e-8
    for d, gpr in enumerate(lat.sklearn_models):
        m_sk, s_sk = gpr.predict(Z, return_std=True)
        s_lat = np.sqrt(np.maximum(s_sk**2 - gpr.kernel_.k2.noise_level, 0))
        m, s = lat.box(X)
        assert np.abs(m[:, d] - m_sk).max() <= 1e-8 and np.abs(s[:, d] - s_lat).max() <= 1e-8


def test_lml_matches_sklearn(slope):
    model, rng = slope
    Z, y = features("unicycle", model.X), model.Y[:, 0]
    gpr = GaussianProcessRegressor(make_kernel(model.config), optimizer=None).fit(Z, y)
    lml = log_marginal_likelihood(Z, y)
    for theta in [model.theta[0], gpr.kernel_.theta, model.theta[0] + rng.normal(0, 0.5, 6)]:
        v_sk, g_sk = gpr.log_marginal_likelihood(theta, eval_gradient=True)
        v, g = lml(theta)
        assert abs(v - v_sk) <= 1e-9 * abs(v_sk)
        assert np.abs(g - g_sk).max() <= 1e-9 * max(1.0, np.abs(g_sk).max())


def test_untrained_is_zero():
    for cfg, n in [(GPConfig(), 3), (GPConfig(kind="single_integrator"), 2)]:
        m = DisturbanceGP(cfg)
        assert not m.trained
        assert np.array_equal(m.psi(np.ones(n)), np.zeros((2**n, n)))
        assert np.array_equal(m.psi(np.ones((5, n))), np.zeros((5, 2**n, n)))
        assert not m.fit(np.zeros((0, n)), np.zeros((0, n))).trained


def test_single_integrator():
    rng = np.random.default_rng(1)
    X = np.column_stack([rng.uniform(-1.6, 1.6, 80), rng.uniform(-1, 1, 80)])
    Y = np.column_stack([0.03 * np.tanh(X[:, 0]), np.zeros(80)]) + rng.normal(0, 1e-3, (80, 2))
    m = DisturbanceGP(GPConfig(kind="single_integrator")).fit(X, Y)
    assert m.psi(np.array([0.5, 0.0])).shape == (4, 2)
    mu, sd = m.box(np.array([[1.0, 0.0], [-1.0, 0.5]]))
    assert np.all(np.abs(mu[:, 0] - 0.03 * np.tanh([1.0, -1.0])) <= 2 * sd[:, 0])
    with pytest.raises(ValueError):
        m.box(np.zeros(3))


def test_refit_and_determinism(slope):
    model, rng = slope
    again = DisturbanceGP().fit(model.X, model.Y)
    assert np.array_equal(again.theta, model.theta)
    X = uniform_states(rng, 50)
    assert np.array_equal(again.psi(X), model.psi(X))
    Xn = uniform_states(rng, 60)
    fast = model.fit(Xn, slope_field(Xn, 0.02), optimize=False)  # online refit: theta kept
    assert np.array_equal(fast.theta, model.theta) and fast.n_samples == 60
    warm = model.fit(Xn, slope_field(Xn, 0.02))  # warm-started re-optimisation
    assert warm.trained and not np.array_equal(warm.theta, model.theta)
    assert model.n_samples == 200  # fit never mutates


def test_save_load_round_trip(slope, tmp_path):
    model, rng = slope
    path = tmp_path / "robot1.npz"
    save_model(model, path)
    back = load_model(path)
    X = uniform_states(rng, 100)
    assert back.config == model.config
    assert np.array_equal(back.theta, model.theta)
    for a, b in zip(back.box(X), model.box(X)):
        assert np.array_equal(a, b)  # bit for bit
    empty = tmp_path / "empty.npz"
    save_model(DisturbanceGP(GPConfig(kind="single_integrator", d_max=0.05)), empty)
    e = load_model(empty)
    assert not e.trained and e.config.d_max == 0.05


def _fields(model):
    with np.load(io.BytesIO(model_to_bytes(model))) as z:
        return {k: z[k] for k in z.files}


def _bytes(**fields):
    buf = io.BytesIO()
    np.savez(buf, **fields)
    return buf.getvalue()


def _cfg(**kw):
    return np.array(json.dumps({**dataclasses.asdict(GPConfig()), **kw}))


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda f: f.pop("theta"), r"missing fields \['theta'\]"),
        (lambda f: f.update(extra=np.zeros(1)), r"unexpected fields \['extra'\]"),
        (lambda f: f.update(format=np.array("something.else")), "format tag"),
        (lambda f: f.update(version=np.array(VERSION + 1)), "unsupported version 2"),
        (lambda f: f.update(version=np.array("1")), "version field"),
        (lambda f: f.update(config=np.array("{not json")), "bad config"),
        (lambda f: f.update(config=_cfg(colour="red")), "bad config.*colour"),
        (lambda f: f.update(config=_cfg(kind="hovercraft")), "bad config.*hovercraft"),
        (lambda f: f.update(config=_cfg(d_max=-1.0)), "bad config.*d_max"),
        (lambda f: f.update(theta=f["theta"][:, :3]), "theta has shape"),
        (lambda f: f.update(X=f["X"][:, :2]), "X and Y"),
        (lambda f: f.update(Y=f["Y"][:-1]), "X and Y"),
        (lambda f: f.update(X=np.where(f["X"] > 1, np.nan, f["X"])), "field X must be a finite"),
        (lambda f: f.update(Y=f["Y"].astype(np.int64)), "field Y must be a finite"),
    ],
)
def test_malformed_rejected(slope, change, match):
    model, _ = slope
    f = _fields(model)
    change(f)
    with pytest.raises(ValueError, match=match):
        model_from_bytes(_bytes(**f))


def test_not_an_npz_rejected(tmp_path):
    for data in [b"", b"definitely not a zip", _bytes(a=np.array([object()], dtype=object))]:
        with pytest.raises(ValueError, match="not a readable .npz"):
            model_from_bytes(data)
    p = tmp_path / "plain.npy"
    np.save(p, np.zeros(3))
    with pytest.raises(ValueError, match="plain.npy: not a readable .npz"):
        load_model(p)
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.npz")


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 4), k_c=st.floats(0, 4), d_max=st.floats(0.01, 1.0), data=st.data())
def test_box_corners_properties(n, k_c, d_max, data):
    vec = st.lists(st.floats(-2, 2), min_size=n, max_size=n)
    mu = np.array(data.draw(vec))
    sd = np.abs(np.array(data.draw(vec)))
    c = box_corners(mu, sd, k_c, d_max)
    assert c.shape == (2**n, n)
    assert np.abs(c).max() <= d_max
    lo, hi = np.clip(mu - k_c * sd, -d_max, d_max), np.clip(mu + k_c * sd, -d_max, d_max)
    assert np.allclose(c.min(axis=0), lo) and np.allclose(c.max(axis=0), hi)  # the clipped box


@pytest.mark.parametrize("kind", ["unicycle", "single_integrator"])
def test_one_state_psi_compiled_equals_the_batched_numpy_path(kind):
    """psi of one state runs compiled (mrta.learner.posterior._psi_one, the allocator's per-step call); it is the
    batched numpy path's corners (posterior_mean_std, box_corners) to rounding, clipped or not."""
    from mrta.learner.gp import GPConfig, features, posterior_mean_std

    rng = np.random.default_rng(5)
    cfg = GPConfig(kind=kind, d_max=0.05)
    n = cfg.n_state
    model = DisturbanceGP(cfg).fit(rng.uniform(-1, 1, (120, n)), rng.normal(0.0, 0.02, (120, n)), optimize=False)
    Q = rng.uniform(-2, 2, (60, n))
    mu, sd = posterior_mean_std(model._post, features(kind, Q), cfg.sigma_includes_noise)
    ref = box_corners(mu, sd, cfg.k_c, cfg.d_max)
    assert 0 < np.mean(np.abs(ref) == cfg.d_max) < 0.9  # some corners clipped, not all
    for q, r in zip(Q, ref):
        np.testing.assert_allclose(model.psi(q), r, rtol=0, atol=1e-13)
