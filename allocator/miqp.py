"""Exact solver for the task-allocation MIQP (docs/method.md sec. 4 and 8; the paper's eq. (4)).

A bound-and-refine search over alpha that exploits the MIQP's structure: for a fixed alpha the QP
separates per robot, so an allocation's objective is the robots' pair costs c_i(m) plus the distribution
term. Unsolved pair costs are replaced by cheap valid lower bounds; the best allocation under them, an
assignment with convex slot costs solved exactly, is a lower bound on the optimum; the pairs it uses are
solved exactly (an incumbent), and the loop repeats until incumbent - bound <= rel_gap * max(1, |incumbent|).
Every round solves at least one new pair, so it ends after at most N*M QPs. On ties the seed (the previous
step's alpha) is kept. The algorithm step by step: docs/method.md sec. 11.4.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from mrta.allocator.assignment import slot_increments
from mrta.allocator.pair_bounds import pair_lower_bounds, top_row_bounds  # noqa: F401 - part of the solver's interface
from mrta.allocator.pair_costs import DEFAULT_ENGINE, PairCosts
from mrta.allocator.problem import Problem, Solution, distribution_cost, eligible_counts
from mrta.allocator.reassign import assign_from


def warm_up() -> None:
    """Load the search's compiled kernels (mrta.allocator.pair_qp, mrta.allocator.assignment) by solving a small instance.

    numba loads a kernel's machine code at its first call (~0.5 s from its cache; an install's first run
    compiles, ~10 s): an allocator calls this when it is built, so that its first step does not pay it, in
    real time (a whole period's overrun, and a spike in every latency figure) and in the timed loops."""
    from mrta.allocator.random_instances import random_problem

    warm = random_problem(np.random.default_rng(0), 4, 3)
    solve(warm, seed_top=solve(warm, engine="native").top, engine="native")  # the seeded path: `reassign`
    from mrta.allocator.feasibility import warm_up as feasibility_warm_up

    feasibility_warm_up()


def solve(
    problem: Problem, seed_top: Sequence[int] | None = None, rel_gap: float = 1e-6, engine: str | None = None
) -> Solution:
    """The task-allocation MIQP's certified global optimum.

    Parameters
    ----------
    problem : Problem
        One instance: rows Lg (N, M, 2), r (N, M), specializations s (N, M),
        output-speed limits u_max (N, 2) in m/s, pi_star (M,), T (M,), Params.
    seed_top : sequence of int, length N, optional
        The previous step's top task per robot: an incumbent to start from,
        kept on ties (it changes the work, not the optimum).
    rel_gap : float
        Stop when the bound is within rel_gap * max(1, |objective|) of the
        incumbent (default 1e-6).
    engine : str, optional
        How the pair QPs are solved, "native" (default) or "piqp" (see
        `mrta.allocator.pair_costs`); the answer is the same either way.

    Returns
    -------
    Solution
        status "optimal" (u (N, 2) m/s, top (N,), delta (N, M), bound: proven within rel_gap),
        "infeasible" (the robots without a feasible top row in `infeasible_robots`), or, when a pair
        QP could be neither solved nor proven infeasible, "suboptimal" (the best allocation found, its
        bound and gap in stats) or "unresolved" (none found: every robot -1, u = 0, the safe command).
    """
    t0 = time.perf_counter()
    N, M = problem.n_robots, problem.n_tasks
    pr = problem.params
    eligible = problem.s > 0
    increments = slot_increments(problem.pi_star, problem.T, pr.C, N)
    constant = pr.C * float(np.sum(problem.T * problem.pi_star**2))
    costs = PairCosts(problem, engine or DEFAULT_ENGINE)
    exact = costs.exact  # c_i(m) + switch once known (+inf: infeasible); updated in place
    stats = costs.stats
    stats["rounds"] = 0

    def exact_value(top) -> float:
        rows = np.flatnonzero(top >= 0)
        return float(exact[rows, top[rows]].sum()) + distribution_cost(eligible_counts(top, problem), problem)

    seed = None
    if seed_top is not None and len(seed_top) == N and all(0 <= int(m) < M for m in seed_top):
        seed = np.asarray(seed_top, dtype=int)
        costs.evaluate(np.arange(N), seed)

    best_top, best_value = None, np.inf
    if seed is not None and np.all(np.isfinite(exact[np.arange(N), seed])):
        best_top, best_value = seed.copy(), exact_value(seed)

    # each round's assignment starts from the last (the seed first): between rounds few costs change
    start = seed
    active = np.arange(N)  # robots still feasible for some task
    every = True  # active holds every robot: est and eligible need no gathering
    bound = -np.inf
    unresolved = False
    while True:
        stats["rounds"] += 1
        est = costs.estimate()
        hopeless = ~np.isfinite(est).any(1)
        if hopeless.any():
            # est <= c everywhere, so these robots are infeasible for every top
            # task: the MIQP is infeasible. Carry on for the others (fallback).
            still = np.flatnonzero(~hopeless)
            start = start if still.size == active.size else None  # another robot fell out: rows renumbered
            active, every = still, False
            if active.size == 0:
                break
        est_a, eligible_a = (est, eligible) if every else (est[active], eligible[active])
        sub_top, sub_value = assign_from(est_a, eligible_a, increments, start)
        start = sub_top
        bound = sub_value + constant
        costs.evaluate(active, sub_top)
        top = np.full(N, -1)
        top[active] = sub_top
        if np.isfinite(exact[active, sub_top]).all():
            # the incumbent again (the seed, most steps): its value is known
            value = best_value if best_top is not None and np.array_equal(top, best_top) else exact_value(top)
            # Strictly better beyond rounding, so an optimal seed survives ties.
            if best_top is None or value < best_value - 1e-12 * max(1.0, abs(best_value)):
                best_top, best_value = top, value
        # An incumbent with every robot feasible means no robot ever becomes
        # hopeless, so the incumbent and the bound always refer to one problem.
        if best_top is not None and best_value - bound <= rel_gap * max(1.0, abs(best_value)):
            break
        if costs.unresolved[active, sub_top].any():
            # the relaxation rests on a pair no engine could solve: its bound stays valid, but the
            # gap cannot close. Never seen on well-posed instances; reported, not hidden.
            unresolved = True
            break

    is_active = np.zeros(N, dtype=bool)
    is_active[active] = True
    infeasible = [int(i) for i in np.flatnonzero(~is_active)]
    stats["time_s"] = time.perf_counter() - t0
    if best_top is None:
        return Solution(
            "unresolved" if unresolved else "infeasible",
            float("nan"),
            np.full(N, -1),
            np.zeros((N, 2)),
            np.zeros((N, M)),
            bound,
            stats,
            infeasible,
        )
    rows = np.flatnonzero(best_top >= 0)
    u = np.zeros((N, 2))
    delta = np.zeros((N, M))
    u[rows], delta[rows] = costs.u[rows, best_top[rows]], costs.delta[rows, best_top[rows]]
    status = "infeasible" if infeasible else ("suboptimal" if unresolved else "optimal")
    stats["gap"] = float(best_value - bound)
    return Solution(status, best_value, best_top, u, delta, bound, stats, infeasible)
