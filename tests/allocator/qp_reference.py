"""An independent reference for the MIQP, sharing no QP code with mrta: Clarabel and HiGHS per pair, then
every alpha enumerated (or, for larger teams, scipy's assignment on a slot matrix written here).

Each pair (robot i, top task m) is the QP of docs/method.md sec. 4 written out in z = (u, delta): HiGHS
(scipy's linprog) decides feasibility, by the largest margin e every row can be met with (a pair whose
|e| is tiny is ill-posed: `Reference.ambiguous`), Clarabel gives the value. The slack bounds are
tightened to what a least slack can reach (a fact about the QP, not the project's code): an
interior-point method then stays scaled when delta_max is ~1e6 and the rows ask ~1.
"""

from __future__ import annotations

import itertools

import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment, linprog

AMBIGUOUS_MARGIN = 1e-7  # a pair feasible or infeasible by less than this (relative) is ill-posed


def _caps(Lg, r, umax, top, kappa, dmax):
    M = r.shape[0]
    tau = dmax / kappa if M > 1 else dmax
    reach = r + np.abs(Lg) @ umax
    t_cap = min(tau, max(reach[top], 0.0))
    caps = np.minimum(dmax, np.maximum(np.maximum(reach, kappa * t_cap), 0.0))
    caps[top] = t_cap
    return caps


def _rows(Lg, r, top, kappa):
    """A z <= b: the task rows and the priority rows."""
    M = r.shape[0]
    A = np.zeros((2 * M - 1, 2 + M))
    A[:M, :2] = -Lg
    A[:M, 2:] = -np.eye(M)
    b = np.concatenate([-r, np.zeros(M - 1)])
    for k, n in enumerate(n for n in range(M) if n != top):
        A[M + k, 2 + top] = 1.0
        A[M + k, 2 + n] = -1.0 / kappa
    return A, b


def feasibility_margin(Lg, r, umax, top, kappa, dmax) -> float:
    """max e such that every row holds with e (relative to its size) to spare: e < 0 means infeasible."""
    M = r.shape[0]
    tau = dmax / kappa if M > 1 else dmax
    b = r - dmax
    b[top] = r[top] - tau
    sigma = 1.0 + np.abs(Lg) @ umax + np.abs(b)
    res = linprog(
        [0.0, 0.0, -1.0],
        A_ub=np.hstack([-Lg, sigma[:, None]]),
        b_ub=-b,
        bounds=[(-umax[0], umax[0]), (-umax[1], umax[1]), (None, 1.0)],
        method="highs",
    )
    assert res.status == 0, res.message
    return -res.fun


def pair_cost(Lg, r, s, umax, top, l, kappa, dmax) -> float:
    """The pair's QP value by Clarabel (+inf when HiGHS finds it infeasible)."""
    if feasibility_margin(Lg, r, umax, top, kappa, dmax) < 0:
        return np.inf
    M = r.shape[0]
    A, b = _rows(Lg, r, top, kappa)
    lo = np.concatenate([-umax, np.zeros(M)])
    hi = np.concatenate([umax, _caps(Lg, r, umax, top, kappa, dmax)])
    eye = np.eye(2 + M)
    P = sp.csc_matrix(np.diag(np.concatenate([[2.0, 2.0], 2.0 * l * s])))
    rhs = np.concatenate([b, hi, -lo])
    A_all = sp.csc_matrix(np.vstack([A, eye, -eye]))
    # 1e-10 first; a value near 1e-7 can stall there ("AlmostSolved"), so Clarabel's own 1e-8 is the second try
    for tol in (1e-10, 1e-8):
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
        cones = [clarabel.NonnegativeConeT(rhs.size)]
        sol = clarabel.DefaultSolver(P, np.zeros(2 + M), A_all, rhs, cones, settings).solve()
        if str(sol.status) == "Solved":
            return float(sol.obj_val)
    raise AssertionError(f"the reference QP did not solve: {sol.status}")


class Reference:
    """Pair costs c (N, M) of a Problem, and its optimum over alpha."""

    def __init__(self, problem):
        p, pr = problem, problem.params
        N, M = p.r.shape
        self.problem = problem
        margins = np.array(
            [
                [feasibility_margin(p.Lg[i], p.r[i], p.u_max[i], m, pr.kappa, pr.delta_max) for m in range(M)]
                for i in range(N)
            ]
        )
        self.ambiguous = bool(np.any(np.abs(margins) < AMBIGUOUS_MARGIN))
        self.c = np.array(
            [
                [pair_cost(p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, pr.l, pr.kappa, pr.delta_max) for m in range(M)]
                for i in range(N)
            ]
        )
        self.hopeless = [i for i in range(N) if not np.isfinite(self.c[i]).any()]

    def _distribution(self, top):
        p = self.problem
        N, M = p.r.shape
        n = np.zeros(M)
        for i, m in enumerate(top):
            if m >= 0 and p.s[i, m] > 0:
                n[m] += 1
        return p.params.C * float(np.sum(p.T * (p.pi_star - n / N) ** 2))

    def optimum(self) -> float:
        """The least objective over every alpha of the robots with a feasible pair (the others: no task)."""
        N, M = self.c.shape
        live = [i for i in range(N) if i not in self.hopeless]
        if M ** len(live) > 20000:
            return self._by_assignment(live)
        best = np.inf
        for choice in itertools.product(range(M), repeat=len(live)):
            top = np.full(N, -1)
            top[live] = choice
            cost = sum(self.c[i, top[i]] for i in live)
            if np.isfinite(cost):
                best = min(best, cost + self._distribution(top))
        return best

    def _by_assignment(self, live) -> float:
        """The same minimum as an assignment: task m's k-th eligible robot pays the k-th increment."""
        p = self.problem
        N, M = self.c.shape
        big = 1e30
        levels = p.params.C * p.T[:, None] * (p.pi_star[:, None] - np.arange(N + 1)[None, :] / N) ** 2
        inc = np.diff(levels, axis=1)  # (M, N): convex, so slots fill in order
        cols = []
        for m in range(M):
            cols += [(m, k) for k in range(N)]
        mat = np.full((len(live), len(cols) + len(live)), big)
        for a, i in enumerate(live):
            for j, (m, k) in enumerate(cols):
                if p.s[i, m] > 0 and np.isfinite(self.c[i, m]):
                    mat[a, j] = self.c[i, m] + inc[m, k]
            own = [self.c[i, m] for m in range(M) if p.s[i, m] == 0 and np.isfinite(self.c[i, m])]
            if own:
                mat[a, len(cols) + a] = min(own)
        rows, picked = linear_sum_assignment(mat)
        value = float(mat[rows, picked].sum())
        return np.inf if value >= big / 2 else value + float(np.sum(levels[:, 0]))
