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
def _add_moves(
    costs: np.ndarray,
    eligible: np.ndarray,
    free_cost: np.ndarray,
    at: np.ndarray,
    j: int,
    w: np.ndarray,
    by: np.ndarray,
) -> None:
    """Robot j's moves into its node's row of w (the cheapest move a -> b, ties to the lowest robot index)."""
    M = costs.shape[1]
    a = at[j]
    here = free_cost[j] if a == M else costs[j, a]
    for b in range(M + 1):
        there = free_cost[j] if b == M else (costs[j, b] if eligible[j, b] else np.inf)
        if b != a and there < np.inf:
            d = there - here
            if d < w[a, b] or (d == w[a, b] and j < by[a, b]):
                w[a, b], by[a, b] = d, j


@njit(cache=True, error_model="numpy", nogil=True)
def _refresh(
    costs: np.ndarray,
    eligible: np.ndarray,
    free_cost: np.ndarray,
    members: np.ndarray,
    n_members: np.ndarray,
    a: int,
    gone: int,
    w: np.ndarray,
    by: np.ndarray,
) -> None:
    """Robot `gone` left node a: the moves a -> b it made (by[a, b] == gone) afresh from a's robots (ties to
    the lowest index, as `_add_moves`); the others' cheapest robot is still there."""
    N, M = costs.shape
    for b in range(M + 1):
        if by[a, b] != gone:
            continue
        w[a, b], by[a, b] = np.inf, N
        for p in range(n_members[a]):
            j = members[a, p]
            here = free_cost[j] if a == M else costs[j, a]
            there = free_cost[j] if b == M else (costs[j, b] if eligible[j, b] else np.inf)
            if there < np.inf:
                d = there - here
                if d < w[a, b] or (d == w[a, b] and j < by[a, b]):
                    w[a, b], by[a, b] = d, j


@njit(cache=True, error_model="numpy", nogil=True)
def _join(members: np.ndarray, n_members: np.ndarray, place: np.ndarray, a: int, j: int) -> None:
    members[a, n_members[a]], place[j] = j, n_members[a]
    n_members[a] += 1


@njit(cache=True, error_model="numpy", nogil=True)
def _leave(members: np.ndarray, n_members: np.ndarray, place: np.ndarray, a: int, j: int) -> None:
    n_members[a] -= 1
    last = members[a, n_members[a]]
    members[a, place[j]], place[last] = last, place[j]


@njit(cache=True, error_model="numpy", nogil=True)
def _free_costs(
    costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, free_cost: np.ndarray, free_task: np.ndarray
) -> float:
    """Each robot's cheapest task outside the slots (free_cost, free_task, filled in) and the relabel gain;
    nan when a robot has no finite option."""
    N, M = costs.shape
    scale = 0.0
    for i in range(N):
        has = False
        for m in range(M):
            c = costs[i, m]
            if c < np.inf:
                has = True
                scale = max(scale, abs(c))
                if not eligible[i, m] and c < free_cost[i]:
                    free_cost[i], free_task[i] = c, m
        if not has:
            return np.nan
    for m in range(M):
        for k in range(N):
            scale = max(scale, abs(increments[m, k]))
    return _GAIN * scale


@njit(cache=True, error_model="numpy", nogil=True)
def _flow(costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, top: np.ndarray) -> tuple[int, float]:
    """The min-cost flow of the module docstring; fills top (N,), returns (status, value)."""
    N, M = costs.shape
    F = M  # the free node
    inf = np.inf
    free_cost, free_task = np.full(N, inf), np.zeros(N, np.int64)
    gain = _free_costs(costs, eligible, increments, free_cost, free_task)
    if gain != gain:
        return _NO_PATH, inf
    at = np.full(N, -1, np.int64)  # each placed robot's node
    count = np.zeros(M, np.int64)
    # the cheapest move a -> b of a placed robot and the robot making it, kept up to date as robots move
    # (only the nodes on a path change: O(N) per node instead of rebuilding O(N M) per robot)
    w = np.full((M + 1, M + 1), inf)
    by = np.full((M + 1, M + 1), N, np.int64)
    dist, pred = np.empty(M + 1), np.empty(M + 1, np.int64)
    path, gone = np.empty(M + 2, np.int64), np.empty(M + 2, np.int64)
    members, n_members, place = np.empty((M + 1, N), np.int64), np.zeros(M + 1, np.int64), np.empty(N, np.int64)
    for i in range(N):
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
            j = by[a, node]
            _leave(members, n_members, place, a, j)
            _join(members, n_members, place, node, j)
            at[j] = node
            node = a
            path[arcs], gone[arcs] = a, j
            arcs += 1
            if arcs > M + 1:
                return _CYCLE, inf
        at[i] = node
        _join(members, n_members, place, node, i)
        for k in range(arcs):  # each node a robot left: the moves it made, afresh from the node's robots
            _refresh(costs, eligible, free_cost, members, n_members, path[k], gone[k], w, by)
        for k in range(arcs):  # the robots that moved, and the new one: their moves from where they are
            _add_moves(costs, eligible, free_cost, at, gone[k], w, by)
        _add_moves(costs, eligible, free_cost, at, i, w, by)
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
