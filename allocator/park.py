"""Where an idle robot goes (docs/method.md sec. 12.3): to its park position, if it has one, else nowhere.

Its park is a go-to-goal barrier h = -||p - park||^2 on its output point: the row
-2 (p - park) . w >= gamma(||p - park||^2), and its velocity the least-norm w meeting that row within its
speed limits, w = clip(lambda a, -u_max, u_max) for the least lambda >= 0 that does (KKT of
min ||w||^2 s.t. a . w >= b over a box); where no w in the box meets it, the corner that comes nearest,
u_max sign(a). The MIQP then fixes an idle robot's w at this (a parameter, like the rows), so its cost is
known before the search: `problem.idle_costs`. A park whose drive would break a task row beyond the slack
cap (the stop would not) is not taken that step: the robot stops.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def least_velocity(a: np.ndarray, b: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """(N, 2): per robot the least-norm w with a_i . w >= b_i and |w_k| <= u_max_ik (a (N, 2), b (N,));
    the box corner u_max sign(a) where the row is out of reach."""
    a, b, u = np.asarray(a, float), np.asarray(b, float), np.asarray(u_max, float)
    mag = np.abs(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        brk = np.where(mag > 0, u / mag, np.inf)  # lambda where axis k saturates
        lo = np.argmin(brk, axis=1)
        rows = np.arange(len(a))
        b_lo, b_hi = brk[rows, lo], brk[rows, 1 - lo]
        # g(lambda) = sum_k min(lambda a_k^2, u_k |a_k|): linear up to b_lo, then one axis saturated
        lam1 = b / np.sum(a * a, axis=1)
        free = a[rows, 1 - lo] ** 2
        lam2 = (b - u[rows, lo] * mag[rows, lo]) / free
        lam = np.where(lam1 <= b_lo, lam1, np.where((free > 0) & (lam2 <= b_hi), lam2, np.inf))
        lam = np.where(b <= 0, 0.0, lam)
        w = np.where(np.isinf(lam)[:, None], u * np.sign(a), np.clip(np.nan_to_num(lam[:, None] * a), -u, u))
    return np.asarray(w)


def idle_velocities(
    points: np.ndarray,
    drift: np.ndarray,
    parks: np.ndarray,
    gamma: Callable[[np.ndarray], np.ndarray],
    u_max: np.ndarray,
    Lg: np.ndarray,
    r: np.ndarray,
    delta_max: float,
) -> np.ndarray:
    """(N, 2): each robot's output velocity were it idle: towards its park (parks (N, 2), NaN: none: the
    stop), the stop where that drive would need a task slack beyond delta_max and the stop would not.
    points (N, 2) output points, m, moving at drift + w; gamma the rows' class-K function; Lg (N, M, 2),
    r (N, M) the task rows."""
    points, parks = np.asarray(points, float), np.asarray(parks, float)
    has = np.all(np.isfinite(parks), axis=1)
    diff = np.where(has[:, None], points - np.where(has[:, None], parks, 0.0), 0.0)
    a = -2.0 * diff  # grad_p h of h = -||p - park||^2: the row a . (drift + w) + gamma(h) >= 0
    w = least_velocity(a, -np.sum(a * drift, axis=1) - gamma(-np.sum(diff**2, axis=1)), u_max)
    w[~has] = 0.0
    slack = r - np.einsum("nmk,nk->nm", Lg, w)
    w[np.any(slack > delta_max, axis=1) & np.all(r <= delta_max, axis=1)] = 0.0
    return w


def team_idle_w(
    cfg: Any,
    ids: Sequence[str],
    kinds: Sequence[str | None],
    terms: Any,
    models: Sequence[Any],
    Lg: np.ndarray,
    r: np.ndarray,
) -> np.ndarray | None:
    """The step's idle velocities for the MIQP (`Problem.idle_w`) from the TeamConfig's parks and the rows'
    TeamTerms; None when no robot may idle or none has a park (every idle robot stops)."""
    if not (cfg.allow_idle and cfg.parks):
        return None
    spots = [cfg.park(rid, kind) for rid, kind in zip(ids, kinds)]
    if not any(spots):
        return None
    parks = np.array([spot or (np.nan, np.nan) for spot in spots], dtype=float)
    u_max = np.array([[m.output_speed_limit] * 2 for m in models], dtype=float)
    return idle_velocities(terms.points, terms.drift, parks, cfg.gamma, u_max, Lg, r, cfg.params.delta_max)
