"""A bounded, coverage-keeping sample buffer for one robot's disturbance data.

Not a FIFO window: a robot parked at its goal emits 30 near-identical samples a second, and a window
would soon forget the disturbance region it crossed, the part the GP needs for the next crossing. The
policy is an r-net in feature space: a new sample closer than r to a stored one is dropped (a parked
robot adds one sample, however long it stays); otherwise it is stored, and on overflow r grows and the
buffer is re-thinned, oldest first. So every state ever offered stays within r * growth / (growth - 1)
of a stored sample, and a region visited early stays represented for good, at a resolution set by the
capacity. Deterministic: a pure function of the insertion sequence. Why not the alternatives, the
guarantee's proof and the costs: docs/method.md sec. 11.1.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mrta.learner.gp import features
from mrta.sim.kinds import RobotModel, robot_kind


def residual_label(model: RobotModel, x: np.ndarray, u: np.ndarray, xdot: np.ndarray) -> np.ndarray:
    """The GP label y = xdot_measured - f(x) - g(x) u (paper sec. IV-A).

    (The paper's printed formula reads "- f + g u", a typo: the label is what the
    nominal model does not explain.) For a unicycle, the heading rate in xdot must
    come from a wrapped angle difference, or a +-pi crossing becomes a huge fake
    disturbance.
    """
    x, u, xdot = (np.asarray(a, dtype=float) for a in (x, u, xdot))
    label: np.ndarray = xdot - model.f(x) - model.g(x) @ u
    return label


def _sqdist(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = A - b
    out: np.ndarray = (d * d).sum(axis=-1)
    return out


class SampleBuffer:
    """At most `capacity` (state, label) pairs, kept as an r-net in feature space."""

    def __init__(
        self,
        n_state: int,
        capacity: int = 200,
        featurize: Callable[[np.ndarray], np.ndarray] | None = None,
        min_spacing: float = 0.01,
        growth: float = 1.25,
    ):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if not (min_spacing > 0 and growth > 1):
            raise ValueError(f"need min_spacing > 0 and growth > 1, got {min_spacing}, {growth}")
        self.n_state, self.capacity, self.growth = n_state, capacity, growth
        self.spacing = float(min_spacing)  # r, in feature units (m, and unitless cos/sin)
        self._featurize = featurize if featurize is not None else (lambda x: np.array(x, float))
        n_feat = np.shape(self._featurize(np.zeros(n_state)))[-1]
        self._X = np.zeros((capacity + 1, n_state))  # one spare row for the overflow
        self._Y = np.zeros((capacity + 1, n_state))
        self._Z = np.zeros((capacity + 1, n_feat))
        self._age = np.zeros(capacity + 1, dtype=np.int64)
        self._n = 0
        self._offered = 0

    @classmethod
    def for_kind(cls, kind: str, capacity: int = 200, **kw: Any) -> SampleBuffer:
        """A buffer on the GP's own features (heading as cos/sin: theta = +-pi coincide)."""
        return cls(robot_kind(kind).n_state, capacity, lambda x: features(kind, x), **kw)

    def __len__(self) -> int:
        return self._n

    @property
    def X(self) -> np.ndarray:
        """Stored states (n, n_state), oldest first."""
        return self._X[: self._n].copy()

    @property
    def Y(self) -> np.ndarray:
        return self._Y[: self._n].copy()

    @property
    def ages(self) -> np.ndarray:
        """Insertion index (0, 1, ... over all offered samples) of each stored sample."""
        return self._age[: self._n].copy()

    @property
    def n_offered(self) -> int:
        return self._offered

    @property
    def cover_radius_bound(self) -> float:
        """Every offered state lies within this feature distance of a stored sample."""
        return self.spacing * self.growth / (self.growth - 1)

    def add(self, x: ArrayLike, y: ArrayLike) -> bool:
        """Offer one sample; True if it was stored."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if x.shape != (self.n_state,) or y.shape != (self.n_state,):
            raise ValueError(f"need x, y of shape ({self.n_state},), got {x.shape}, {y.shape}")
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise ValueError("x and y must be finite")
        z = self._featurize(x)
        age = self._offered
        self._offered += 1
        n = self._n
        if n and _sqdist(self._Z[:n], z).min() < self.spacing**2:
            return False
        self._X[n], self._Y[n], self._Z[n], self._age[n] = x, y, z, age
        self._n = n + 1
        if self._n > self.capacity:
            self._thin()
        return bool(self._n and self._age[self._n - 1] == age)

    def extend(self, X: ArrayLike, Y: ArrayLike) -> int:
        """Offer samples in order; returns how many were stored."""
        return sum(self.add(x, y) for x, y in zip(np.asarray(X, float), np.asarray(Y, float)))

    def _thin(self) -> None:
        n = self._n
        Z = self._Z[:n]
        D = _sqdist(Z[:, None, :], Z[None, :, :])
        np.fill_diagonal(D, np.inf)
        while self._n > self.capacity:
            # Grow r at least to the closest pair, so each round removes something.
            self.spacing = max(self.spacing * self.growth, np.sqrt(D.min()) * (1 + 1e-9))
            r2 = self.spacing**2
            keep = np.zeros(n, dtype=bool)
            gone = np.zeros(n, dtype=bool)
            for i in range(n):  # storage order is oldest first
                if not gone[i]:
                    keep[i] = True
                    gone |= D[i] < r2
            idx = np.flatnonzero(keep)
            m = idx.size
            for a in (self._X, self._Y, self._Z, self._age):
                a[:m] = a[idx]
            self._n = n = m
            Z = self._Z[:n]
            D = D[np.ix_(idx, idx)]
