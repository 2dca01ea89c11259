"""Exact allocation for given per-robot costs: an assignment with convex slot costs.

With every robot's cost c_i(m) for each top task m fixed, the MIQP objective is
    sum_i c_i(top_i) + C * sum_m T_m (pi*_m - n_m / N)^2,
n_m counting the robots on m with s_im > 0. The distribution term is convex
in each n_m, so it is the sum of increasing marginal costs
    d_m(k) = C T_m [(pi*_m - k/N)^2 - (pi*_m - (k-1)/N)^2],  k = 1..N:
task m gets N "slots", the k-th costing d_m(k); because d_m is increasing, an
optimal assignment fills a task's slots in order, so the total it pays is the
true distribution cost. A robot with s_im = 0 takes task m outside the slots
(it does not count towards pi), through one private column holding its best
such task. That is a rectangular linear assignment problem, solved exactly.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

# Stands in for +inf in the assignment matrix (scipy rejects inf); anything
# that picks it is reported infeasible.
_FORBIDDEN = 1e30


def slot_increments(pi_star: np.ndarray, T: np.ndarray, C: float, n_robots: int) -> np.ndarray:
    """d[m, k-1] = marginal distribution cost of the k-th eligible robot on task m."""
    k = np.arange(n_robots + 1)[None, :] / n_robots
    level = C * T[:, None] * (pi_star[:, None] - k) ** 2
    return np.diff(level, axis=1)


def slot_caps(pi_star: np.ndarray, T: np.ndarray, C: float, n_robots: int, upper: float) -> np.ndarray:
    """Most eligible robots any task can have in an allocation of objective <= upper.

    Robot costs are >= 0, so C T_m (pi*_m - n_m/N)^2 <= upper for every task;
    capping the slots there shrinks the assignment matrix without losing any
    allocation that could beat the incumbent.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.sqrt(np.maximum(upper, 0.0) / (C * T))
    cap = np.floor(n_robots * (pi_star + np.where(np.isfinite(reach), reach, np.inf)) + 1e-9)
    return np.clip(np.nan_to_num(cap, nan=n_robots, posinf=n_robots), 0, n_robots).astype(int)


def assign(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, caps=None):
    """Minimise sum_i costs[i, top_i] + distribution cost over top (one task per robot).

    costs (N, M) may hold +inf (that robot cannot take that task); caps (M,)
    optionally limits each task's eligible head-count (see slot_caps). Returns
    (top (N,), value without the constant C*sum T pi*^2) or (None, inf) when
    some robot has no finite option. Deterministic for identical input.
    """
    N, M = costs.shape
    finite = np.isfinite(costs)
    if not np.all(np.any(finite, axis=1)):
        return None, float("inf")
    c = np.where(finite, costs, _FORBIDDEN)
    slot = np.where(eligible[:, :, None], c[:, :, None] + increments[None, :, :], _FORBIDDEN)
    K = increments.shape[1]  # slots per task: the team size (may exceed N here)
    if caps is not None:
        K = max(1, int(np.max(caps)))
        slot = slot[:, :, :K]
        slot[:, np.arange(K)[None, :] >= np.asarray(caps)[:, None]] = _FORBIDDEN
    slot = slot.reshape(N, M * K)  # column m*K + (k-1): the k-th slot of task m
    free_cost = np.where(~eligible, c, _FORBIDDEN)
    free_task = np.argmin(free_cost, axis=1)
    private = np.full((N, N), _FORBIDDEN)
    private[np.arange(N), np.arange(N)] = free_cost[np.arange(N), free_task]
    matrix = np.hstack([slot, private])
    rows, cols = linear_sum_assignment(matrix)
    top = np.empty(N, dtype=int)
    top[rows] = np.where(cols < M * K, cols // K, free_task[rows])
    value = float(matrix[rows, cols].sum())
    if value >= _FORBIDDEN / 2:
        return None, float("inf")
    return top, value


def greedy(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray):
    """A quick allocation (an incumbent, not an optimum): robots in turn take the task
    with the least cost plus marginal distribution cost given the robots before them.

    Its value bounds the optimum from above, which is all `slot_caps` needs. Returns
    top (N,) or None when some robot has no finite cost.
    """
    N, M = costs.shape
    if not np.all(np.any(np.isfinite(costs), axis=1)):
        return None
    order = np.argsort(np.min(costs, axis=1), kind="stable")[::-1]  # the most constrained last
    counts = np.zeros(M, dtype=int)
    top = np.empty(N, dtype=int)
    cols = np.arange(M)
    K = increments.shape[1]
    for i in order:
        extra = np.where(eligible[i], increments[cols, np.minimum(counts, K - 1)], 0.0)
        m = int(np.argmin(costs[i] + extra))
        top[i] = m
        counts[m] += int(eligible[i, m])
    return top
