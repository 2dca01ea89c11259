"""Reference solver by enumeration: every alpha, each fixed-alpha QP solved on its own.

Deliberately independent of the fast search: the fixed-alpha QP is the whole
team's QP written straight from docs/method.md sec. 4 (all N robots in one PIQP
problem, every big-M prioritisation row included, nothing eliminated), plus the
switch term switch_cost * #{i : prev_i >= 0, top_i != prev_i}. With needs (sec. 12)
the allocations are filtered by their head counts and requirements, written out here
again, and an idle robot (top -1, where allowed) has alpha_i = 0 and w_i = 0 (or its given park
velocity, `idle_w`) in the same QP. The batteries' terms (sec. 13): a robot's hard row Lb_i . w_i >= rb_i
is one more row of the same QP, and an allocation giving a robot a top task it is not allowed is skipped.
Used by the tests and the benchmark as ground truth; exponential in N.
"""

from __future__ import annotations

import itertools

import numpy as np
import piqp

from mrta.allocator.problem import Problem, Solution, distribution_cost, eligible_counts, switch_cost_of


def fixed_alpha_qp(problem: Problem, top: tuple[int, ...] | np.ndarray) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(objective incl. distribution and switch terms, u (N,2), delta (N,M)) of the team QP
    for this alpha, or None if infeasible."""
    N, M = problem.n_robots, problem.n_tasks
    p = problem.params
    nv = N * (2 + M)
    P = np.zeros((nv, nv), order="F")
    G_rows, h = [], []

    def u_idx(i: int) -> int:
        return i * (2 + M)

    def d_idx(i: int, m: int) -> int:
        return i * (2 + M) + 2 + m

    for i in range(N):
        P[u_idx(i), u_idx(i)] = P[u_idx(i) + 1, u_idx(i) + 1] = 2.0
        for m in range(M):
            P[d_idx(i, m), d_idx(i, m)] = 2.0 * p.l * problem.s[i, m]
            row = np.zeros(nv)  # -(Lg . u) - delta <= -r
            row[u_idx(i) : u_idx(i) + 2] = -problem.Lg[i, m]
            row[d_idx(i, m)] = -1.0
            G_rows.append(row)
            h.append(-problem.r[i, m])
            for n in range(M):
                if n == m:
                    continue
                row = np.zeros(nv)  # delta_im - delta_in/kappa <= delta_max (1 - alpha_im)
                row[d_idx(i, m)] = 1.0
                row[d_idx(i, n)] = -1.0 / p.kappa
                G_rows.append(row)
                h.append(p.delta_max * (0.0 if top[i] == m else 1.0))
    parked = np.zeros((N, 2)) if problem.idle_w is None else problem.idle_w
    for i in range(N):
        if problem.barrier is not None and np.isfinite(problem.barrier[i, 2]):
            if top[i] < 0 and problem.barrier[i, 2] > problem.barrier[i, :2] @ parked[i]:
                return None  # an idle robot's fixed w_i (the stop, or its park drive) breaks its hard row
            row = np.zeros(nv)  # -(Lb . u) <= -rb
            row[u_idx(i) : u_idx(i) + 2] = -problem.barrier[i, :2]
            G_rows.append(row)
            h.append(-problem.barrier[i, 2])
    G = np.asfortranarray(np.array(G_rows)) if G_rows else None
    # |w_i - (1 - sum_m alpha_im) w_idle_i| <= u_max sum_m alpha_im: an idle robot (no top task) stops, or
    # drives to its park at the given w_idle_i
    w_lo = np.array([-problem.u_max[i] if top[i] >= 0 else parked[i] for i in range(N)])
    w_hi = np.array([problem.u_max[i] if top[i] >= 0 else parked[i] for i in range(N)])
    x_l = np.concatenate([np.concatenate([w_lo[i], np.zeros(M)]) for i in range(N)])
    x_u = np.concatenate([np.concatenate([w_hi[i], np.full(M, p.delta_max)]) for i in range(N)])
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = 1e-9
    solver.settings.eps_rel = 1e-10
    solver.setup(P=P, c=np.zeros(nv), G=G, h_u=np.array(h) if G_rows else None, x_l=x_l, x_u=x_u)
    if solver.solve() != piqp.PIQP_SOLVED:
        return None
    z = np.array(solver.result.x, copy=True).reshape(N, 2 + M)
    u = np.clip(z[:, :2], w_lo, w_hi)
    delta = np.clip(z[:, 2:], 0.0, p.delta_max)
    value = float(np.sum(u**2) + p.l * np.sum(problem.s * delta**2))
    top = np.array(top)
    return value + distribution_cost(eligible_counts(top, problem), problem) + switch_cost_of(top, problem), u, delta


def meets_needs(problem: Problem, top: tuple[int, ...]) -> bool:
    """Head counts n_min <= #{i : top_i = m} <= n_max and requirements sum_{i : top_i = m} cap_i >= req_m."""
    needs = problem.needs
    if needs is None:
        return True
    for m in range(problem.n_tasks):
        on = [i for i, t in enumerate(top) if t == m]
        if not needs.n_min[m] <= len(on) <= needs.n_max[m]:
            return False
        for k, req in enumerate(needs.requires[m]):
            if sum(needs.capability[i, k] for i in on) < req - 1e-9 * max(1.0, req):
                return False
    return True


def is_allowed(problem: Problem, top: tuple[int, ...]) -> bool:
    """Every robot's top task is one it may take (Problem.allowed; idling is not a task)."""
    if problem.allowed is None:
        return True
    return all(m < 0 or bool(problem.allowed[i, m]) for i, m in enumerate(top))


def solve_by_enumeration(problem: Problem) -> Solution:
    """Global optimum by trying all M^N allocations, (M+1)^N with idling (first optimum in lexicographic order)."""
    N, M = problem.n_robots, problem.n_tasks
    best = None
    choices = ([-1] if problem.allow_idle else []) + list(range(M))
    for top in itertools.product(choices, repeat=N):
        if not meets_needs(problem, top) or not is_allowed(problem, top):
            continue
        res = fixed_alpha_qp(problem, top)
        if res is not None and (best is None or res[0] < best[0]):
            best = (res[0], np.array(top), res[1], res[2])
    if best is None:
        return Solution("infeasible", float("nan"), np.full(N, -1), np.zeros((N, 2)), np.zeros((N, M)))
    return Solution("optimal", best[0], best[1], best[2], best[3], best[0], {"qp_solves": len(choices) ** N})
