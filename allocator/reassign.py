"""The assignment with convex slot costs (`assignment.assign`), improved from a given start: cycle cancelling.

The search solves one assignment per round, and between rounds (and between steps, from the seed) only a
few robots' costs change: the previous answer is nearly optimal. Instead of building the min-cost flow
from empty (O(N^2 M) at N robots), the start is improved by cancelling negative cycles in its residual
graph until none is left, which is the min-cost flow's optimality condition (docs/method.md sec. 11.5).

The residual graph has M + 2 nodes: the tasks, the free node F (a robot on a task it has no
specialization for: outside the slots, at its cheapest such task) and the sink Z. An arc a -> b is the
cheapest move of one robot now at a to b (c_jb - c_ja); b -> Z adds b's next slot (+increment of its
(n_b + 1)-th robot), Z -> a frees a's last (-increment of its n_a-th); F <-> Z cost nothing. A simple
cycle leaves every node once, so it moves distinct robots and changes every count by at most one:
its cost is exactly the change of the objective. Each round builds the arcs (O(N M)), finds a negative
cycle by Bellman-Ford (O(M^3)) and applies it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_DONE, _FAILED = 0, 1
# A cycle must gain this much (times the largest cost or increment): rounding in path sums never makes a
# zero-cost cycle look negative (the same threshold as `assignment`'s flow).
_GAIN = 1e-13


def reassign(
    costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, start: np.ndarray, max_cycles: int | None = None
) -> tuple[np.ndarray, float] | None:
    """`assignment.assign`'s optimum (top (N,), value without the constant), found from `start` (N,) int.

    None when the start cannot be improved to the optimum here (a start pair of infinite cost, a robot
    without a finite option, more than max_cycles cycles, default 2 N + 16): the caller solves from
    empty. Deterministic for identical input.
    """
    N = costs.shape[0]
    start = np.asarray(start, dtype=np.int64)
    if start.shape != (N,) or N == 0:
        return None
    top = np.empty(N, dtype=np.int64)
    status, value = _cancel(
        np.ascontiguousarray(costs, dtype=float),
        np.ascontiguousarray(eligible, dtype=np.bool_),
        np.ascontiguousarray(increments, dtype=float),
        np.ascontiguousarray(start),
        2 * N + 16 if max_cycles is None else int(max_cycles),
        top,
    )
    return None if status != _DONE else (top, value)


@njit(cache=True, error_model="numpy", nogil=True)
def _arcs(
    costs: np.ndarray,
    eligible: np.ndarray,
    increments: np.ndarray,
    free_cost: np.ndarray,
    at: np.ndarray,
    count: np.ndarray,
    w: np.ndarray,
    by: np.ndarray,
) -> None:
    """The residual graph's arc costs w (M + 2, M + 2) and the robot making each move (by)."""
    N, M = costs.shape
    F, Z = M, M + 1
    inf = np.inf
    w[:] = inf
    for j in range(N):
        a = at[j]
        here = free_cost[j] if a == F else costs[j, a]
        for b in range(M + 1):
            if b == a:
                continue
            there = free_cost[j] if b == F else (costs[j, b] if eligible[j, b] else inf)
            if there < inf and there - here < w[a, b]:
                w[a, b], by[a, b] = there - here, j
    K = increments.shape[1]
    for m in range(M):
        if count[m] < K:
            w[m, Z] = increments[m, count[m]]
        if count[m] > 0:
            w[Z, m] = -increments[m, count[m] - 1]
    w[F, Z] = 0.0
    w[Z, F] = 0.0


@njit(cache=True, error_model="numpy", nogil=True)
def _negative_cycle(w: np.ndarray, gain: float, dist: np.ndarray, pred: np.ndarray, cycle: np.ndarray) -> int:
    """A cycle of w costing less than -gain, as nodes in cycle[:k] (each arc cycle[i] -> cycle[i + 1],
    the last back to the first); returns k, 0 when there is none."""
    V = w.shape[0]
    dist[:] = 0.0  # a virtual source joined to every node
    pred[:] = -1
    last = -1
    for _ in range(V):
        last = -1
        for a in range(V):
            for b in range(V):
                nd = dist[a] + w[a, b]
                if nd < dist[b] - gain:
                    dist[b], pred[b] = nd, a
                    last = b
        if last < 0:
            return 0
    node = last
    for _ in range(V):  # V steps back along pred land on the cycle
        node = pred[node]
    k, x = 0, node
    while True:
        cycle[k] = x
        k += 1
        x = pred[x]
        if x == node or k >= V:
            break
    # pred points backwards: reverse so that arcs run cycle[i] -> cycle[i + 1]
    for i in range(k // 2):
        cycle[i], cycle[k - 1 - i] = cycle[k - 1 - i], cycle[i]
    total = 0.0
    for i in range(k):
        total += w[cycle[i], cycle[(i + 1) % k]]
    return k if x == node and total < -gain else -1


@njit(cache=True, error_model="numpy", nogil=True)
def _cancel(
    costs: np.ndarray,
    eligible: np.ndarray,
    increments: np.ndarray,
    start: np.ndarray,
    max_cycles: int,
    top: np.ndarray,
) -> tuple[int, float]:
    """Cycle cancelling from start (module docstring); fills top (N,), returns (status, value)."""
    N, M = costs.shape
    F, Z = M, M + 1
    inf = np.inf
    scale = 0.0
    free_cost, free_task = np.full(N, inf), np.zeros(N, np.int64)
    for i in range(N):
        for m in range(M):
            c = costs[i, m]
            if c < inf:
                scale = max(scale, abs(c))
                if not eligible[i, m] and c < free_cost[i]:
                    free_cost[i], free_task[i] = c, m
    for m in range(M):
        for k in range(increments.shape[1]):
            scale = max(scale, abs(increments[m, k]))
    gain = _GAIN * scale
    at = np.empty(N, np.int64)
    count = np.zeros(M, np.int64)
    for i in range(N):
        m = start[i]
        if not (0 <= m < M) or not costs[i, m] < inf:
            return _FAILED, inf
        at[i] = m if eligible[i, m] else F
        if eligible[i, m]:
            count[m] += 1
    if M > increments.shape[0] or N > increments.shape[1]:
        return _FAILED, inf
    w = np.empty((M + 2, M + 2))
    by = np.zeros((M + 2, M + 2), np.int64)
    dist, pred, cycle = np.empty(M + 2), np.empty(M + 2, np.int64), np.empty(M + 2, np.int64)
    for _ in range(max_cycles + 1):
        _arcs(costs, eligible, increments, free_cost, at, count, w, by)
        k = _negative_cycle(w, gain, dist, pred, cycle)
        if k == 0:
            value = 0.0
            for i in range(N):
                a = at[i]
                top[i] = free_task[i] if a == F else a
                value += free_cost[i] if a == F else costs[i, a]
            for m in range(M):
                for j in range(count[m]):
                    value += increments[m, j]
            return _DONE, value
        if k < 0:
            return _FAILED, inf  # a cycle rounding spoilt
        for i in range(k):  # the moves; the arcs through Z are the counts' changes, recounted below
            a, b = cycle[i], cycle[(i + 1) % k]
            if a != Z and b != Z:
                at[by[a, b]] = b
        for m in range(M):
            count[m] = 0
        for i in range(N):
            if at[i] != F:
                count[at[i]] += 1
    return _FAILED, inf


def assign_from(
    costs: np.ndarray, eligible: np.ndarray, increments: np.ndarray, start: np.ndarray | None
) -> tuple[np.ndarray | None, float]:
    """`assignment.assign`, improved from `start` when one is given and that works (`reassign`)."""
    from mrta.allocator.assignment import assign

    found = None if start is None else reassign(costs, eligible, increments, start)
    return found if found is not None else assign(costs, eligible, increments)
