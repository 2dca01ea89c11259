"""The exact MIQP solver against brute-force enumeration, its constraints, and its edge cases."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.allocator.assignment import assign, assign_lsap, slot_increments
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.miqp import pair_lower_bounds, solve
from mrta.allocator.problem import Params, Problem, distribution_cost, eligible_counts, switch_cost_of
from mrta.allocator.random_instances import adversarial_problem as random_instance
from mrta.allocator.random_instances import random_problem, with_switching
from mrta.allocator.robot_qp import solve_robot_qp

REL = 1e-6  # the exactness and feasibility tolerance


def objective_of(problem, top, u, delta):
    p = problem.params
    return float(
        np.sum(u**2)
        + p.l * np.sum(problem.s * delta**2)
        + distribution_cost(eligible_counts(top, problem), problem)
        + switch_cost_of(top, problem)
    )


def assert_feasible(problem, sol, tol=REL):
    """Every constraint of docs/method.md sec. 4, checked on the returned (alpha, u, delta)."""
    p = problem.params
    N, M = problem.n_robots, problem.n_tasks
    alpha = sol.alpha(M)
    assert np.all(alpha.sum(axis=1) == 1)
    u, d = sol.u, sol.delta
    scale = 1.0 + np.abs(problem.r)
    assert np.all(np.einsum("imk,ik->im", problem.Lg, u) + d >= problem.r - tol * scale)
    assert np.all(np.abs(u) <= problem.u_max * (1 + tol))
    assert np.all(d >= -tol) and np.all(d <= p.delta_max * (1 + tol))
    for i in range(N):
        for m in range(M):
            for n in range(M):
                if n != m:
                    assert d[i, m] - d[i, n] / p.kappa <= p.delta_max * (1 - alpha[i, m]) + tol * (1 + p.delta_max)
    assert sol.objective == pytest.approx(objective_of(problem, sol.top, u, d), rel=1e-9, abs=1e-12)


def enumerable_sizes(rng, count):
    sizes = []
    while len(sizes) < count:
        N, M = int(rng.integers(1, 7)), int(rng.integers(1, 5))
        if M**N <= 1024 or (M**N <= 3000 and rng.uniform() < 0.05):
            sizes.append((N, M))
    return sizes


@pytest.mark.timeout(900)  # hundreds of enumerations: ~50 s at load 20, past the 180 s default when loaded more
@pytest.mark.parametrize("kind", ["paper", "adversarial", "paper+switch", "adversarial+switch"])
def test_objective_equals_enumeration_on_hundreds_of_instances(kind):
    rng = np.random.default_rng(
        {"paper": 20210530, "adversarial": 7, "paper+switch": 11, "adversarial+switch": 12}[kind]
    )
    mismatches, infeasible_agree = [], 0
    for k, (N, M) in enumerate(enumerable_sizes(rng, 150 if "switch" not in kind else 80)):
        problem = random_problem(rng, N, M) if kind.startswith("paper") else random_instance(rng, N, M)
        if "switch" in kind:
            problem = with_switching(rng, problem)
        ours, truth = solve(problem), solve_by_enumeration(problem)
        if truth.status == "infeasible":
            assert ours.status == "infeasible", f"instance {k}: enumeration infeasible, ours {ours.status}"
            infeasible_agree += 1
            continue
        assert ours.status == "optimal", f"instance {k} ({N}x{M}): ours {ours.status}, enumeration optimal"
        if abs(ours.objective - truth.objective) > REL * max(1.0, abs(truth.objective)):
            mismatches.append((k, N, M, ours.objective, truth.objective))
        assert_feasible(problem, ours)
        assert ours.bound <= ours.objective + 1e-12
    assert not mismatches, mismatches


def test_lower_bounds_never_exceed_the_exact_pair_costs():
    rng = np.random.default_rng(3)
    for _ in range(30):
        problem = random_instance(rng, int(rng.integers(1, 6)), int(rng.integers(1, 5)))
        bounds = pair_lower_bounds(problem)
        for i in range(problem.n_robots):
            for m in range(problem.n_tasks):
                res = solve_robot_qp(problem.Lg[i], problem.r[i], problem.s[i], problem.u_max[i], m, problem.params)
                if res.feasible:
                    assert bounds[i, m] <= res.cost + 1e-9 * (1 + res.cost)


def test_search_prunes_most_pairs_on_paper_like_instances():
    """The speed rests on the bounds: the search solves few more QPs than one per robot (median <= 1.5 N)."""
    rng = np.random.default_rng(11)
    solves = [solve(random_problem(rng, 10, 5)).stats["qp_solves"] for _ in range(20)]
    assert np.median(solves) <= 15, solves
    assert max(solves) < 50  # never close to the 50 pairs of full enumeration


def test_seed_does_not_change_the_optimum_and_is_kept_on_ties():
    rng = np.random.default_rng(5)
    for _ in range(20):
        problem = random_problem(rng, 5, 3)
        cold = solve(problem)
        seeded = solve(problem, seed_top=rng.integers(0, 3, size=5))
        assert seeded.objective == pytest.approx(cold.objective, rel=REL)
        again = solve(problem, seed_top=cold.top)
        assert np.array_equal(again.top, cold.top)
    # two identical robots and two identical tasks: both allocations tie, the seed wins
    Lg = np.ones((2, 2, 2))
    problem = Problem.build(Lg, np.full((2, 2), 0.1), np.ones((2, 2)), np.full((2, 2), 0.2), [0.5, 0.5])
    for seed in ([0, 1], [1, 0]):
        assert solve(problem, seed_top=seed).top.tolist() == seed


def test_deterministic():
    problem = random_problem(np.random.default_rng(9), 20, 5)
    a, b = solve(problem), solve(problem)
    assert np.array_equal(a.top, b.top) and np.array_equal(a.u, b.u) and a.objective == b.objective


def test_single_robot_single_task():
    problem = Problem.build([[[1.0, 0.0]]], [[0.1]], [[1.0]], [[0.2, 0.2]], [1.0])
    sol = solve(problem)
    assert sol.status == "optimal" and sol.top.tolist() == [0]
    # with one task there is no priority row: min u^2 + l delta^2 s.t. u + delta >= r
    l, r = 1e-3, 0.1
    assert sol.u[0] == pytest.approx([r * l / (1 + l), 0.0], abs=1e-7)  # PIQP solves to ~1e-8
    assert sol.delta[0, 0] == pytest.approx(r / (1 + l), rel=1e-4)  # cost is flat in delta (weight l)
    assert sol.objective == pytest.approx(l * r**2 / (1 + l), abs=1e-8)  # gap is relative to max(1, obj)


def test_task_no_robot_may_do_gets_no_eligible_robot():
    rng = np.random.default_rng(1)
    problem = random_problem(rng, 4, 3)
    s = problem.s.copy()
    s[:, 2] = 0.0
    problem = Problem.build(problem.Lg, problem.r, s, problem.u_max, [0.2, 0.2, 0.6])
    sol = solve(problem)
    truth = solve_by_enumeration(problem)
    assert sol.objective == pytest.approx(truth.objective, rel=REL)
    assert eligible_counts(sol.top, problem)[2] == 0


def test_robot_with_zero_specialization_for_every_task_counts_for_none():
    rng = np.random.default_rng(2)
    problem = random_problem(rng, 3, 3)
    s = problem.s.copy()
    s[1] = 0.0
    problem = Problem.build(problem.Lg, problem.r, s, problem.u_max, problem.pi_star)
    sol = solve(problem)
    assert sol.objective == pytest.approx(solve_by_enumeration(problem).objective, rel=REL)
    assert_feasible(problem, sol)


def test_rows_needing_slack_up_to_delta_max_are_feasible():
    # Lg . u <= 0.2 on the box: r = 0.2 + delta_max - 1e-4 needs delta almost exactly delta_max
    dmax = 5.0
    params = Params(kappa=10.0, delta_max=dmax)
    problem = Problem.build(
        [[[1.0, 0.0], [1.0, 0.0]]], [[0.1, 0.2 + dmax - 1e-4]], [[1.0, 1.0]], [[0.2, 0.2]], [1.0, 0.0], params=params
    )
    sol = solve(problem)
    truth = solve_by_enumeration(problem)
    assert sol.status == truth.status == "optimal"
    assert sol.top.tolist() == [0]  # the hard task can only be a low-priority one
    assert sol.delta[0, 1] == pytest.approx(dmax, abs=2e-4)
    assert_feasible(problem, sol)


def test_rows_unmeetable_even_at_delta_max_are_infeasible_with_fallback():
    params = Params(kappa=10.0, delta_max=1.0)
    Lg = [[[1.0, 0.0], [1.0, 0.0]], [[0.0, 1.0], [1.0, 0.0]]]
    r = [[0.1, 0.1], [0.2 + 1.0 + 0.5, 0.1]]  # robot 1's first row needs delta > delta_max
    problem = Problem.build(Lg, r, np.ones((2, 2)), np.full((2, 2), 0.2), [0.5, 0.5], params=params)
    sol = solve(problem)
    assert solve_by_enumeration(problem).status == "infeasible"
    assert sol.status == "infeasible" and sol.infeasible_robots == [1]
    assert sol.top[1] == -1 and np.all(sol.u[1] == 0.0)  # the fallback: stop that robot
    assert sol.top[0] in (0, 1) and np.all(np.isfinite(sol.u))


@pytest.mark.parametrize(
    "C,l,kappa,delta_max",
    [(1e-9, 1e-9, 1.0001, 1e-6), (1e9, 1e6, 1e9, 1e9), (0.0, 0.0, 2.0, 1.0), (1e3, 1e-3, 1e6, 10.0)],
)
def test_extreme_parameter_values(C, l, kappa, delta_max):
    rng = np.random.default_rng(4)
    base = random_problem(rng, 3, 3)
    problem = Problem.build(
        base.Lg, base.r, base.s, base.u_max, base.pi_star, params=Params(C=C, l=l, kappa=kappa, delta_max=delta_max)
    )
    sol, truth = solve(problem), solve_by_enumeration(problem)
    if kappa == 1e9:
        # u = 0 meets every row (r - delta_max / kappa < 0): feasible, though enumeration's whole-team PIQP
        # calls it infeasible. Without a proof either way the search must say it is unresolved, never
        # "infeasible" or "optimal" (issue 21).
        assert np.all(base.r - delta_max / kappa < 0) and truth.status == "infeasible"
        assert sol.status in ("unresolved", "suboptimal") and sol.stats["unresolved"] > 0
        return
    assert sol.status == truth.status
    if truth.status == "optimal":
        assert sol.objective == pytest.approx(truth.objective, rel=1e-5, abs=1e-9)
        assert np.all(np.isfinite(sol.u))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    N=st.integers(1, 4),
    M=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
    zero_task=st.booleans(),
    zero_robot=st.booleans(),
    switch_cost=st.sampled_from([0.0, 1e-3, 0.1, 10.0]),
)
def test_property_matches_enumeration_and_is_feasible(N, M, seed, zero_task, zero_robot, switch_cost):
    rng = np.random.default_rng(seed)
    problem = with_switching(rng, random_instance(rng, N, M), switch_cost)
    s = problem.s.copy()
    if zero_task:
        s[:, 0] = 0.0
    if zero_robot:
        s[0] = 0.0
    problem = Problem.build(
        problem.Lg, problem.r, s, problem.u_max, problem.pi_star, problem.T, problem.params, prev_top=problem.prev_top
    )
    ours, truth = solve(problem), solve_by_enumeration(problem)
    assert ours.status == truth.status or (truth.status == "infeasible" and ours.status == "infeasible")
    if truth.status == "optimal":
        # the gap is relative to max(1, |objective|), as the solver certifies it
        assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
        assert_feasible(problem, ours)
    assert np.all(np.isfinite(ours.u)) and np.all(np.isfinite(ours.delta))


def test_assignment_flow_equals_the_slot_matrix_assignment_and_its_value_is_its_allocations():
    """The min-cost flow against scipy's assignment on the slot matrix, ties and infeasible pairs included."""
    rng = np.random.default_rng(8)
    solved = 0
    for k in range(400):
        N, M = int(rng.integers(1, 12)), int(rng.integers(1, 6))
        costs = rng.uniform(0.0, 2.0, size=(N, M))
        if k % 2:
            costs = np.round(costs, 1)  # many exact ties
        costs[rng.uniform(size=(N, M)) < 0.2] = np.inf
        eligible = rng.uniform(size=(N, M)) < 0.8
        pi, T, C = rng.dirichlet(np.ones(M)), rng.uniform(0.0, 2.0, size=M), float(rng.choice([1.0, 1e3]))
        increments = slot_increments(pi, T, C, N)
        top, value = assign(costs, eligible, increments)
        ref_top, ref_value = assign_lsap(costs, eligible, increments)
        assert (top is None) == (ref_top is None)
        if top is None:
            assert value == ref_value == np.inf
            continue
        solved += 1
        assert value == pytest.approx(ref_value, rel=1e-12, abs=1e-12)
        counts = np.bincount(top[eligible[np.arange(N), top]], minlength=M)
        own = costs[np.arange(N), top].sum() + sum(increments[m, : counts[m]].sum() for m in range(M))
        assert np.isfinite(own) and own == pytest.approx(value, rel=1e-12, abs=1e-12)
        # a robot outside the slots is on its cheapest task it does not count for
        free = ~eligible[np.arange(N), top]
        assert np.all(costs[free, top[free]] == np.min(np.where(eligible[free], np.inf, costs[free]), axis=1))
    assert solved > 200


def test_assignment_flow_on_larger_teams_where_robots_move_along_long_paths_equals_the_slot_matrix():
    """The flow keeps its cheapest moves up to date as robots move: long paths (many robots alike, strong
    distribution terms) and ties, against scipy's assignment on the slot matrix."""
    rng = np.random.default_rng(9)
    for k in range(30):
        N, M = int(rng.integers(40, 160)), int(rng.integers(2, 9))
        alike = rng.uniform(0.0, 1.0, size=M)  # robots nearly alike: each new one pushes others along
        costs = alike + rng.uniform(0.0, 0.05, size=(N, M))
        if k % 2:
            costs = np.round(costs, 2)
        costs[rng.uniform(size=(N, M)) < 0.1] = np.inf
        costs[np.arange(N), rng.integers(M, size=N)] = rng.uniform(0.0, 1.0, size=N)  # one finite option at least
        eligible = rng.uniform(size=(N, M)) < 0.85
        pi, T = rng.dirichlet(np.ones(M)), rng.uniform(0.5, 2.0, size=M)
        increments = slot_increments(pi, T, float(rng.choice([1.0, 30.0, 1e3])), N)
        top, value = assign(costs, eligible, increments)
        ref_top, ref_value = assign_lsap(costs, eligible, increments)
        assert top is not None and ref_top is not None
        assert value == pytest.approx(ref_value, rel=1e-11, abs=1e-11)
        counts = np.bincount(top[eligible[np.arange(N), top]], minlength=M)
        own = costs[np.arange(N), top].sum() + sum(increments[m, : counts[m]].sum() for m in range(M))
        assert own == pytest.approx(value, rel=1e-12, abs=1e-12)


def test_assignment_falls_back_to_the_slot_matrix_when_the_flow_meets_a_cycle(monkeypatch):
    import mrta.allocator.assignment as assignment

    rng = np.random.default_rng(9)
    costs, eligible = rng.uniform(0.0, 2.0, size=(6, 3)), rng.uniform(size=(6, 3)) < 0.7
    increments = slot_increments(rng.dirichlet(np.ones(3)), np.ones(3), 1e3, 6)
    monkeypatch.setattr(assignment, "_flow", lambda *args: (assignment._CYCLE, np.inf))
    top, value = assign(costs, eligible, increments)
    ref_top, ref_value = assign_lsap(costs, eligible, increments)
    assert np.array_equal(top, ref_top) and value == ref_value


def test_slot_increments_sum_to_the_distribution_term():
    """The first k increments of a task add up to C T_m ((pi*_m - k/N)^2 - pi*_m^2), for every k, over wide scales."""
    rng = np.random.default_rng(21)
    for _ in range(50):
        N, M = int(rng.integers(1, 60)), int(rng.integers(1, 8))
        pi, T, C = rng.dirichlet(np.ones(M)), rng.uniform(0, 3, M), float(10 ** rng.uniform(0, 6))
        level = C * T[:, None] * ((pi[:, None] - np.arange(N + 1)[None, :] / N) ** 2 - pi[:, None] ** 2)
        np.testing.assert_allclose(
            np.cumsum(slot_increments(pi, T, C, N), axis=1), level[:, 1:], rtol=1e-9, atol=1e-9 * C
        )
