"""The safety filter's QP, min ||w - w_nom||^2 over sparse rows G w <= h, by a dual active-set method (compiled).

The QP is a projection (identity Hessian), so Goldfarb and Idnani's dual method (Math. Programming 27,
1983) needs no factorisation of the Hessian: from w_nom it adds one violated row at a time, keeping the
exact minimiser over its active set; when no row is violated the KKT conditions hold: the unique
optimum, exact. The answer is recomputed from the final active set and checked (every row within
FEASIBLE of its bound); anything else (an infeasible QP, more than `max_steps`, an ill-conditioned
factor) returns a status other than SOLVED and the caller solves the QP by PIQP, the reference engine,
so the filter's answer never rests on this method alone. An exchange costs O(active rows^2), so the
filter uses it for QPs of up to mrta.sim.safety_qp.ACTIVE_SET_UP_TO robots, or a larger team's while few
of its rows are near binding. The method step by step: docs/method.md sec. 11.3.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from mrta.sim.filter_rows import FEASIBLE  # m/s: the final answer may exceed a row by this much (rounding)

SOLVED, INFEASIBLE, GAVE_UP = 0, 1, 2
VIOLATED = 1e-13  # m/s: a row exceeded by less is not added (rounding of the steps; the answer is checked to FEASIBLE)
NEGATIVE = -1e-10  # a final multiplier may fall this far below 0 (rounding: the point is still KKT to that accuracy)
DEPENDENT = 1e-10  # a row whose part orthogonal to the active rows has |z|^2 below this x |g|^2 is dependent

_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _dot(r: int, s: int, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray) -> float:
    """g_r . g_s of two sparse rows (a one-robot row has g_b = 0, so a == b double-counts nothing)."""
    v = 0.0
    if a[r] == a[s]:
        v += ga[r, 0] * ga[s, 0] + ga[r, 1] * ga[s, 1]
    if a[r] == b[s]:
        v += ga[r, 0] * gb[s, 0] + ga[r, 1] * gb[s, 1]
    if b[r] == a[s]:
        v += gb[r, 0] * ga[s, 0] + gb[r, 1] * ga[s, 1]
    if b[r] == b[s]:
        v += gb[r, 0] * gb[s, 0] + gb[r, 1] * gb[s, 1]
    return v


@_jit
def _value(r: int, w: np.ndarray, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray) -> float:
    """g_r . w, w (n, 2)."""
    i, j = a[r], b[r]
    v: float = ga[r, 0] * w[i, 0] + ga[r, 1] * w[i, 1] + gb[r, 0] * w[j, 0] + gb[r, 1] * w[j, 1]
    return v


@_jit
def _add_row(w: np.ndarray, r: int, t: float, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray) -> None:
    """w += t g_r."""
    i, j = a[r], b[r]
    w[i, 0] += t * ga[r, 0]
    w[i, 1] += t * ga[r, 1]
    w[j, 0] += t * gb[r, 0]
    w[j, 1] += t * gb[r, 1]


@_jit
def _solve_lower(L: np.ndarray, k: int, x: np.ndarray, out: np.ndarray) -> None:
    """out = L[:k, :k]^-1 x."""
    for i in range(k):
        s = x[i]
        for j in range(i):
            s -= L[i, j] * out[j]
        out[i] = s / L[i, i]


@_jit
def _solve_upper(L: np.ndarray, k: int, x: np.ndarray, out: np.ndarray) -> None:
    """out = L[:k, :k]^-T x."""
    for i in range(k - 1, -1, -1):
        s = x[i]
        for j in range(i + 1, k):
            s -= L[j, i] * out[j]
        out[i] = s / L[i, i]


@_jit
def _factor(
    L: np.ndarray, act: np.ndarray, k: int, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray
) -> bool:
    """L[:k, :k] = the Cholesky factor of the active rows' Gram matrix; False when it is not positive definite."""
    for i in range(k):
        for j in range(i + 1):
            s = _dot(act[i], act[j], a, ga, b, gb)
            for q in range(j):
                s -= L[i, q] * L[j, q]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@_jit
def project(
    w_nom: np.ndarray, a: np.ndarray, ga: np.ndarray, b: np.ndarray, gb: np.ndarray, h: np.ndarray, max_steps: int
) -> tuple[int, np.ndarray, np.ndarray]:
    """min ||w - w_nom||^2 s.t. g_r . w <= h_r for every row r: (status, w (n, 2), the active rows).

    status SOLVED (w the exact optimum), INFEASIBLE (no exchange lets a dependent violated row in) or
    GAVE_UP (max_steps exchanges, or a factor lost to rounding)."""
    n, R = w_nom.shape[0], h.shape[0]
    kmax = min(R, 2 * n)  # independent rows in R^2n
    w = w_nom.copy()
    act = np.empty(kmax, np.int64)
    lam = np.zeros(kmax)
    L = np.zeros((kmax, kmax))
    inactive = np.ones(R, np.bool_)
    ng, lv, rv = np.empty(kmax), np.empty(kmax), np.empty(kmax)
    k = 0
    done = False
    for _ in range(max_steps):
        p, worst = -1, VIOLATED  # the most violated row not in A
        for r in range(R):
            if inactive[r]:
                v = _value(r, w, a, ga, b, gb) - h[r]
                if v > worst:
                    p, worst = r, v
        if p < 0:
            done = True
            break
        gp2 = _dot(p, p, a, ga, b, gb)
        lam_p = 0.0
        added = False
        for _drop in range(kmax + 1):
            # r = (G_A G_A^T)^-1 G_A g_p; z = g_p - G_A^T r, |z|^2 = |g_p|^2 - |L^-1 G_A g_p|^2
            for j in range(k):
                ng[j] = _dot(act[j], p, a, ga, b, gb)
            _solve_lower(L, k, ng, lv)
            _solve_upper(L, k, lv, rv)
            zz = gp2
            for j in range(k):
                zz -= lv[j] * lv[j]
            t1, out = np.inf, -1  # the longest step that keeps every active multiplier >= 0
            for j in range(k):
                if rv[j] > 0.0 and lam[j] / rv[j] < t1:
                    t1, out = lam[j] / rv[j], j
            dependent = not zz > DEPENDENT * gp2
            t2 = np.inf if dependent else (_value(p, w, a, ga, b, gb) - h[p]) / zz
            t = min(t1, t2)
            if t == np.inf:
                return INFEASIBLE, w, act[:k].copy()
            if not dependent:  # w -= t z
                _add_row(w, p, -t, a, ga, b, gb)
                for j in range(k):
                    _add_row(w, act[j], t * rv[j], a, ga, b, gb)
            for j in range(k):
                lam[j] -= t * rv[j]
            lam_p += t
            if t2 <= t1:  # p is met: it joins A, its factor row appended
                if k == kmax:
                    return GAVE_UP, w, act[:k].copy()
                for j in range(k):
                    L[k, j] = lv[j]
                L[k, k] = np.sqrt(zz)
                act[k], lam[k] = p, lam_p
                inactive[p] = False
                k += 1
                added = True
                break
            # a multiplier reached 0 first: that row leaves A, and p is tried again
            inactive[act[out]] = True
            for j in range(out, k - 1):
                act[j], lam[j] = act[j + 1], lam[j + 1]
            k -= 1
            if not _factor(L, act, k, a, ga, b, gb):
                return GAVE_UP, w, act[:k].copy()
        if not added:
            return GAVE_UP, w, act[:k].copy()
    if not done:
        return GAVE_UP, w, act[:k].copy()
    return _from_active_set(w, w_nom, act[:k].copy(), L, a, ga, b, gb, h)


@_jit
def _from_active_set(
    w: np.ndarray,
    w_nom: np.ndarray,
    act: np.ndarray,
    L: np.ndarray,
    a: np.ndarray,
    ga: np.ndarray,
    b: np.ndarray,
    gb: np.ndarray,
    h: np.ndarray,
) -> tuple[int, np.ndarray, np.ndarray]:
    """The answer from the active set alone, checked: lambda = (G_A G_A^T)^-1 (G_A w_nom - h_A) (L: its
    Cholesky factor), w = w_nom - G_A^T lambda; SOLVED when every lambda >= NEGATIVE and every row holds."""
    k = act.shape[0]
    ng, lv, rv = np.empty(k), np.empty(k), np.empty(k)
    for j in range(k):
        ng[j] = _value(act[j], w_nom, a, ga, b, gb) - h[act[j]]
    _solve_lower(L, k, ng, lv)
    _solve_upper(L, k, lv, rv)
    w[:] = w_nom
    for j in range(k):
        if not rv[j] >= NEGATIVE:
            return GAVE_UP, w, act
        _add_row(w, act[j], -rv[j], a, ga, b, gb)
    for r in range(h.shape[0]):
        if not _value(r, w, a, ga, b, gb) <= h[r] + FEASIBLE:
            return GAVE_UP, w, act
    return SOLVED, w, act


def warm_up() -> None:
    """Load the compiled kernel (numba, from its cache) by one tiny projection, so that a filter's
    first QP in a real-time loop does not pay it."""
    project(
        np.zeros((1, 2)),
        np.zeros(1, np.int64),
        np.ones((1, 2)),
        np.zeros(1, np.int64),
        np.zeros((1, 2)),
        np.array([-1.0]),
        10,
    )
