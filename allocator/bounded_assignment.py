"""The allocation for given costs under head counts, capable head counts and idling: a bounded min-cost flow
(docs/method.md sec. 12.1).

`assignment.assign` without bounds: robot i takes task m (c_im) or, when allowed, no task (its idle cost); the
distribution term's convex slot costs count the eligible robots on each task; each task's head count (every
robot on it) must lie in [n_min, n_max], and its capable head count (the robots of a set `capable`, which
holds every eligible one) at least n_cap. As a flow: robot -> E_m (eligible) or J_m (capable, not eligible)
or I_m (neither) or Z (idle); E_m -> C_m through the slots (d_m(1), d_m(2), ...: convex, filled in order),
J_m -> C_m and C_m -> H_m and I_m -> H_m free; C_m keeps n_cap units, H_m max(0, n_min - n_cap), and H_m -> t
carries at most n_max - max(n_min, n_cap); Z -> t free. Those kept units are demands (the sink t takes the
rest), and successive shortest paths (Bellman-Ford on the 5M + 2 nodes, robots contracted into the arcs
between E, J, I and Z as in `assignment`) place one robot per path, each path ending at a node still short
of its demand: exact, and a robot left with no path proves the bounds infeasible. `assign_milp` (scipy's
HiGHS on the plain model, with the requirement rows too) is the reference, and the fallback for a path a
rounding-level cycle spoils.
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
    capable: np.ndarray | None = None,
    n_cap: np.ndarray | None = None,
) -> tuple[np.ndarray | None, float]:
    """Minimise sum_i cost of i's choice + distribution cost, each task's head count in [n_min, n_max] and
    at least n_cap[m] of the robots capable[:, m] on it.

    costs (N, M) may hold +inf; idle (N,) each robot's cost with no task (None or +inf: not allowed);
    increments (M, K >= N) from `assignment.slot_increments`; capable (N, M) bool must hold every eligible
    robot of a task with n_cap > 0 (ValueError). Returns (top (N,), -1 for idle; value without the constant
    C sum T pi*^2) or (None, inf) when no choice meets the bounds. Deterministic.
    """
    N, M = costs.shape
    eligible = np.ascontiguousarray(eligible, dtype=np.bool_)
    idle_c = np.full(N, np.inf) if idle is None else np.ascontiguousarray(idle, dtype=float)
    cap = np.zeros((N, M), dtype=np.bool_) if capable is None else np.asarray(capable, dtype=np.bool_)
    need = np.zeros(M, dtype=np.int64) if n_cap is None else np.asarray(n_cap, dtype=np.int64)
    if capable is not None and np.any(eligible[:, need > 0] > cap[:, need > 0]):
        raise ValueError("capable: every eligible robot of a task with n_cap > 0 must be capable")
    lo, hi = np.asarray(n_min, dtype=np.int64), np.minimum(np.asarray(n_max, dtype=np.int64), N)
    bounds = np.empty((3, M), dtype=np.int64)  # the units C_m and H_m keep, H_m -> t's capacity
    held = np.maximum(lo, need)  # the least head count; the counted capable robots are part of it
    bounds[0], bounds[1], bounds[2] = need, held - need, hi - held
    if held.sum() > N or np.any(bounds[2] < 0):
        return None, float("inf")
    top = np.empty(N, dtype=np.int64)
    status, value = _bounded_flow(
        np.ascontiguousarray(costs, dtype=float),
        eligible,
        cap if capable is None else cap > eligible,  # capable, not eligible
        np.ascontiguousarray(increments, dtype=float),
        idle_c,
        bounds,
        top,
    )
    if status == _CYCLE:  # the capable head counts as requirement rows: feature m, task m's
        return assign_milp(costs, eligible, increments, idle, n_min, n_max, cap.astype(float), np.diag(need))
    if status == _NO_PATH:
        return None, float("inf")
    return top, value


@njit(cache=True, error_model="numpy", nogil=True)
def _choice_cost(
    costs: np.ndarray, eligible: np.ndarray, cap_only: np.ndarray, idle: np.ndarray, j: int, node: int
) -> float:
    """Robot j's cost at node: E_m (0..M-1), I_m (M..2M-1), Z (3M) or J_m (3M+2..4M+1); +inf where it cannot
    be (cap_only: capable, not eligible)."""
    M = costs.shape[1]
    if node < M:
        return float(costs[j, node]) if eligible[j, node] else np.inf
    if node < 2 * M:
        m = node - M
        return np.inf if eligible[j, m] or cap_only[j, m] else float(costs[j, m])
    if node == 3 * M:
        return float(idle[j])
    if 3 * M + 2 <= node < 4 * M + 2:
        m = node - 3 * M - 2
        return float(costs[j, m]) if cap_only[j, m] else np.inf
    return np.inf


@njit(cache=True, error_model="numpy", nogil=True)
def _put(w: np.ndarray, arcs: np.ndarray, n: np.ndarray, a: int, b: int, value: float) -> None:
    """Arc a -> b of weight value into w and, when new, the arc list arcs[: n[0]]."""
    if w[a, b] == np.inf:
        arcs[n[0], 0], arcs[n[0], 1] = a, b
        n[0] += 1
    w[a, b] = value


@njit(cache=True, error_model="numpy", nogil=True)
def _structural(
    w: np.ndarray,
    arcs: np.ndarray,
    n: np.ndarray,
    fl: np.ndarray,
    z: int,
    bounds: np.ndarray,
    increments: np.ndarray,
    idle_ok: bool,
) -> None:
    """The residual arcs of the flow's fixed part: slots, free arcs, the sink's. fl (5, M): the flow on E->C
    (slots), J->C, I->H, C->H, H->t."""
    M, K = increments.shape
    t, Z = 3 * M + 1, 3 * M
    for m in range(M):
        H, J, C = 2 * M + m, 3 * M + 2 + m, 4 * M + 2 + m
        if fl[0, m] < K:
            _put(w, arcs, n, m, C, increments[m, fl[0, m]])
        if fl[0, m] > 0:
            _put(w, arcs, n, C, m, -increments[m, fl[0, m] - 1])
        _put(w, arcs, n, J, C, 0.0)
        _put(w, arcs, n, M + m, H, 0.0)
        _put(w, arcs, n, C, H, 0.0)
        if fl[1, m] > 0:
            _put(w, arcs, n, C, J, 0.0)
        if fl[2, m] > 0:
            _put(w, arcs, n, H, M + m, 0.0)
        if fl[3, m] > 0:
            _put(w, arcs, n, H, C, 0.0)
        if fl[4, m] < bounds[2, m]:
            _put(w, arcs, n, H, t, 0.0)
        if fl[4, m] > 0:
            _put(w, arcs, n, t, H, 0.0)
    if idle_ok:
        _put(w, arcs, n, Z, t, 0.0)
        if z > 0:
            _put(w, arcs, n, t, Z, 0.0)


@njit(cache=True, error_model="numpy", nogil=True)
def _node_of(eligible: np.ndarray, cap_only: np.ndarray, j: int, m: int) -> int:
    """Robot j's node when it takes task m: E_m, J_m or I_m."""
    M = eligible.shape[1]
    return m if eligible[j, m] else (3 * M + 2 + m if cap_only[j, m] else M + m)


@njit(cache=True, error_model="numpy", nogil=True)
def _robot_arcs(
    w: np.ndarray,
    by: np.ndarray,
    arcs: np.ndarray,
    n: np.ndarray,
    costs: np.ndarray,
    eligible: np.ndarray,
    cap_only: np.ndarray,
    idle: np.ndarray,
    at: np.ndarray,
    placed: int,
) -> None:
    """The arcs reset: the last round's cleared (w +inf, by -1), then the cheapest move a -> b of one of the
    first `placed` robots between E, I, J and Z (by: which robot)."""
    M = costs.shape[1]
    for k in range(n[0]):
        w[arcs[k, 0], arcs[k, 1]], by[arcs[k, 0], arcs[k, 1]] = np.inf, -1
    n[0] = 0
    for j in range(placed):
        a = at[j]
        here = _choice_cost(costs, eligible, cap_only, idle, j, a)
        for xb in range(M + 1):  # the task nodes j may take, then Z
            b = 3 * M if xb == M else _node_of(eligible, cap_only, j, xb)
            there = float(idle[j]) if xb == M else float(costs[j, xb])
            if b != a and there < np.inf and there - here < w[a, b]:
                _put(w, arcs, n, a, b, there - here)
                by[a, b] = j


@njit(cache=True, error_model="numpy", nogil=True)
def _bellman_ford(
    dist: np.ndarray, pred: np.ndarray, w: np.ndarray, gain: float, arcs: np.ndarray, n_arcs: int
) -> None:
    """Shortest paths from the finite entries of dist over the arcs arcs[:n_arcs] (weights w), in place (a
    relabel must gain `gain`)."""
    V = len(dist)
    pred[:] = -1
    for _ in range(V):  # paths of at most V arcs
        changed = False
        for k in range(n_arcs):
            a, b = arcs[k, 0], arcs[k, 1]
            if dist[a] == np.inf:
                continue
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
    cap_only: np.ndarray,
    increments: np.ndarray,
    idle: np.ndarray,
    bounds: np.ndarray,
    top: np.ndarray,
) -> tuple[int, float]:
    """The flow of the module docstring; fills top (N,), returns (status, value). bounds (3, M): the units
    C_m and H_m keep, H_m -> t's capacity."""
    N, M = costs.shape
    V, Z, t = 5 * M + 2, 3 * M, 3 * M + 1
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
    to_t = N - bounds[0].sum() - bounds[1].sum()  # the units the sink takes
    at = np.full(N, -1, np.int64)
    fl = np.zeros((5, M), np.int64)
    z = np.zeros(1, np.int64)  # robots idle
    w = np.full((V, V), inf)
    by = np.full((V, V), -1, np.int64)
    dist, pred, arcs, n = np.empty(V), np.empty(V, np.int64), np.empty((V * V, 2), np.int64), np.zeros(1, np.int64)
    for i in range(N):
        _robot_arcs(w, by, arcs, n, costs, eligible, cap_only, idle, at, i)
        _structural(w, arcs, n, fl, z[0], bounds, increments, idle_ok)
        dist[:] = inf
        dist[Z] = idle[i]
        for m in range(M):
            dist[_node_of(eligible, cap_only, i, m)] = costs[i, m]
        _bellman_ford(dist, pred, w, gain, arcs, n[0])
        end, best = -1, inf
        for m in range(M):  # a node still short of the units it keeps
            H, C = 2 * M + m, 4 * M + 2 + m
            if fl[0, m] + fl[1, m] - fl[3, m] < bounds[0, m] and dist[C] < best:
                end, best = C, dist[C]
            if fl[3, m] + fl[2, m] - fl[4, m] < bounds[1, m] and dist[H] < best:
                end, best = H, dist[H]
        if z[0] + fl[4].sum() < to_t and dist[t] < best:
            end = t
        if end < 0:
            return _NO_PATH, inf
        node, steps = end, 0
        while pred[node] >= 0:
            a = pred[node]
            _apply(a, node, M, at, by, fl, z)
            node = a
            steps += 1
            if steps > V:
                return _CYCLE, inf
        at[i] = node
    value = 0.0
    for i in range(N):
        a = at[i]
        top[i] = -1 if a == Z else (a if a < M else (a - M if a < 2 * M else a - 3 * M - 2))
        value += _choice_cost(costs, eligible, cap_only, idle, i, a)
    for m in range(M):
        for k in range(fl[0, m]):
            value += increments[m, k]
    return _DONE, value


@njit(cache=True, error_model="numpy", nogil=True)
def _apply(a: int, b: int, M: int, at: np.ndarray, by: np.ndarray, fl: np.ndarray, z: np.ndarray) -> None:
    """One unit of flow along the residual arc a -> b: a robot moves, or a slot, free or sink arc's flow changes."""
    H0, Z, t, J0, C0 = 2 * M, 3 * M, 3 * M + 1, 3 * M + 2, 4 * M + 2
    if a == Z and b == t:
        z[0] += 1
    elif a == t and b == Z:
        z[0] -= 1
    elif b == t:
        fl[4, a - H0] += 1
    elif a == t:
        fl[4, b - H0] -= 1
    elif b >= C0 and a < M:  # E -> C: a slot
        fl[0, a] += 1
    elif a >= C0 and b < M:
        fl[0, b] -= 1
    elif b >= C0 and J0 <= a < C0:
        fl[1, a - J0] += 1
    elif a >= C0 and J0 <= b < C0:
        fl[1, b - J0] -= 1
    elif a >= C0 and H0 <= b < Z:
        fl[3, b - H0] += 1
    elif b >= C0 and H0 <= a < Z:
        fl[3, a - H0] -= 1
    elif H0 <= b < Z and M <= a < H0:
        fl[2, a - M] += 1
    elif H0 <= a < Z and M <= b < H0:
        fl[2, b - M] -= 1
    else:  # a robot arc between E, I, J and Z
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
