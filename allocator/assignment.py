"""Exact allocation for given per-robot costs: an assignment with convex slot costs.

With every robot's cost c_i(m) fixed, the MIQP objective is sum_i c_i(top_i) + C sum_m T_m (pi*_m - n_m/N)^2,
n_m counting the robots on m with s_im > 0. The distribution term is convex in each n_m, so task m gets N
"slots" at increasing marginal costs, which an optimal assignment fills in order; a robot with s_im = 0
takes m outside the slots. That is a rectangular linear assignment problem, solved exactly as a min-cost
flow (compiled, numba) on M + 1 nodes by successive shortest paths (Bellman-Ford); a path a rounding-level
cycle spoils falls back to scipy's `linear_sum_assignment` on the slot matrix (`assign_lsap`, also the
tests' reference). The construction in full: docs/method.md sec. 11.5.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Stands in for +inf in assign_lsap's matrix (scipy rejects inf); anything
# that picks it is reported infeasible.
_FORBIDDEN = 1e30


def slot_increments(pi_star: np.ndarray, T: np.ndarray, C: float, n_robots: int) -> np.ndarray:
    """d[m, k-1] = marginal distribution cost of the k-th eligible robot on task m."""
    # (pi - k/N)^2 - (pi - (k-1)/N)^2 = ((2k - 1)/N - 2 pi)/N: one product, no differences of large levels
    odd = np.arange(1, 2 * n_robots, 2) / n_robots
    d: np.ndarray = (C / n_robots) * T[:, None] * (odd[None, :] - 2.0 * pi_star[:, None])
    return d


def assign(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Minimise sum_i costs[i, top_i] + distribution cost over top (one task per robot).

    costs (N, M) may hold +inf (that robot cannot take that task); increments (M, K)
    from slot_increments (K >= N slots per task). Returns (top (N,), value without
    the constant C*sum T pi*^2) or (None, inf) when some robot has no finite option.
    Deterministic for identical input.
    """
    top = np.empty(costs.shape[0], dtype=np.int64)
    status, value = _flow(
        np.ascontiguousarray(costs, dtype=float),
        np.ascontiguousarray(eligible, dtype=np.bool_),
        np.ascontiguousarray(increments, dtype=float),
        top,
    )
    if status == _CYCLE:
        return assign_lsap(costs, eligible, increments)
    if status == _NO_PATH:
        return None, float("inf")
    return top, value


_DONE, _NO_PATH, _CYCLE = 0, 1, 2
# A relabel must gain this much (times the largest cost or increment): rounding in path sums
# (a few ulps of that scale) then never makes a zero-cost cycle look negative.
_GAIN = 1e-13


@njit(cache=True, error_model="numpy", nogil=True)
def _flow(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, top: np.ndarray) -> tuple[int, float]:
    """The min-cost flow of the module docstring; fills top (N,), returns (status, value)."""
    N, M = costs.shape
    F = M  # the free node
    inf = np.inf
    scale = 0.0
    free_cost, free_task = np.full(N, inf), np.zeros(N, np.int64)
    for i in range(N):
        has = False
        for m in range(M):
            c = costs[i, m]
            if c < inf:
                has = True
                scale = max(scale, abs(c))
                if not eligible[i, m] and c < free_cost[i]:
                    free_cost[i], free_task[i] = c, m
        if not has:
            return _NO_PATH, inf
    for m in range(M):
        for k in range(N):
            scale = max(scale, abs(increments[m, k]))
    gain = _GAIN * scale
    at = np.full(N, -1, np.int64)  # each placed robot's node
    count = np.zeros(M, np.int64)
    w = np.empty((M + 1, M + 1))  # the cheapest move a -> b ...
    by = np.empty((M + 1, M + 1), np.int64)  # ... and the robot making it
    dist, pred = np.empty(M + 1), np.empty(M + 1, np.int64)
    for i in range(N):
        w[:] = inf
        for j in range(i):
            a = at[j]
            here = free_cost[j] if a == F else costs[j, a]
            for b in range(M + 1):
                there = free_cost[j] if b == F else (costs[j, b] if eligible[j, b] else inf)
                if b != a and there < inf and there - here < w[a, b]:
                    w[a, b], by[a, b] = there - here, j
        for m in range(M):
            dist[m] = costs[i, m] if eligible[i, m] else inf
        dist[F] = free_cost[i]
        pred[:] = -1
        for _ in range(M + 1):  # Bellman-Ford: paths of at most M + 1 arcs
            changed = False
            for a in range(M + 1):
                if dist[a] == inf:
                    continue
                for b in range(M + 1):
                    nd = dist[a] + w[a, b]
                    if nd < dist[b] - gain:
                        dist[b], pred[b] = nd, a
                        changed = True
            if not changed:
                break
        end, best = -1, inf
        for m in range(M):
            if dist[m] < inf and dist[m] + increments[m, count[m]] < best:
                end, best = m, dist[m] + increments[m, count[m]]
        if dist[F] < best:
            end = F
        if end < 0:
            return _NO_PATH, inf
        if end < M:
            count[end] += 1
        node, arcs = end, 0
        while pred[node] >= 0:  # the robots on the path move one node on
            a = pred[node]
            at[by[a, node]] = node
            node = a
            arcs += 1
            if arcs > M + 1:
                return _CYCLE, inf
        at[i] = node
    value = 0.0
    for i in range(N):
        a = at[i]
        top[i] = free_task[i] if a == F else a
        value += free_cost[i] if a == F else costs[i, a]
    for m in range(M):
        for k in range(count[m]):
            value += increments[m, k]
    return _DONE, value


def assign_lsap(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray) -> tuple[np.ndarray | None, float]:
    """`assign` by scipy's linear_sum_assignment on the slot matrix (N, M K + N): the reference."""
    from scipy.optimize import linear_sum_assignment

    N, M = costs.shape
    finite = np.isfinite(costs)
    if not np.all(np.any(finite, axis=1)):
        return None, float("inf")
    c = np.where(finite, costs, _FORBIDDEN)
    slot = np.where(eligible[:, :, None], c[:, :, None] + increments[None, :, :], _FORBIDDEN)
    K = increments.shape[1]  # slots per task: the team size (may exceed N here)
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
