"""The learned disturbance D_i(x) of one robot (paper sec. IV-A, docs/method.md sec. 5).

One Gaussian process per state dimension d, trained on y_d = [xdot - f(x) - g(x) u]_d. The estimate is
the box mu_d(x) +- k_c sigma_d(x); Psi(x) is its 2^n corners, each clipped element-wise to
[-d_max, d_max] so a robot only plans around disturbances it can overcome.

Life cycle: sklearn optimises the hyperparameters (theta) only, on our own numpy marginal likelihood
(the same numbers, faster). The posterior is then always built the same way, from (config, X, Y, theta)
with the optimiser off, so a fitted model and one loaded from a file are identical, bit for bit.
Prediction uses plain arrays, not sklearn (mrta.learner.posterior). Models are immutable: fit() returns a
new model, so a learner can keep serving the old one while the next is fitted, and swap atomically.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import cho_solve, cholesky
from scipy.linalg.lapack import dpotri
from scipy.optimize import minimize
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from mrta.learner.posterior import (
    Posterior,
    _psi_one,
    box_corners,
    corner_signs,
    posterior_from_fit,
    posterior_mean_std,
)
from mrta.sim.kinds import ROBOT_KINDS, robot_kind

FORMAT = "mrta.learner.DisturbanceGP"
VERSION = 1
_JITTER = 1e-10  # sklearn's default `alpha`, added to diag(K) during fit


def features(kind: str, X: np.ndarray) -> np.ndarray:
    """GP inputs for states X (..., n_state): the robot kind's own feature map (sim/kinds/)."""
    return robot_kind(kind).features(X)


@dataclass(frozen=True)
class GPConfig:
    """Everything that defines a model besides its data and hyperparameters.

    Units: labels are velocities (m/s, rad/s), so `amplitude` and `noise` are
    variances in (m/s)^2. normalize_y is deliberately off (not configurable): a
    zero prior mean says "no data here, the nominal model is the best guess", and
    the disturbance vanishes outside its region; normalize_y would pull the mean
    far from data towards the training mean, i.e. invent a disturbance everywhere.
    The amplitude hyperparameter carries the scale instead.
    """

    kind: str = "unicycle"  # the robot kind: "unicycle" | "single_integrator"
    k_c: float = 2.0  # box half-width in standard deviations (2 ~ 95%)
    d_max: float = 0.10  # |psi|_inf cap (paper: 0.10)
    amplitude: float = 1e-3  # initial signal variance, (0.03 m/s)^2
    amplitude_bounds: tuple[float, float] = (1e-8, 10.0)  # of the optimiser, (m/s)^2
    length_scale: float = 0.5  # initial RBF length scale (features are m and unitless)
    length_scale_bounds: tuple[float, float] = (0.05, 30.0)  # 0.05 m ~ half a robot
    noise: float = 1e-4  # initial label-noise variance
    noise_bounds: tuple[float, float] = (1e-8, 1.0)  # of the optimiser, (m/s)^2
    n_restarts_optimizer: int = 1  # cold fits only; warm refits start from the last optimum
    random_state: int = 0  # seed of the optimiser's restarts
    # sigma from the predictive std (latent + learned WhiteKernel noise, as sklearn's
    # predict) or the latent function's only. In theory the box should hold D(x), so
    # latent. In practice the region edges are discontinuities a smooth RBF cannot
    # represent; the optimiser pushes that misfit into the noise term, and the latent
    # std is then overconfident just where it matters. Measured on the paper's slope
    # (200 samples, 2 mm/s label noise, seeds 0-7; tests/learner/test_gp.py): the
    # latent box holds the true field at 79-88% of held-out points, the predictive one
    # at 95-97%. Cost: a floor of k_c*sqrt(noise) on the box half-width everywhere.
    sigma_includes_noise: bool = True  # sigma: predictive std (True) or the latent function's (see above)

    def __post_init__(self) -> None:
        robot_kind(self.kind)  # ValueError for an unknown kind
        if not (self.k_c >= 0 and np.isfinite(self.k_c)):
            raise ValueError(f"k_c must be finite and >= 0, got {self.k_c}")
        if not (self.d_max > 0 and np.isfinite(self.d_max)):
            raise ValueError(f"d_max must be finite and > 0, got {self.d_max}")
        for name in ("amplitude_bounds", "length_scale_bounds", "noise_bounds"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < lo <= hi, got {(lo, hi)}")
            object.__setattr__(self, name, (float(lo), float(hi)))  # lists from JSON -> tuples

    @property
    def n_state(self) -> int:
        """The robot kind's state size (3 unicycle, 2 single integrator)."""
        return ROBOT_KINDS[self.kind].n_state

    @property
    def n_theta(self) -> int:
        """Hyperparameters per state dimension."""
        return ROBOT_KINDS[self.kind].n_features + 2  # log amplitude, log length scales, log noise


def make_kernel(cfg: GPConfig) -> Any:  # a scikit-learn kernel
    """ConstantKernel * RBF(anisotropic) + WhiteKernel. theta = log [amp, l_1..l_F, noise]."""
    ls = np.full(ROBOT_KINDS[cfg.kind].n_features, cfg.length_scale)
    return ConstantKernel(cfg.amplitude, cfg.amplitude_bounds) * RBF(ls, cfg.length_scale_bounds) + WhiteKernel(
        cfg.noise, cfg.noise_bounds
    )


def log_marginal_likelihood(Z: np.ndarray, y: np.ndarray) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
    """f(theta) -> (lml, d lml / d theta) for make_kernel's kernel, jitter included.

    Same value and gradient as sklearn's GaussianProcessRegressor.log_marginal_likelihood
    (tested to 1e-9), faster: sklearn rebuilds the kernel objects and an (n, n, F+2)
    gradient tensor at every evaluation; here the squared feature differences are
    computed once and K^-1 comes from LAPACK potri. This is where fit time goes.
    """
    n, F = Z.shape
    dsq = (Z.T[:, :, None] - Z.T[:, None, :]) ** 2  # (F, n, n), fixed
    dsq_flat = dsq.reshape(F, -1)
    diag = np.diag_indices(n)
    const = 0.5 * n * np.log(2 * np.pi)

    def lml(theta: np.ndarray) -> tuple[float, np.ndarray]:
        hp = np.exp(theta)
        amp, ls2, noise = hp[0], hp[1 : F + 1] ** 2, hp[F + 1]
        Ks = amp * np.exp(-0.5 * np.tensordot(1.0 / ls2, dsq, axes=1))  # signal part
        K = Ks.copy()
        K[diag] += noise + _JITTER
        try:
            L = cholesky(K, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return -np.inf, np.zeros_like(theta)  # as sklearn: reject this theta
        a = cho_solve((L, True), y, check_finite=False)
        Kinv = dpotri(L, lower=1)[0]
        Kinv = np.tril(Kinv) + np.tril(Kinv, -1).T
        W = np.outer(a, a) - Kinv  # d lml / dK = W / 2
        M = W * Ks
        grad = np.empty(F + 2)
        grad[0] = 0.5 * M.sum()
        grad[1 : F + 1] = 0.5 * (dsq_flat @ M.ravel()) / ls2
        grad[F + 1] = 0.5 * noise * np.trace(W)
        return -0.5 * y @ a - np.log(np.diag(L)).sum() - const, grad

    return lml


def _lbfgs(lml: Callable[[np.ndarray], tuple[float, np.ndarray]]) -> Callable[..., tuple[np.ndarray, float]]:
    """An optimizer for GaussianProcessRegressor that minimises our -lml, not sklearn's."""

    def optimizer(obj_func: Any, initial_theta: np.ndarray, bounds: Any) -> tuple[np.ndarray, float]:
        def neg(t: np.ndarray) -> tuple[float, np.ndarray]:
            v, g = lml(t)
            return -v, -g

        res = minimize(neg, initial_theta, method="L-BFGS-B", jac=True, bounds=bounds)
        return res.x, res.fun

    return optimizer


class DisturbanceGP:
    """Learned disturbance of one robot (one GP per state dimension). Untrained (no data) it predicts zero.

    config: a GPConfig (kind, k_c, d_max, kernel start values), default GPConfig().

    Untrained -> mu = sigma = 0, so Psi = {0}: with nothing learned the robust
    constraint reduces to the baseline one. The GP prior's own answer (+-k_c sqrt(amp),
    clipped to d_max) would instead make every robot plan against the worst case
    everywhere before it has seen a single sample.
    """

    def __init__(self, config: GPConfig | None = None):
        self.config = config if config is not None else GPConfig()
        self.X = np.zeros((0, self.config.n_state))  # training states
        self.Y = np.zeros((0, self.config.n_state))  # training labels
        self.theta: np.ndarray | None = None  # (D, F+2) log hyperparameters
        self.sklearn_models: tuple[GaussianProcessRegressor, ...] = ()  # reference only
        self._post: Posterior | None = None

    @property
    def trained(self) -> bool:
        """Has the model seen data (an untrained one predicts zero disturbance)?"""
        return self._post is not None

    @property
    def n_samples(self) -> int:
        """The number of training samples behind the model."""
        return self.X.shape[0]

    # -- fitting ---------------------------------------------------------------------
    def fit(self, X: np.ndarray, Y: np.ndarray, *, optimize: bool = True) -> DisturbanceGP:
        """A new model trained on states X (n, n_state), labels Y (n, n_state).

        optimize=True: maximise the marginal likelihood, warm-started from this
        model's theta if it has one (then without random restarts), else from the
        config (with config.n_restarts_optimizer restarts).
        optimize=False: keep this model's theta (or the config's initial values if
        untrained) and only recompute the posterior: one O(n^3) Cholesky per dim,
        the cheap online refit. Empty data gives an untrained model. Cost is bounded
        by n, which the SampleBuffer bounds.
        """
        X, Y = _check_xy(self.config, X, Y)
        if X.shape[0] == 0:
            return DisturbanceGP(self.config)
        cfg = self.config
        Z = features(cfg.kind, X)
        base = make_kernel(cfg)
        thetas = []
        for d in range(cfg.n_state):
            start = base if self.theta is None else base.clone_with_theta(self.theta[d])
            if not optimize:
                thetas.append(start.theta)
                continue
            gpr = GaussianProcessRegressor(
                kernel=start,
                normalize_y=False,
                alpha=_JITTER,
                optimizer=_lbfgs(log_marginal_likelihood(Z, Y[:, d])),
                n_restarts_optimizer=cfg.n_restarts_optimizer if self.theta is None else 0,
                random_state=cfg.random_state,
            )
            with warnings.catch_warnings():
                # A hyperparameter at its bound is expected (e.g. amplitude -> lower
                # bound on a dimension with no disturbance); not worth a warning.
                warnings.simplefilter("ignore", ConvergenceWarning)
                gpr.fit(Z, Y[:, d])
            thetas.append(gpr.kernel_.theta)
        return _build(cfg, X, Y, np.array(thetas))

    # -- prediction ------------------------------------------------------------------
    def box(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mu, sigma) of the disturbance at state x (n_state,) or states (B, n_state), state units per s."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        Xq = x[None] if single else x
        if Xq.ndim != 2 or Xq.shape[1] != self.config.n_state:
            raise ValueError(
                f"state must have shape ({self.config.n_state},) or (B, {self.config.n_state}), got {x.shape}"
            )
        if self._post is None:
            mu = sd = np.zeros(Xq.shape)
        else:
            mu, sd = posterior_mean_std(self._post, features(self.config.kind, Xq), self.config.sigma_includes_noise)
        return (mu[0], sd[0]) if single else (mu, sd)

    def psi(self, x: ArrayLike) -> np.ndarray:
        """Psi(x), the corners of the clipped box mu +- k_c sigma (state units per s, each within d_max).

        x: a state (n_state,) or a batch (B, n_state); returns (2^n, n) or (B, 2^n, n).
        """
        x = np.asarray(x, dtype=float)
        cfg = self.config
        if x.shape == (cfg.n_state,) and self._post is not None and np.isfinite(x).all():
            p = self._post
            return _psi_one(
                features(cfg.kind, x),
                p.inv_ls,
                p.XsT,
                p.logk0,
                p.amp,
                p.noise,
                p.A,
                cfg.sigma_includes_noise,
                float(cfg.k_c),
                float(cfg.d_max),
                corner_signs(cfg.n_state),
            )
        mu, sd = self.box(x)
        return box_corners(mu, sd, cfg.k_c, cfg.d_max)


def _check_xy(cfg: GPConfig, X: ArrayLike, Y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
    n = cfg.n_state
    if X.ndim != 2 or X.shape[1] != n or Y.shape != X.shape:
        raise ValueError(f"need X, Y of shape (n, {n}) for a {cfg.kind}, got {X.shape}, {Y.shape}")
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise ValueError("X and Y must be finite")
    return X, Y


def _build(cfg: GPConfig, X: np.ndarray, Y: np.ndarray, theta: np.ndarray) -> DisturbanceGP:
    """The one way a trained model is made: fixed theta, optimiser off. Deterministic."""
    m = DisturbanceGP(cfg)
    Z = features(cfg.kind, X)
    base = make_kernel(cfg)
    gprs = []
    for d in range(cfg.n_state):
        gpr = GaussianProcessRegressor(
            kernel=base.clone_with_theta(theta[d]), optimizer=None, normalize_y=False, alpha=_JITTER
        )
        gprs.append(gpr.fit(Z, Y[:, d]))
    m.X, m.Y, m.theta = X.copy(), Y.copy(), np.array(theta, dtype=float)
    m.sklearn_models = tuple(gprs)
    m._post = posterior_from_fit(Z, m.theta, np.stack([g.L_ for g in gprs]), np.stack([g.alpha_ for g in gprs]))
    return m


# -- persistence: one .npz holding config, data and theta -------------------------------
_FIELDS = {"format", "version", "config", "X", "Y", "theta"}


def model_to_bytes(model: DisturbanceGP) -> bytes:
    theta = model.theta if model.theta is not None else np.zeros((0, model.config.n_theta))
    buf = io.BytesIO()
    np.savez(
        buf,
        format=np.array(FORMAT),
        version=np.array(VERSION),
        config=np.array(json.dumps(asdict(model.config), sort_keys=True)),
        X=model.X,
        Y=model.Y,
        theta=theta,
    )
    return buf.getvalue()


def model_from_bytes(data: bytes, source: str = "model") -> DisturbanceGP:
    """Rebuild a model (no re-optimisation). Raises ValueError naming what is wrong."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arr = {k: z[k] for k in z.files}
    except Exception as e:  # BadZipFile, EOFError, pickled objects, a plain .npy ...
        raise ValueError(f"{source}: not a readable .npz file ({type(e).__name__}: {e})") from None
    if set(arr) != _FIELDS:
        missing, extra = sorted(_FIELDS - set(arr)), sorted(set(arr) - _FIELDS)
        raise ValueError(f"{source}: not a {FORMAT} file (missing fields {missing}, unexpected fields {extra})")
    fmt = str(arr["format"]) if arr["format"].dtype.kind == "U" else None
    if fmt != FORMAT:
        raise ValueError(f"{source}: format tag is {fmt!r}, expected {FORMAT!r}")
    if arr["version"].shape != () or arr["version"].dtype.kind not in "iu":
        raise ValueError(f"{source}: version field must be an integer scalar")
    if int(arr["version"]) != VERSION:
        raise ValueError(f"{source}: unsupported version {int(arr['version'])} (this code reads version {VERSION})")
    try:
        raw = json.loads(str(arr["config"]))
        known = {f.name for f in fields(GPConfig)}
        if not isinstance(raw, dict) or set(raw) - known:
            raise ValueError(f"unknown keys {sorted(set(raw) - known) if isinstance(raw, dict) else raw}")
        cfg = GPConfig(**raw)
    except (ValueError, TypeError) as e:
        raise ValueError(f"{source}: bad config: {e}") from None
    X, Y, theta = arr["X"], arr["Y"], arr["theta"]
    for name, a in (("X", X), ("Y", Y), ("theta", theta)):
        if a.dtype.kind != "f" or a.ndim != 2 or not np.isfinite(a).all():
            raise ValueError(
                f"{source}: field {name} must be a finite 2-D float array, got dtype {a.dtype}, shape {a.shape}"
            )
    n = cfg.n_state
    if X.shape[1] != n or Y.shape != X.shape:
        raise ValueError(
            f"{source}: X and Y must both have shape (n, {n}) for a {cfg.kind}, got {X.shape} and {Y.shape}"
        )
    want = (0 if X.shape[0] == 0 else n, cfg.n_theta)
    if theta.shape != want:
        raise ValueError(f"{source}: theta has shape {theta.shape}, expected {want}")
    if X.shape[0] == 0:
        return DisturbanceGP(cfg)
    return _build(cfg, X, Y, theta)


def save_model(model: DisturbanceGP, path: str | os.PathLike[str]) -> None:
    """Write `model` to the file `path` atomically (temp file + rename): a reader never sees half a model."""
    path = os.fspath(path)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(model_to_bytes(model))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load_model(path: str | os.PathLike[str]) -> DisturbanceGP:
    """The model saved at `path` (FileNotFoundError if missing, ValueError naming the file if damaged)."""
    with open(path, "rb") as f:  # a missing file stays FileNotFoundError
        data = f.read()
    return model_from_bytes(data, source=os.fspath(path))
