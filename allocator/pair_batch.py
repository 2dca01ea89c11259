"""Pair costs carried across steps: the last step's multipliers bound this step's pairs from below.

A robot's rows change little in one period, and so do its pairs' Lagrange multipliers. For ANY
multipliers lambda, mu >= 0 the Lagrangian dual value q(lambda, mu) (the Lagrangian minimised over
the boxes: a closed form, docs/method.md sec. 11.2) is a lower bound on the pair's cost: weak
duality, whatever the data. So the multipliers of every pair solved at one step give valid, and
nearly tight, bounds at the next, for all N M pairs at O(M) each, and the search (`miqp`) then solves
only the pairs it needs (in batches, by `pair_qp.solve_pairs`) instead of all of them up front.
A stale, shuffled or foreign cache can only loosen the bounds, never make the answer wrong.

The multipliers are rebuilt from a certified pair's optimum (u, delta): another row's
lambda_n + mu_n = 2 w_n delta_n goes to its own row when that row sets delta_n, else to its
priority row; lambda_m from stationarity in u (or in the top slack), whichever bounds higher.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mrta.allocator.problem import Problem
from mrta.allocator.robot_qp import top_slack_cap

# q is computed in floating point: it is lowered by this much of the magnitude of its terms, far above
# their rounding, so that it stays a lower bound (and far below the search's 1e-6 gap).
ROUNDING = 1e-12

_jit = njit(cache=True, error_model="numpy", nogil=True)


class PairCache:
    """The multipliers (task rows lam, priority rows mu) of the pairs solved so far, per (robot, top task).

    Only its shape ties it to a problem: a team or task list of another size starts it afresh."""

    def __init__(self) -> None:
        self.lam = np.zeros((0, 0, 0))
        self.mu = np.zeros((0, 0, 0))
        self.have = np.zeros((0, 0), dtype=bool)

    def fits(self, problem: Problem) -> bool:
        """Whether it holds multipliers for problem's shape (any at all)."""
        return self.have.shape == (problem.n_robots, problem.n_tasks) and bool(self.have.any())

    def bounds(self, problem: Problem) -> np.ndarray:
        """(N, M) lower bounds on the pair costs c_i(m) (without the switch term): -inf where none is held."""
        out = np.full((problem.n_robots, problem.n_tasks), -np.inf)
        _bounds(
            *_pair_data(problem),
            self.lam,
            self.mu,
            self.have,
            out,
        )
        return out

    def remember(self, problem: Problem, rows: np.ndarray, cols: np.ndarray, u: np.ndarray, delta: np.ndarray) -> None:
        """Keep the multipliers of the certified optima (u (P, 2), delta (P, M)) of the pairs (rows, cols)."""
        N, M = problem.n_robots, problem.n_tasks
        if self.have.shape != (N, M):
            self.lam, self.mu = np.zeros((N, M, M)), np.zeros((N, M, M))
            self.have = np.zeros((N, M), dtype=bool)
        if len(rows) == 0:
            return
        f = np.ascontiguousarray
        _rebuild(
            *_pair_data(problem),
            f(rows, dtype=np.int64),
            f(cols, dtype=np.int64),
            f(u, dtype=float),
            f(delta, dtype=float),
            self.lam,
            self.mu,
        )
        self.have[rows, cols] = True


@_jit
def _dual(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    lam: np.ndarray,
    mu: np.ndarray,
    kappa: float,
    dmax: float,
    tau: float,
) -> float:
    """q(lambda, mu) of the pair (its rows g (M, 2), r (M,), weights w (M,)), lowered by its rounding; the
    slacks' boxes [0, delta_max], the top one's [0, tau] (`top_slack_cap`: the priority rows imply it)."""
    v0 = v1 = vr = size = 0.0
    sum_mu = 0.0
    for n in range(r.shape[0]):
        v0 += lam[n] * g[n, 0]
        v1 += lam[n] * g[n, 1]
        vr += lam[n] * r[n]
        size += abs(lam[n] * r[n])
        sum_mu += mu[n]
    x0 = min(max(0.5 * v0, -um0), um0)
    x1 = min(max(0.5 * v1, -um1), um1)
    val = vr + x0 * x0 + x1 * x1 - v0 * x0 - v1 * x1
    size += x0 * x0 + x1 * x1 + abs(v0 * x0) + abs(v1 * x1)
    for n in range(r.shape[0]):
        c = lam[n] - kappa * sum_mu if n == m else lam[n] + mu[n]
        cap = tau if n == m else dmax
        if w[n] > 0:
            x = min(max(c / (2.0 * w[n]), 0.0), cap)
            val += w[n] * x * x - c * x
            size += w[n] * x * x + abs(c * x)
        else:
            val -= max(c, 0.0) * cap
            size += max(c, 0.0) * cap
    return val - ROUNDING * size if val == val else -np.inf


@_jit
def _bounds(
    Lg: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    u_max: np.ndarray,
    kappa: float,
    dmax: float,
    tau: float,
    lam: np.ndarray,
    mu: np.ndarray,
    have: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[i, m] = q of the held multipliers of every pair that has them."""
    N, M = r.shape
    for i in range(N):
        for m in range(M):
            if have[i, m]:
                out[i, m] = _dual(Lg[i], r[i], w[i], u_max[i, 0], u_max[i, 1], m, lam[i, m], mu[i, m], kappa, dmax, tau)


@_jit
def _rebuild(
    Lg: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    u_max: np.ndarray,
    kappa: float,
    dmax: float,
    tau: float,
    rows: np.ndarray,
    cols: np.ndarray,
    u: np.ndarray,
    delta: np.ndarray,
    lam_out: np.ndarray,
    mu_out: np.ndarray,
) -> None:
    """The multipliers of the optima (u, delta) of the pairs (rows, cols) into lam_out, mu_out (module doc)."""
    M = r.shape[1]
    lam, mu = np.zeros(M), np.zeros(M)
    for k in range(rows.shape[0]):
        i, m = rows[k], cols[k]
        g, ri, wi = Lg[i], r[i], w[i]
        t = delta[k, m]
        sum_mu = 0.0
        for n in range(M):
            lam[n] = mu[n] = 0.0
            if n == m or not wi[n] > 0:
                continue
            total = 2.0 * wi[n] * delta[k, n]
            if ri[n] - g[n, 0] * u[k, 0] - g[n, 1] * u[k, 1] >= kappa * t:
                lam[n] = total  # the row sets delta_n
            else:
                mu[n] = total  # the priority row does
            sum_mu += mu[n]
        # lambda_m: 2 u = sum_n lambda_n g_n on the free coordinates, or the top slack's stationarity
        e0, e1 = 2.0 * u[k, 0], 2.0 * u[k, 1]
        for n in range(M):
            e0 -= lam[n] * g[n, 0]
            e1 -= lam[n] * g[n, 1]
        free0 = abs(u[k, 0]) < u_max[i, 0] * (1.0 - 1e-12)
        free1 = abs(u[k, 1]) < u_max[i, 1] * (1.0 - 1e-12)
        a0, a1 = g[m, 0] if free0 else 0.0, g[m, 1] if free1 else 0.0
        a2 = a0 * a0 + a1 * a1
        by_u = max((a0 * e0 + a1 * e1) / a2, 0.0) if a2 > 0 else 0.0
        by_t = max(2.0 * wi[m] * t + kappa * sum_mu, 0.0)
        lam[m] = by_u
        q_u = _dual(g, ri, wi, u_max[i, 0], u_max[i, 1], m, lam, mu, kappa, dmax, tau)
        lam[m] = by_t
        q_t = _dual(g, ri, wi, u_max[i, 0], u_max[i, 1], m, lam, mu, kappa, dmax, tau)
        lam[m] = by_u if q_u >= q_t else by_t
        lam_out[i, m, :] = lam
        mu_out[i, m, :] = mu


def _pair_data(problem: Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    """The pair QPs' data as the kernels take it: Lg, r, l*s, u_max (contiguous floats), kappa, delta_max, cap."""
    p, pr = problem, problem.params
    f = np.ascontiguousarray
    return (
        f(p.Lg, dtype=float),
        f(p.r, dtype=float),
        f(pr.l * p.s, dtype=float),
        f(p.u_max, dtype=float),
        float(pr.kappa),
        float(pr.delta_max),
        float(top_slack_cap(pr, p.n_tasks)),
    )
