"""The allocation for given costs under head counts and idling: a bounded min-cost flow (docs/method.md sec. 12.1).

`assignment.assign` without bounds: robot i takes task m (c_im) or, when allowed, no task (its idle cost); the
distribution term's convex slot costs count the eligible robots on each task; each task's head count (every
robot on it) must lie in [n_min, n_max]. As a flow: robot -> E_m (eligible) or I_m (not) or Z (idle);
E_m -> H_m through the slots (d_m(1), d_m(2), ...: convex, filled in order), I_m -> H_m free; H_m -> t
carries [n_min, n_max], Z -> t free. The lower bounds become demands (H_m needs n_min units, t the rest), and
successive shortest paths (Bellman-Ford on the 3M + 2 nodes, robots contracted into the arcs between E, I and
Z as in `assignment`) place one robot per path, each path ending at a node still short of its demand: exact,
and a robot left with no path proves the bounds infeasible. `assign_milp` (scipy's HiGHS on the same model,
with the requirement rows too) is the reference, and the fallback for a path a rounding-level cycle spoils.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mrta.allocator.assignment import _CYCLE, _DONE, _GAIN, _NO_PATH


def assign_bounded(
    costs: np.ndarray,
    eligible: np.ndarray,
    increments: np.ndarray,
    idle: np.ndarray | None,
    n_min: np.ndarray,
    n_max: np.ndarray,
) -> tuple[np.ndarray | None, float]:
    """Minimise sum_i cost of i's choice + distribution cost, each task's head count in [n_min, n_max].

    costs (N, M) may hold +inf; idle (N,) each robot's cost with no task (None or +inf: not allowed);
    increments (M, K >= N) from `assignment.slot_increments`. Returns (top (N,), -1 for idle; value without
    the constant C sum T pi*^2) or (None, inf) when no choice meets the bounds. Deterministic.
    """
    N, M = costs.shape
    idle_c = np.full(N, np.inf) if idle is None else np.asarray(idle, dtype=float)
    lo, hi = np.asarray(n_min, dtype=np.int64), np.minimum(np.asarray(n_max, dtype=np.int64), N)
    if lo.sum() > N or np.any(lo > hi):
        return None, float("inf")
    top = np.empty(N, dtype=np.int64)
    status, value = _bounded_flow(
        np.ascontiguousarray(costs, dtype=float),
        np.ascontiguousarray(eligible, dtype=np.bool_),
        np.ascontiguousarray(increments, dtype=float),
        np.ascontiguousarray(idle_c),
        np.ascontiguousarray(lo),
        np.ascontiguousarray(hi),
        top,
    )
    if status == _CYCLE:
        return assign_milp(costs, eligible, increments, idle, n_min, n_max)
    if status == _NO_PATH:
        return None, float("inf")
    return top, value


@njit(cache=True, error_model="numpy", nogil=True)
def _choice_cost(costs: np.ndarray, eligible: np.ndarray, idle: np.ndarray, j: int, node: int) -> float:
    """Robot j's cost at node: E_m (0..M-1), I_m (M..2M-1) or Z (3M); +inf where it cannot be."""
    M = costs.shape[1]
    if node < M:
        return float(costs[j, node]) if eligible[j, node] else np.inf
    if node < 2 * M:
        return np.inf if eligible[j, node - M] else float(costs[j, node - M])
    return float(idle[j])


@njit(cache=True, error_model="numpy", nogil=True)
def _structural(
    w: np.ndarray,
    M: int,
    e: np.ndarray,
    ic: np.ndarray,
    g: np.ndarray,
    z: int,
    spare: np.ndarray,
    increments: np.ndarray,
    idle_ok: bool,
) -> None:
    """The residual arcs of the flow's fixed part into w (V, V): slots, free arcs, the sink's."""
    K = increments.shape[1]
    t, Z = 3 * M + 1, 3 * M
    for m in range(M):
        H = 2 * M + m
        if e[m] < K:
            w[m, H] = increments[m, e[m]]
        if e[m] > 0:
            w[H, m] = -increments[m, e[m] - 1]
        w[M + m, H] = 0.0
        if ic[m] > 0:
            w[H, M + m] = 0.0
        if g[m] < spare[m]:
            w[H, t] = 0.0
        if g[m] > 0:
            w[t, H] = 0.0
    if idle_ok:
        w[Z, t] = 0.0
        if z > 0:
            w[t, Z] = 0.0


@njit(cache=True, error_model="numpy", nogil=True)
def _robot_arcs(
    w: np.ndarray,
    by: np.ndarray,
    costs: np.ndarray,
    eligible: np.ndarray,
    idle: np.ndarray,
    at: np.ndarray,
    placed: int,
) -> None:
    """w (V, V) reset to the cheapest move a -> b of one of the first `placed` robots between E, I and Z
    (by: which robot); every other arc +inf."""
    M = costs.shape[1]
    Z = 3 * M
    w[:] = np.inf
    by[:] = -1
    for j in range(placed):
        a = at[j]
        here = _choice_cost(costs, eligible, idle, j, a)
        for xb in range(2 * M + 1):  # the robots' nodes: E_m, I_m and (last) Z
            b = Z if xb == 2 * M else xb
            there = _choice_cost(costs, eligible, idle, j, b)
            if b != a and there < np.inf and there - here < w[a, b]:
                w[a, b], by[a, b] = there - here, j


@njit(cache=True, error_model="numpy", nogil=True)
def _bellman_ford(dist: np.ndarray, pred: np.ndarray, w: np.ndarray, gain: float) -> None:
    """Shortest paths from the finite entries of dist over arcs w, in place (a relabel must gain `gain`)."""
    V = len(dist)
    pred[:] = -1
    for _ in range(V):  # paths of at most V arcs
        changed = False
        for a in range(V):
            if dist[a] == np.inf:
                continue
            for b in range(V):
                nd = dist[a] + w[a, b]
                if nd < dist[b] - gain:
                    dist[b], pred[b] = nd, a
                    changed = True
        if not changed:
            break


@njit(cache=True, error_model="numpy", nogil=True)
def _bounded_flow(
    costs: np.ndarray,
    eligible: np.ndarray,
    increments: np.ndarray,
    idle: np.ndarray,
    n_min: np.ndarray,
    n_max: np.ndarray,
    top: np.ndarray,
) -> tuple[int, float]:
    """The flow of the module docstring; fills top (N,), returns (status, value)."""
    N, M = costs.shape
    V, Z, t = 3 * M + 2, 3 * M, 3 * M + 1
    inf = np.inf
    idle_ok = False
    scale = 0.0
    for i in range(N):
        if idle[i] < inf:
            idle_ok = True
            scale = max(scale, abs(idle[i]))
        for m in range(M):
            if costs[i, m] < inf:
                scale = max(scale, abs(costs[i, m]))
    for m in range(M):
        for k in range(increments.shape[1]):
            scale = max(scale, abs(increments[m, k]))
    gain = _GAIN * scale
    spare = n_max - n_min
    at = np.full(N, -1, np.int64)
    e, ic, g = np.zeros(M, np.int64), np.zeros(M, np.int64), np.zeros(M, np.int64)
    z = np.zeros(1, np.int64)  # robots idle
    w = np.empty((V, V))
    by = np.full((V, V), -1, np.int64)
    dist, pred = np.empty(V), np.empty(V, np.int64)
    for i in range(N):
        _robot_arcs(w, by, costs, eligible, idle, at, i)
        _structural(w, M, e, ic, g, z[0], spare, increments, idle_ok)
        for node in range(V):
            dist[node] = _choice_cost(costs, eligible, idle, i, node) if node < 2 * M or node == Z else inf
        _bellman_ford(dist, pred, w, gain)
        end, best = -1, inf
        for m in range(M):  # a task still short of its n_min
            H = 2 * M + m
            if e[m] + ic[m] - g[m] < n_min[m] and dist[H] < best:
                end, best = H, dist[H]
        placed_t = z[0]
        for m in range(M):
            placed_t += g[m]
        if placed_t < N - n_min.sum() and dist[t] < best:
            end = t
        if end < 0:
            return _NO_PATH, inf
        node, arcs = end, 0
        while pred[node] >= 0:
            a = pred[node]
            _apply(a, node, M, at, by, e, ic, g, z)
            node = a
            arcs += 1
            if arcs > V:
                return _CYCLE, inf
        at[i] = node
    value = 0.0
    for i in range(N):
        a = at[i]
        top[i] = -1 if a == Z else (a if a < M else a - M)
        value += _choice_cost(costs, eligible, idle, i, a)
    for m in range(M):
        for k in range(e[m]):
            value += increments[m, k]
    return _DONE, value


@njit(cache=True, error_model="numpy", nogil=True)
def _apply(
    a: int, b: int, M: int, at: np.ndarray, by: np.ndarray, e: np.ndarray, ic: np.ndarray, g: np.ndarray, z: np.ndarray
) -> None:
    """One unit of flow along the residual arc a -> b: a robot moves, or a slot, free or sink arc's flow changes."""
    H0, Z, t = 2 * M, 3 * M, 3 * M + 1
    if a == Z and b == t:
        z[0] += 1
    elif a == t and b == Z:
        z[0] -= 1
    elif H0 <= b < H0 + M and a == b - H0:
        e[a] += 1
    elif H0 <= a < H0 + M and b == a - H0:
        e[b] -= 1
    elif H0 <= b < H0 + M and a == b - M:
        ic[a - M] += 1
    elif H0 <= a < H0 + M and b == a - M:
        ic[b - M] -= 1
    elif H0 <= a < H0 + M and b == t:
        g[a - H0] += 1
    elif a == t and H0 <= b < H0 + M:
        g[b - H0] -= 1
    elif a != t and b != t:  # a robot arc between E, I and Z
        at[by[a, b]] = b


def assign_milp(
    costs: np.ndarray,
    eligible: np.ndarray,
    increments: np.ndarray,
    idle: np.ndarray | None,
    n_min: np.ndarray,
    n_max: np.ndarray,
    capability: np.ndarray | None = None,
    requires: np.ndarray | None = None,
) -> tuple[np.ndarray | None, float]:
    """`assign_bounded`, with requirement rows sum_i cap_ik [top_i = m] >= req_mk if given, by scipy's HiGHS
    MILP on the plain model (one 0/1 variable per finite choice, slot variables y_mk in [0, 1]): the reference."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    N, M = costs.shape
    K = increments.shape[1]
    idle_c = np.full(N, np.inf) if idle is None else np.asarray(idle, dtype=float)
    full = np.hstack([np.asarray(costs, dtype=float), idle_c[:, None]])  # column M: idle
    choice = np.argwhere(np.isfinite(full))  # (robot, column) per 0/1 variable
    nx = len(choice)
    c = np.concatenate([full[choice[:, 0], choice[:, 1]], increments.reshape(-1)])
    rows, lo, hi = [], [], []

    def row(entries: list[tuple[int, float]], low: float, high: float) -> None:
        r = np.zeros(nx + M * K)
        for k, v in entries:
            r[k] += v
        rows.append(r)
        lo.append(low)
        hi.append(high)

    for i in range(N):
        row([(int(k), 1.0) for k in np.flatnonzero(choice[:, 0] == i)], 1.0, 1.0)
    on = [np.flatnonzero(choice[:, 1] == m) for m in range(M)]
    for m in range(M):
        elig = [(int(k), -1.0) for k in on[m] if eligible[choice[k, 0], m]]
        row(elig + [(nx + m * K + k, 1.0) for k in range(K)], 0.0, 0.0)
        row([(int(k), 1.0) for k in on[m]], float(n_min[m]), float(n_max[m]))
        if requires is not None and capability is not None:
            for f in np.flatnonzero(np.asarray(requires)[m] > 0):
                row([(int(k), float(capability[choice[k, 0], f])) for k in on[m]], float(requires[m, f]), np.inf)
    integrality = np.concatenate([np.ones(nx), np.zeros(M * K)])
    res = milp(
        c,
        constraints=LinearConstraint(np.array(rows), lo, hi),
        integrality=integrality,
        bounds=Bounds(0.0, 1.0),
        options={"mip_rel_gap": 1e-12},
    )
    if res.status != 0 or res.x is None:
        return None, float("inf")
    x = np.round(res.x[:nx]).astype(bool)
    top = np.full(N, -1, dtype=np.int64)
    for i, col in choice[x]:
        top[i] = -1 if col == M else col
    return top, float(res.fun)
