"""A large team's filter QP by the active-set projection cluster by cluster, rows joining as they bind (compiled).

min ||w - w_nom||^2 s.t. G w <= h: start from the rows violated at w_nom; the robots those pair rows link
are clusters, and each cluster's QP over its rows alone is projected exactly (mrta.sim.projection.project);
then every row is checked at the clusters' answer, the violated ones join (merging the clusters they link)
and only the clusters they touch are projected again. When no row is violated the answer is the exact
optimum of a relaxation that satisfies every row: the optimum of the whole QP. The rows in use only grow,
so it ends. At 1000 robots (team1000: ~10,000 rows, ~400 violated at the nominal inputs, clusters of at
most ~50 robots) this is a few rounds of compiled passes instead of one QP over the team. A cluster that
grows beyond `max_robots` (a jammed crowd: the projection's exchanges cost O(active rows^2)) or a
projection that does not certify its answer returns a status other than SOLVED: the caller then solves
by the lazy clusters and PIQP (mrta.sim.safety_qp._solve_lazy).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mrta.sim.projection import GAVE_UP, SOLVED, VIOLATED, project

_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _root(label: np.ndarray, i: int) -> int:
    while label[i] != i:
        label[i] = label[label[i]]
        i = label[i]
    return i


@_jit
def _violation(r: int, w: np.ndarray, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray) -> float:
    i, j = a[r], b[r]
    return float(ga[r, 0] * w[i, 0] + ga[r, 1] * w[i, 1] + gb[r, 0] * w[j, 0] + gb[r, 1] * w[j, 1])


@_jit
def _project_one(
    robots: np.ndarray,
    rows: np.ndarray,
    local: np.ndarray,
    w: np.ndarray,
    w_nom: np.ndarray,
    a: np.ndarray,
    ga: np.ndarray,
    b: np.ndarray,
    gb: np.ndarray,
    h: np.ndarray,
) -> tuple[int, int]:
    """Project one cluster (its robots, its rows in use) and write its answer into w: (status, active rows)."""
    m, k = len(robots), len(rows)
    for q in range(m):
        local[robots[q]] = q
    la, lb = np.empty(k, np.int64), np.empty(k, np.int64)
    lga, lgb, lh = np.empty((k, 2)), np.empty((k, 2)), np.empty(k)
    for q in range(k):
        r = rows[q]
        la[q], lb[q], lh[q] = local[a[r]], local[b[r]], h[r]
        lga[q, 0], lga[q, 1], lgb[q, 0], lgb[q, 1] = ga[r, 0], ga[r, 1], gb[r, 0], gb[r, 1]
    wn = np.empty((m, 2))
    for q in range(m):
        wn[q, 0], wn[q, 1] = w_nom[robots[q], 0], w_nom[robots[q], 1]
    status, wc, active = project(wn, la, lga, lb, lgb, lh, 4 * k + 20)
    if status == SOLVED:
        for q in range(m):
            w[robots[q], 0], w[robots[q], 1] = wc[q, 0], wc[q, 1]
    return status, len(active)


@_jit
def project_clusters(
    w_nom: np.ndarray,
    a: np.ndarray,
    ga: np.ndarray,
    b: np.ndarray,
    gb: np.ndarray,
    h: np.ndarray,
    max_robots: int,
) -> tuple[int, np.ndarray, int, int, int]:
    """(status, w (n, 2), active rows, clusters projected, the most robots in one) of the filter QP (module doc)."""
    n, R = w_nom.shape[0], h.shape[0]
    w = w_nom.copy()
    used = np.zeros(R, np.bool_)
    dirty = np.zeros(n, np.bool_)
    for r in range(R):
        if _violation(r, w_nom, a, ga, b, gb) - h[r] > VIOLATED:
            used[r] = True
            dirty[a[r]] = dirty[b[r]] = True
    label, local = np.arange(n), np.empty(n, np.int64)
    active = np.zeros(n, np.int64)  # per cluster root: its last projection's active rows
    solved, largest = 0, 0
    while True:
        for r in range(R):  # used pair rows link their robots' clusters
            if used[r] and a[r] != b[r]:
                ra, rb = _root(label, a[r]), _root(label, b[r])
                if ra != rb:
                    label[max(ra, rb)] = min(ra, rb)
        roots = np.empty(n, np.int64)
        size, redo = np.zeros(n, np.int64), np.zeros(n, np.bool_)
        for i in range(n):
            roots[i] = _root(label, i)
            size[roots[i]] += 1
            redo[roots[i]] |= dirty[i]
        n_rows = np.zeros(n, np.int64)
        for r in range(R):
            if used[r]:
                n_rows[roots[a[r]]] += 1
        # the robots and the rows in use of each cluster to project, grouped by root
        start, row_start = np.zeros(n + 1, np.int64), np.zeros(n + 1, np.int64)
        for c in range(n):
            start[c + 1] = start[c] + (size[c] if redo[c] else 0)
            row_start[c + 1] = row_start[c] + (n_rows[c] if redo[c] else 0)
        robots, rows = np.empty(start[n], np.int64), np.empty(row_start[n], np.int64)
        fill, row_fill = start[:n].copy(), row_start[:n].copy()
        for i in range(n):
            c = roots[i]
            if redo[c]:
                robots[fill[c]] = i
                fill[c] += 1
        for r in range(R):
            c = roots[a[r]]
            if used[r] and redo[c]:
                rows[row_fill[c]] = r
                row_fill[c] += 1
        for c in range(n):
            if not redo[c]:
                continue
            if size[c] > max_robots:
                return GAVE_UP, w, 0, solved, size[c]
            status, active[c] = _project_one(
                robots[start[c] : start[c + 1]], rows[row_start[c] : row_start[c + 1]], local, w, w_nom, a, ga, b, gb, h
            )
            if status != SOLVED:
                return status, w, 0, solved, size[c]
            solved += 1
            largest = max(largest, size[c])
        dirty[:] = False
        new = False
        for r in range(R):
            if not used[r] and _violation(r, w, a, ga, b, gb) - h[r] > VIOLATED:
                used[r] = True
                dirty[a[r]] = dirty[b[r]] = True
                new = True
        if not new:
            total = 0
            for c in range(n):
                if roots[c] == c:
                    total += active[c]
            return SOLVED, w, total, solved, largest


def warm_up() -> None:
    """Load the compiled kernel (numba, from its cache) by one tiny call."""
    project_clusters(
        np.zeros((1, 2)),
        np.zeros(1, np.int64),
        np.ones((1, 2)),
        np.zeros(1, np.int64),
        np.zeros((1, 2)),
        np.array([-1.0]),
        10,
    )
