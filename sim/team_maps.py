"""Every robot's output point, its maps and its body centre at once, kind by kind, bit for bit the kinds' own.

The kinds' plain-float methods (mrta.sim.kinds.base.RobotModel: point, point_map, centre, centre_map, moved)
cost ~1-2 us a robot a call, and a 1000-robot step calls them many times. A kind that declares `batch_maps`
(and `batch_moved`) gets them over the (m, n_state) array of all its robots of one model: numpy's +, -, *
and / round as Python's floats do, and the angles go through math.cos/math.sin as in the float methods (not
numpy's, whose SIMD cos may differ in the last bit on another machine). Any other model (a parked robot, a
test's kind) and any state that is not finite take the per-robot methods, so every result is theirs.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Group:
    """The robots (indices, ascending) of one model; batch: whether the model has batch_maps."""

    model: Any
    idx: np.ndarray
    batch: bool


_last: list[Any] = [None, None]  # (the models of the last call, their groups): a team's models rarely change
_lock = threading.Lock()


def groups(models: Sequence[Any]) -> list[Group]:
    """The robots by model (equal models together), in order of first appearance."""
    key = tuple(models)
    with _lock:
        if _last[0] == key:  # the same objects: tuple equality is by identity first
            return list(_last[1])
    by: dict[Any, list[int]] = {}
    for i, m in enumerate(key):
        by.setdefault(m, []).append(i)
    out = [Group(m, np.array(ix, dtype=np.intp), hasattr(m, "batch_maps")) for m, ix in by.items()]
    with _lock:
        _last[0], _last[1] = key, out
    return list(out)


def cos_sin(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """math.cos and math.sin of every entry (finite entries only: math raises on an infinity)."""
    t = theta.tolist()
    return np.array(list(map(math.cos, t)), dtype=float), np.array(list(map(math.sin, t)), dtype=float)


def stacked(states: Sequence[Any], idx: np.ndarray, n_state: int) -> np.ndarray:
    """The states of robots idx as one (m, n_state) float array."""
    return np.array([states[i] for i in idx.tolist()], dtype=float).reshape(len(idx), n_state)


@dataclass(frozen=True)
class TeamMaps:
    """Per robot: p (n, 2), J (n, 2, 2) and c (n, 2) with p' = J u + c; the body centre (n, 2), K (n, 2, 2) and
    k (n, 2) with c' = K u + k (the kinds' point, point_map, centre, centre_map)."""

    p: np.ndarray
    J: np.ndarray
    c: np.ndarray
    centre: np.ndarray
    K: np.ndarray
    k: np.ndarray


def team_maps(models: Sequence[Any], states: Sequence[Any]) -> TeamMaps | None:
    """Every robot's maps, or None when a state is not finite (the caller's per-robot path decides then)."""
    n = len(models)
    p, J, c = np.empty((n, 2)), np.empty((n, 4)), np.empty((n, 2))
    cc, K, k = np.empty((n, 2)), np.empty((n, 4)), np.empty((n, 2))
    for g in groups(models):
        if g.batch:
            X = stacked(states, g.idx, g.model.n_state)
            if not np.isfinite(X).all():
                return None
            p[g.idx], J[g.idx], c[g.idx], cc[g.idx], K[g.idx], k[g.idx] = g.model.batch_maps(X)
            continue
        for i in g.idx.tolist():
            x = [float(v) for v in states[i]]
            if not all(map(math.isfinite, x)):
                return None
            (J[i], c[i]), (K[i], k[i]) = g.model.point_map(x), g.model.centre_map(x)
            p[i], cc[i] = g.model.point(x), g.model.centre(x)
    return TeamMaps(p, J.reshape(n, 2, 2), c, cc, K.reshape(n, 2, 2), k)


def moved_points(models: Sequence[Any], xs: Sequence[Any], us: Sequence[Any], dt: float) -> np.ndarray:
    """(n, 2): every robot's point(moved(x, u, dt)), the nominal Euler step's output point; NaN where the float
    methods raise (math.cos of an infinity)."""
    n = len(models)
    out = np.empty((n, 2))
    for g in groups(models):
        try:
            if not (g.batch and hasattr(g.model, "batch_moved")):
                raise TypeError(g.model)
            X, U = stacked(xs, g.idx, g.model.n_state), stacked(us, g.idx, 2)
            out[g.idx] = g.model.batch_maps(g.model.batch_moved(X, U, dt))[0]
        except (ValueError, OverflowError, TypeError):  # robot by robot: the float methods decide
            for i in g.idx.tolist():
                out[i] = _moved_point(g.model, xs[i], us[i], dt)
    return out


def _moved_point(model: Any, x: Any, u: Any, dt: float) -> tuple[float, float]:
    try:
        return model.point(model.moved([float(v) for v in x], (float(u[0]), float(u[1])), dt))  # type: ignore[no-any-return]
    except (ValueError, OverflowError):  # math.cos(+-inf): as numpy's cos, NaN
        return (math.nan, math.nan)
