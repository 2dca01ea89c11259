"""Exact solver for the task-allocation MIQP (docs/method.md sec. 4 and 8; the paper's eq. (4)).

A bound-and-refine search over alpha that exploits the MIQP's structure: for a fixed alpha the QP
separates per robot, so an allocation's objective is the robots' pair costs c_i(m) plus the distribution
term. Unsolved pair costs are replaced by cheap valid lower bounds; the best allocation under them, an
assignment with convex slot costs solved exactly, is a lower bound on the optimum; the pairs it uses are
solved exactly (an incumbent), and the loop repeats until incumbent - bound <= max(rel_gap * |incumbent|, ABS_GAP).
Every round solves at least one new pair, so it ends after at most N*M QPs. On ties the seed (the previous
step's alpha) is kept. The algorithm step by step: docs/method.md sec. 11.4.

With needs (sec. 12): head counts, idling and the requirements as capable head counts are part of the
assignment (a bounded flow); a requirement the relaxation's allocation still violates is branched on
(`needs.branch`), each node's bound its own assignment's value, the nodes explored best bound first.
"""

from __future__ import annotations

import dataclasses
import heapq
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from mrta.allocator.assignment import assign, slot_increments
from mrta.allocator.bounded_assignment import assign_bounded
from mrta.allocator.needs import branch, capable_counts, needs_reason
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.pair_bounds import pair_lower_bounds, top_row_bounds  # noqa: F401 - part of the solver's interface
from mrta.allocator.pair_costs import DEFAULT_ENGINE, PairCosts
from mrta.allocator.problem import (
    Needs,
    Problem,
    Solution,
    idle_costs,
    idle_slacks,
)
from mrta.allocator.reassign import assign_from


def warm_up() -> None:
    """Load the search's compiled kernels (mrta.allocator.pair_qp, mrta.allocator.assignment) by solving a small instance.

    numba loads a kernel's machine code at its first call (~0.5 s from its cache; an install's first run
    compiles, ~10 s): an allocator calls this when it is built, so that its first step does not pay it, in
    real time (a whole period's overrun, and a spike in every latency figure) and in the timed loops."""
    from mrta.allocator.random_instances import random_problem

    warm, cache = random_problem(np.random.default_rng(0), 4, 3), PairCache()
    top = solve(warm, engine="native", cache=cache).top.tolist()  # `pair_batch`'s multipliers kept ...
    solve(warm, seed_top=top, engine="native", cache=cache)  # ... and used; the seeded path: `reassign`
    needs = Needs.build(4, 3, n_max=[2, 2, 2], allow_idle=True)  # the bounded flow
    solve(dataclasses.replace(warm, needs=needs), engine="native")
    from mrta.allocator.feasibility import warm_up as feasibility_warm_up

    feasibility_warm_up()


def solve(
    problem: Problem,
    seed_top: Sequence[int] | None = None,
    rel_gap: float = 1e-6,
    engine: str | None = None,
    cache: PairCache | None = None,
) -> Solution:
    """The task-allocation MIQP's certified global optimum.

    Parameters
    ----------
    problem : Problem
        One instance: rows Lg (N, M, 2), r (N, M), specializations s (N, M),
        output-speed limits u_max (N, 2) in m/s, pi_star (M,), T (M,), Params,
        and optionally needs (head counts, requirements, idling: docs/method.md sec. 12).
    seed_top : sequence of int, length N, optional
        The previous step's top task per robot (-1: idle, where allowed): an incumbent
        to start from, kept on ties (it changes the work, not the optimum).
    rel_gap : float
        Stop when the bound is within max(rel_gap * |objective|, ABS_GAP) of
        the incumbent (default 1e-6).
    engine : str, optional
        How the pair QPs are solved, "native" (default) or "piqp" (see
        `mrta.allocator.pair_costs`); the answer is the same either way.
    cache : PairCache, optional
        The pairs' multipliers from the previous step (`mrta.allocator.pair_batch`), updated here: the
        native engine then bounds every pair by them and solves only the pairs the search asks for.
        Speed only: any cache gives the same optimum.

    Returns
    -------
    Solution
        status "optimal" (u (N, 2) m/s, top (N,), -1 idle, delta (N, M), bound: proven within rel_gap),
        "infeasible" (the robots without a feasible top row in `infeasible_robots`; or needs no allocation
        meets, the reason in `reason`, the allocation then the optimum without head counts and requirements),
        or, when a pair QP could be neither solved nor proven infeasible, "suboptimal" (the best allocation
        found, its bound and gap in stats) or "unresolved" (none found: every robot -1, u = 0, the safe command).
    """
    t0 = time.perf_counter()
    search = _Search(problem, engine or DEFAULT_ENGINE, rel_gap, cache)
    search.seed(seed_top)
    search.run()
    if cache is not None:
        search.costs.remember(cache)
    sol = search.solution()
    if search.best_top is None and not search.unresolved and search.active.size and problem.needs is not None:
        sol = _without_needs(problem, seed_top, rel_gap, engine, search.reason())
    sol.stats["time_s"] = time.perf_counter() - t0
    return sol


def _without_needs(
    problem: Problem, seed_top: Sequence[int] | None, rel_gap: float, engine: str | None, reason: str
) -> Solution:
    """Needs no allocation meets: the optimum without head counts and requirements (idling kept), as the
    fallback of an "infeasible" status that says why."""
    needs = problem.needs
    assert needs is not None
    N, M = problem.n_robots, problem.n_tasks
    relaxed = dataclasses.replace(
        needs, n_min=np.zeros(M, dtype=int), n_max=np.full(M, N), requires=np.zeros_like(needs.requires)
    )
    sol = solve(dataclasses.replace(problem, needs=relaxed if relaxed.active else None), seed_top, rel_gap, engine)
    sol.status, sol.reason = "infeasible", reason
    return sol


# The search's absolute gap floor, the pair QPs' own resolution (PIQP's eps_abs 1e-9): below it a bound and an
# incumbent cannot be told apart. The gap is relative above it, however small the objective.
ABS_GAP = 1e-9
# Subgradient steps fitting the requirement rows' multipliers (each one assignment).
LAGRANGE_STEPS = 6


class _Search:
    """The search's state: the pair-cost table, the incumbent, the open nodes (docs/method.md sec. 11.4, 12)."""

    def __init__(self, problem: Problem, engine: str, rel_gap: float, cache: PairCache | None = None):
        N, M = problem.n_robots, problem.n_tasks
        self.problem, self.rel_gap, self.needs = problem, rel_gap, problem.needs
        self.eligible = problem.s > 0
        self.increments = slot_increments(problem.pi_star, problem.T, problem.params.C, N)
        self.constant = problem.params.C * float(np.sum(problem.T * problem.pi_star**2))
        self.costs = PairCosts(problem, engine, cache)
        self.exact = self.costs.exact  # c_i(m) + switch once known (+inf: infeasible); updated in place
        self.idle = idle_costs(problem) if problem.allow_idle else np.full(N, np.inf)
        self.stats: dict[str, Any] = self.costs.stats
        self.stats["rounds"] = 0
        self.active = np.arange(N)  # robots still feasible for some choice
        # each round's assignment starts from the last (the seed first): between rounds few costs change
        self.start: np.ndarray | None = None
        self.best_top: np.ndarray | None = None
        self.best_value, self.bound, self.closed_min = np.inf, -np.inf, np.inf
        self.unresolved = False
        self.branches = self.needs is not None and bool(np.any(self.needs.requires > 0))
        self.bounded = self.needs is not None and (self.needs.counted or self.needs.allow_idle or self.branches)
        if self.branches:  # the requirements' capable head counts, in every node's flow
            assert self.needs is not None
            self.capable, self.n_cap = capable_counts(self.needs, self.eligible)
        self.stats["nodes"] = 1
        self.M = M
        self.lam: np.ndarray | None = None  # multipliers on the requirement rows (sec. 12.2), once fitted

    def exact_value(self, top: np.ndarray) -> float:
        """The objective of an allocation of the active robots whose pairs are all exact (-1: idle)."""
        p = self.problem
        rows = np.flatnonzero(top >= 0)
        cols = top[rows]
        value = float(self.exact[rows, cols].sum())
        if p.allow_idle:
            value += float(self.idle[self.active[top[self.active] < 0]].sum())
        counts = np.bincount(cols[self.eligible[rows, cols]], minlength=self.M)
        return value + p.params.C * float(p.T @ (p.pi_star - counts / p.n_robots) ** 2)

    def meets_needs(self, top: np.ndarray) -> bool:
        needs = self.needs
        return needs is None or (needs.counts_ok(top) and not needs.shortfall(top).any())

    def seed(self, seed_top: Sequence[int] | None) -> None:
        """The previous allocation as the first incumbent, where it is valid, feasible and meets the needs."""
        N, M = self.problem.n_robots, self.M
        low = -1 if self.problem.allow_idle else 0
        if seed_top is None or len(seed_top) != N or not all(low <= int(m) < M for m in seed_top):
            return
        seed = np.asarray(seed_top, dtype=int)
        tasked = np.flatnonzero(seed >= 0)
        self.costs.evaluate(tasked, seed[tasked])
        finite = np.isfinite(self.exact[tasked, seed[tasked]]).all() and np.isfinite(self.idle[seed < 0]).all()
        self.start = seed if np.all(seed >= 0) else None
        if finite and self.meets_needs(seed):
            self.best_top, self.best_value = seed.copy(), self.exact_value(seed)

    def closes(self, value: float) -> bool:
        """Whether a lower bound `value` is within the gap of the incumbent."""
        gap = max(self.rel_gap * abs(self.best_value), ABS_GAP)
        return self.best_top is not None and self.best_value - value <= gap

    def assign(self, mask: np.ndarray | None, lam: np.ndarray | None = None) -> tuple[np.ndarray | None, float]:
        """The relaxation at a node (mask (n, M+1) over the active robots, column M idle; None: no restriction):
        its allocation of the active robots (-1 idle) and value, a lower bound over the node's allocations.
        With multipliers lam (M, K) >= 0 on the requirement rows: the Lagrangian's (sec. 12.2), constant
        included, a lower bound too."""
        est, idle = self.costs.estimate(), self.idle
        a = self.active
        est, idle, eligible = (est, idle, self.eligible) if a.size == len(est) else (est[a], idle[a], self.eligible[a])
        if mask is not None:
            est, idle = np.where(mask[:, : self.M], est, np.inf), np.where(mask[:, self.M], idle, np.inf)
        if lam is not None:
            needs = self.needs
            assert needs is not None
            est = est - needs.capability[a] @ lam.T  # each holder's capability priced at lam
            top, value = self.flow(est, idle, eligible)
            return top, value + self.constant + float(np.sum(lam * needs.requires))
        if not self.bounded:
            sub_top, value = assign_from(est, eligible, self.increments, self.start)
            self.start = sub_top
            return sub_top, value
        return self.flow(est, idle, eligible)

    def flow(self, est: np.ndarray, idle: np.ndarray, eligible: np.ndarray) -> tuple[np.ndarray | None, float]:
        """The assignment for these costs: the bounded flow with head counts or idling, else the plain one."""
        needs = self.needs
        if not self.bounded or needs is None:
            return assign(est, eligible, self.increments)
        if not self.branches:
            return assign_bounded(est, eligible, self.increments, idle, needs.n_min, needs.n_max)
        capable = self.capable if len(est) == len(self.capable) else self.capable[self.active]
        return assign_bounded(est, eligible, self.increments, idle, needs.n_min, needs.n_max, capable, self.n_cap)

    def fit_multipliers(self) -> None:
        """Multipliers on the requirement rows by projected subgradient steps (Polyak, towards the incumbent):
        the largest Lagrangian bound found. Any lam >= 0 gives a valid bound; this only makes it tight."""
        needs = self.needs
        assert needs is not None and self.best_top is not None
        cap, lam = needs.capability[self.active], np.zeros_like(needs.requires)
        best, theta = -np.inf, 1.0
        for _ in range(LAGRANGE_STEPS):
            top, value = self.assign(None, lam)
            if top is None:
                return
            if value > best:
                best, self.lam = value, lam.copy()
            else:
                theta *= 0.5
            have = np.zeros_like(lam)
            on = np.flatnonzero(top >= 0)
            np.add.at(have, top[on], cap[on])
            g = np.where((lam <= 0) & (needs.requires - have < 0), 0.0, needs.requires - have)
            norm = float(np.sum(g * g))
            if norm == 0.0 or self.best_value - value <= 0.0:
                return
            lam = np.maximum(0.0, lam + theta * (self.best_value - value) / norm * g)

    def drop_hopeless(self) -> bool:
        """Robots whose every choice is proven infeasible leave the search (est <= c: the MIQP is infeasible;
        the others carry on, the fallback); True when some did."""
        est = self.costs.estimate()[self.active]
        hopeless = ~np.isfinite(est).any(1)
        if self.problem.allow_idle:
            hopeless &= ~np.isfinite(self.idle[self.active])
        if hopeless.any():
            self.active, self.start = self.active[~hopeless], None  # rows renumbered
        return bool(hopeless.any())

    def run(self) -> None:
        """Nodes depth first until an incumbent exists (the forced branch first), then best bound first, until
        the incumbent is within the gap of every open node's bound."""
        heap: list[tuple[float, int, float, int, np.ndarray | None]] = [(-np.inf, 0, -np.inf, 0, None)]
        order, diving = 1, True
        while heap:
            if self.drop_hopeless():  # the problem changed: start over on the remaining robots
                self.best_top, heap, diving = None, [(-np.inf, order, -np.inf, 0, None)], True
                if self.active.size == 0:
                    break
            if diving and self.best_top is not None:  # re-keyed by bound: best first from here
                diving, heap = False, [(b, o, b, d, mk) for _, o, b, d, mk in heap]
                heapq.heapify(heap)
                if self.branches:
                    self.fit_multipliers()
            key, _, lb, depth, mask = heapq.heappop(heap)
            if self.closes(lb):
                self.bound = min(lb, self.closed_min)
                return
            if self.lam is not None:  # the node's Lagrangian bound: prune on it, or a stronger key for its children
                lag_top, lag = self.assign(mask, self.lam)
                if lag_top is None:
                    continue
                if self.closes(lag):
                    self.closed_min = min(self.closed_min, lag)
                    continue
                lb = max(lb, lag)
            self.stats["rounds"] += 1
            sub_top, value = self.assign(mask)
            if sub_top is None:
                continue  # no allocation of this node meets the head counts
            value = max(value + self.constant, lb)
            children = self.children(sub_top, mask)
            if children is not None:
                for k, child in enumerate(children):
                    heapq.heappush(heap, (-depth - 1.0 if diving else value, order + k, value, depth + 1, child))
                order += len(children)
            elif not self.refine(sub_top, value):
                heapq.heappush(heap, (key if diving else value, order, value, depth, mask))
                order += 1
            if self.unresolved:
                self.bound = min([value, self.closed_min] + [b for _, _, b, _, _ in heap])
                return
        self.bound = min(self.best_value, self.closed_min)

    def children(self, sub_top: np.ndarray, mask: np.ndarray | None) -> list[np.ndarray] | None:
        """A violated requirement's branches (None: every requirement met)."""
        if not self.branches:
            return None
        needs = self.needs
        assert needs is not None
        n = self.active.size
        full = np.ones((n, self.M + 1), dtype=bool) if mask is None else mask
        kids = branch(needs, needs.capability[self.active], sub_top, full)
        self.stats["nodes"] += 0 if kids is None else len(kids)
        return kids

    def refine(self, sub_top: np.ndarray, value: float) -> bool:
        """Solve the pairs the node's allocation uses; a new incumbent if it is better. True: the node is done."""
        if self.active.size == self.problem.n_robots:
            top = sub_top  # a fresh array from the assignment, never changed after
        else:
            top = np.full(self.problem.n_robots, -1)
            top[self.active] = sub_top
        rows = np.flatnonzero(top >= 0)
        cols = top[rows]
        self.costs.evaluate(rows, cols)
        if np.isfinite(self.exact[rows, cols]).all():
            # the incumbent again (the seed, most steps): its value is known
            same = self.best_top is not None and np.array_equal(top, self.best_top)
            exact = self.best_value if same else self.exact_value(top)
            # Strictly better beyond rounding, so an optimal seed survives ties.
            if self.best_top is None or exact < self.best_value - 1e-12 * max(1.0, abs(self.best_value)):
                self.best_top, self.best_value = top, exact
        if self.closes(value):
            self.closed_min = min(self.closed_min, value)
            return True
        # the relaxation rests on a pair no engine could solve: its bound stays valid, but the
        # gap cannot close. Never seen on well-posed instances; reported, not hidden.
        self.unresolved = bool(self.costs.unresolved[rows, cols].any())
        return False

    def reason(self) -> str:
        """Why no allocation meets the needs (the robots still in the search)."""
        needs = self.needs
        if needs is None:
            return ""
        sub = dataclasses.replace(needs, capability=needs.capability[self.active])
        why = needs_reason(sub, np.arange(self.active.size), needs.names, needs.features)
        return why or f"head counts and requirements cannot be met together by the {self.active.size} robots"

    def solution(self) -> Solution:
        """The answer: the incumbent's commands, or the safe command when there is none."""
        N, M = self.problem.n_robots, self.M
        infeasible = [] if self.active.size == N else sorted(set(range(N)) - set(self.active.tolist()))
        if self.best_top is None:
            status = "unresolved" if self.unresolved else "infeasible"
            empty = Solution(status, float("nan"), np.full(N, -1), np.zeros((N, 2)), np.zeros((N, M)), self.bound)
            empty.stats, empty.infeasible_robots = self.stats, infeasible
            return empty
        best = self.best_top
        rows = np.flatnonzero(best >= 0)
        u, delta = np.zeros((N, 2)), np.zeros((N, M))
        u[rows], delta[rows] = self.costs.u[rows, best[rows]], self.costs.delta[rows, best[rows]]
        idle = self.active[best[self.active] < 0] if self.problem.allow_idle else self.active[:0]
        if idle.size:  # an idle robot stops or parks: its least slacks at that w
            delta[idle] = idle_slacks(self.problem)[idle]
            if self.problem.idle_w is not None:
                u[idle] = self.problem.idle_w[idle]
        status = "infeasible" if infeasible else ("suboptimal" if self.unresolved else "optimal")
        self.stats["gap"] = float(self.best_value - self.bound)
        return Solution(status, self.best_value, best, u, delta, self.bound, self.stats, infeasible)
