"""The two QP engines of the exact search (native active-set vs PIQP): the same answers, pair by pair
and instance by instance, including infeasible rows and zero specializations."""

import numpy as np
import pytest

from mrta.allocator.miqp import solve
from mrta.allocator.pair_costs import ENGINES, PairCosts
from mrta.allocator.pair_qp import solve_pairs
from mrta.allocator.problem import Params, Problem
from mrta.allocator.random_instances import adversarial_problem as random_instance
from mrta.allocator.random_instances import random_problem, with_switching
from mrta.allocator.robot_qp import solve_robot_qp

SAME = 1e-8  # relative to max(1, |objective|), as the search's gap is measured


def all_pairs(problem, max_iter=10):
    N, M = problem.n_robots, problem.n_tasks
    rows, cols = np.repeat(np.arange(N), M), np.tile(np.arange(M), N)
    batch = solve_pairs(
        problem.Lg[rows], problem.r[rows], problem.s[rows], problem.u_max[rows], cols, problem.params, max_iter=max_iter
    )
    return rows, cols, batch


def edge_cases(rng, problem):
    """Zero-specialization rows and robots, and a robot with a row unmeetable even at delta_max."""
    s = problem.s.copy()
    r = problem.r.copy()
    kind = rng.integers(4)
    if kind == 0:
        s[:, 0] = 0.0
    elif kind == 1:
        s[0] = 0.0
    elif kind == 2:
        r[-1, -1] = 1e3 * (1.0 + problem.params.delta_max)  # infeasible for every top task
    return Problem.build(
        problem.Lg, r, s, problem.u_max, problem.pi_star, problem.T, problem.params, prev_top=problem.prev_top
    )


@pytest.mark.parametrize("kind", ["paper", "adversarial"])
def test_certified_pair_costs_equal_piqp_and_their_points_are_feasible(kind):
    rng = np.random.default_rng(31 if kind == "paper" else 32)
    certified = total = 0
    for _ in range(40):
        N, M = int(rng.integers(1, 8)), int(rng.integers(1, 6))
        problem = random_problem(rng, N, M) if kind == "paper" else random_instance(rng, N, M)
        p = problem.params
        rows, cols, batch = all_pairs(problem)
        for k, (i, m) in enumerate(zip(rows, cols)):
            ref = solve_robot_qp(problem.Lg[i], problem.r[i], problem.s[i], problem.u_max[i], m, p)
            total += 1
            if not batch.certified[k]:
                continue
            certified += 1
            assert ref.feasible, (i, m)
            assert abs(batch.cost[k] - ref.cost) <= SAME * max(1.0, ref.cost), (batch.cost[k], ref.cost)
            u, d = batch.u[k], batch.delta[k]
            # every row of the pair's QP, and the cost is that of the point returned
            assert np.all(problem.Lg[i] @ u + d >= problem.r[i] - 1e-12 * (1 + np.abs(problem.r[i])))
            assert np.all(np.abs(u) <= problem.u_max[i]) and np.all((d >= 0) & (d <= p.delta_max))
            assert np.all(np.delete(d, m) >= p.kappa * d[m] * (1 - 1e-12))
            assert batch.cost[k] == pytest.approx(u @ u + p.l * problem.s[i] @ (d * d), rel=1e-12, abs=1e-15)
    assert certified >= (0.97 if kind == "paper" else 0.6) * total, (certified, total)


def test_dual_lower_bounds_are_valid_even_after_one_step():
    rng = np.random.default_rng(33)
    for _ in range(40):
        problem = random_instance(rng, int(rng.integers(1, 6)), int(rng.integers(1, 5)))
        rows, cols, batch = all_pairs(problem, max_iter=1)
        for k, (i, m) in enumerate(zip(rows, cols)):
            ref = solve_robot_qp(problem.Lg[i], problem.r[i], problem.s[i], problem.u_max[i], m, problem.params)
            if ref.feasible:
                assert batch.lower[k] <= ref.cost + 1e-9 * (1.0 + ref.cost)


def test_jointly_infeasible_pair_is_never_certified_and_piqp_settles_it():
    # each row alone is meetable, but u_0 >= 0.15 and u_0 <= -0.15 together are not (delta_max 0.01)
    params = Params(kappa=10.0, delta_max=0.01)
    problem = Problem.build(
        [[[1.0, 0.0], [-1.0, 0.0]]], [[0.15, 0.15]], [[1.0, 1.0]], [[0.2, 0.2]], [0.5, 0.5], params=params
    )
    _, _, batch = all_pairs(problem)
    assert not batch.certified.any()
    costs = PairCosts(problem, "native")
    costs.evaluate(np.array([0, 0]), np.array([0, 1]))
    assert np.all(np.isinf(costs.exact))
    assert solve(problem).status == solve(problem, engine="piqp").status == "infeasible"


@pytest.mark.parametrize("kind", ["paper", "adversarial", "switch"])
def test_engines_agree_on_the_optimum(kind):
    rng = np.random.default_rng({"paper": 41, "adversarial": 42, "switch": 43}[kind])
    for k in range(60):
        N, M = int(rng.integers(1, 9)), int(rng.integers(1, 6))
        problem = random_instance(rng, N, M) if kind == "adversarial" else random_problem(rng, N, M)
        if kind == "switch":
            problem = with_switching(rng, problem)
        problem = edge_cases(rng, problem)
        native, piqp = solve(problem, engine="native"), solve(problem, engine="piqp")
        assert native.status == piqp.status, k
        assert native.infeasible_robots == piqp.infeasible_robots
        if np.isfinite(piqp.objective):
            assert abs(native.objective - piqp.objective) <= SAME * max(1.0, abs(piqp.objective)), (
                k,
                native.objective,
                piqp.objective,
            )


def test_engines_agree_at_the_benchmark_sizes():
    rng = np.random.default_rng(44)
    for N, M in [(10, 5), (20, 5), (50, 5), (100, 10)]:
        problem = random_problem(rng, N, M)
        native, piqp = solve(problem, engine="native"), solve(problem, engine="piqp")
        assert native.status == piqp.status == "optimal"
        assert abs(native.objective - piqp.objective) <= SAME * max(1.0, abs(piqp.objective))


def test_each_engine_is_the_one_used():
    problem = random_problem(np.random.default_rng(45), 6, 3)
    native, piqp = solve(problem, engine="native"), solve(problem, engine="piqp")
    assert native.stats["engine"] == "native" and native.stats["native_certified"] > 0
    assert piqp.stats["engine"] == "piqp" and piqp.stats["native_pairs"] == 0 and piqp.stats["qp_solves"] > 0
    assert set(ENGINES) == {"native", "piqp"}
    with pytest.raises(ValueError, match="engine"):
        solve(problem, engine="gurobi")


def test_pairs_by_robot_rows_equal_pairs_by_gathered_rows_and_bad_indices_are_refused():
    problem = random_problem(np.random.default_rng(46), 7, 4)
    rows, cols, gathered = all_pairs(problem)
    by_rows = solve_pairs(problem.Lg, problem.r, problem.s, problem.u_max, cols, problem.params, rows=rows)
    assert np.array_equal(by_rows.certified, gathered.certified) and by_rows.iterations == gathered.iterations
    for a, b in (
        (by_rows.cost, gathered.cost),
        (by_rows.lower, gathered.lower),
        (by_rows.u, gathered.u),
        (by_rows.delta, gathered.delta),
    ):
        assert np.array_equal(a, b)
    for bad_rows, bad_cols in (
        (np.array([7]), np.array([0])),
        (np.array([0]), np.array([4])),
        (np.array([-1]), np.array([0])),
    ):
        with pytest.raises(ValueError, match="pairs"):
            solve_pairs(problem.Lg, problem.r, problem.s, problem.u_max, bad_cols, problem.params, rows=bad_rows)


def test_a_task_row_equal_to_another_joins_it_and_the_pair_is_still_certified():
    # two tasks with one value give equal rows: as two kink equalities they would be singular
    rng = np.random.default_rng(47)
    certified = total = 0
    for _ in range(40):
        N, M = int(rng.integers(1, 8)), int(rng.integers(2, 6))
        base = random_problem(rng, N, M)
        j = int(rng.integers(M))
        twice = lambda a, j=j: np.concatenate([a, a[:, j : j + 1]], axis=1)
        problem = Problem.build(
            twice(base.Lg), twice(base.r), twice(base.s), base.u_max, np.ones(M + 1) / (M + 1), params=base.params
        )
        rows, cols, batch = all_pairs(problem, max_iter=20)
        for k, (i, m) in enumerate(zip(rows, cols)):
            total += 1
            if batch.certified[k]:
                certified += 1
                ref = solve_robot_qp(problem.Lg[i], problem.r[i], problem.s[i], problem.u_max[i], m, problem.params)
                assert abs(batch.cost[k] - ref.cost) <= SAME * max(1.0, ref.cost), (batch.cost[k], ref.cost)
    assert certified >= 0.95 * total, (certified, total)


def test_equal_rows_are_joined_for_the_robots_that_have_them_whatever_the_pairs_order():
    # the engine checks a robot's rows for equal ones once per robot: robots with and without, interleaved
    rng = np.random.default_rng(48)
    for _ in range(10):
        N, M = int(rng.integers(2, 9)), int(rng.integers(3, 6))
        base = random_problem(rng, N, M)
        Lg, r = base.Lg.copy(), base.r.copy()
        twins = rng.uniform(size=N) < 0.5
        Lg[twins, M - 1], r[twins, M - 1] = Lg[twins, 0], r[twins, 0]
        problem = Problem.build(Lg, r, base.s, base.u_max, np.ones(M) / M, params=base.params)
        rows, cols = np.repeat(np.arange(N), M), np.tile(np.arange(M), N)
        order = rng.permutation(rows.size)
        p = problem
        sorted_batch = solve_pairs(p.Lg, p.r, p.s, p.u_max, cols, p.params, max_iter=20, rows=rows)
        mixed = solve_pairs(p.Lg, p.r, p.s, p.u_max, cols[order], p.params, max_iter=20, rows=rows[order])
        assert np.array_equal(sorted_batch.certified[order], mixed.certified)
        assert np.array_equal(sorted_batch.cost[order], mixed.cost)
        for k in np.flatnonzero(mixed.certified):
            i, m = int(rows[order][k]), int(cols[order][k])
            ref = solve_robot_qp(p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, p.params)
            assert abs(mixed.cost[k] - ref.cost) <= SAME * max(1.0, ref.cost), (mixed.cost[k], ref.cost)


def test_a_kink_row_that_should_leave_when_t_reaches_zero_leaves_and_the_pair_is_certified():
    # an exp1 baseline pair: the optimum has t ~ 2e-7 with row 2 set by the priority row; flipping
    # the top row to slack at t = 0 before releasing the kink row cycled between three patterns
    Lg = np.array(
        [
            [-3.300000000000352, 1.9999997346410208],
            [-4.500000000000352, 0.9999997346410207],
            [-3.300000000000352, -2.653589793455424e-07],
            [-4.500000000000352, -1.0000002653589792],
        ]
    )
    r = np.array([0.2977999787713295, 0.42499998938570555, 0.21780000000004787, 0.4250000106144239])
    s, u_max, params = np.ones(4), np.array([0.2, 0.2]), Params()
    batch = solve_pairs(Lg[None], r[None], s[None], u_max[None], np.array([0]), params, max_iter=20)
    ref = solve_robot_qp(Lg, r, s, u_max, 0, params)
    assert batch.certified[0] and abs(batch.cost[0] - ref.cost) <= SAME * max(1.0, ref.cost)


def _assert_feasible_with_its_cost(problem, i, m, u, d, cost):
    p = problem.params
    assert np.all(problem.Lg[i] @ u + d >= problem.r[i] - 1e-12 * (1 + np.abs(problem.r[i])))
    assert np.all(np.abs(u) <= problem.u_max[i]) and np.all((d >= 0) & (d <= p.delta_max))
    assert np.all(np.delete(d, m) >= p.kappa * d[m] * (1 - 1e-12))
    assert cost == pytest.approx(u @ u + p.l * problem.s[i] @ (d * d), rel=1e-12, abs=1e-15)


def test_a_pair_whose_top_slack_rests_on_its_cap_is_certified_and_equals_piqp():
    """exp1's baseline once its specializations decay: the top row asks for more than its slack cap
    delta_max / kappa, the priority rows then hold every other slack at delta_max, and the optimum is the
    least-norm u on the top row. The active-set steps never reach that pattern (they know no cap on t); the
    capped candidate is certified by the duality gap, equals PIQP, and is exact where PIQP is ~1e-6 off in u."""
    Lg = np.array(
        [
            [-0.1969004911053388, 2.5769333700041086],
            [-1.396900491105339, 1.5769333700041084],
            [-0.1969004911053388, 0.5769333700041084],
            [-1.396900491105339, -0.4230666299958916],
        ]
    )
    r = np.array([0.13358711, 0.088761, 0.00743244, 0.04260633])
    s, u_max, params = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.2, 0.2]), Params(kappa=1e4, delta_max=10.0)
    problem = Problem.build(Lg[None], r[None], s[None], u_max[None], np.ones(4) / 4, params=params)
    batch = solve_pairs(Lg[None], r[None], s[None], u_max[None], np.array([0]), params, max_iter=20)
    ref = solve_robot_qp(Lg, r, s, u_max, 0, params)
    assert batch.certified[0] and abs(batch.cost[0] - ref.cost) <= SAME * max(1.0, ref.cost)
    tau = params.delta_max / params.kappa
    assert batch.delta[0, 0] == tau and np.all(batch.delta[0, 1:] == params.delta_max)
    _assert_feasible_with_its_cost(problem, 0, 0, batch.u[0], batch.delta[0], batch.cost[0])
    # random ones: the cap binds where the other specializations are small; every feasible pair with its
    # input inside the box comes out certified (before the capped candidate: none whose cap binds)
    rng = np.random.default_rng(48)
    capped = certified = total = inside = 0
    for _ in range(300):
        M = int(rng.integers(2, 6))
        params = Params(kappa=float(rng.choice([1e2, 1e4])), delta_max=float(rng.choice([1.0, 10.0])))
        tau = params.delta_max / params.kappa
        Lg = rng.normal(size=(1, M, 2))
        r = rng.normal(0.0, 0.05, (1, M))
        m = int(rng.integers(M))
        r[0, m] = tau * (1.0 + rng.uniform(0.0, 20.0))
        s = np.where(rng.random((1, M)) < 0.6, 0.0, rng.uniform(0.0, 1.0, (1, M)) * rng.choice([1e-6, 1.0]))
        u_max = np.array([[0.2, 0.2]])
        problem = Problem.build(Lg, r, s, u_max, np.ones(M) / M, params=params)
        batch = solve_pairs(Lg, r, s, u_max, np.array([m]), params, max_iter=20)
        ref = solve_robot_qp(Lg[0], r[0], s[0], u_max[0], m, params)
        total += 1
        box_free = ref.feasible and np.all(np.abs(ref.u) < u_max[0] - 1e-6)
        inside += box_free
        assert batch.certified[0] or not box_free
        if not batch.certified[0]:
            continue
        certified += 1
        assert ref.feasible and abs(batch.cost[0] - ref.cost) <= SAME * max(1.0, ref.cost), (batch.cost[0], ref.cost)
        _assert_feasible_with_its_cost(problem, 0, m, batch.u[0], batch.delta[0], batch.cost[0])
        capped += bool(batch.delta[0, m] == tau)
    assert capped >= 0.4 * total and inside >= 0.6 * total, (capped, certified, inside, total)
