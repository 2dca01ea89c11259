"""The switch cost (issue 11): its term in the objective, its effect on the allocation, and its plumbing
(Problem, controller, instance JSON, scenario)."""

import copy

import numpy as np
import pytest

from mrta.allocator import InstanceError, solve_instance, team_solve
from mrta.allocator import controller as controller_mod
from mrta.allocator.enumerate import fixed_alpha_qp, solve_by_enumeration
from mrta.allocator.instance_json import parse_instance
from mrta.allocator.miqp import solve
from mrta.allocator.problem import Params, Problem, switch_cost_of, switch_costs
from mrta.allocator.random_instances import random_problem
from mrta.config.scenario import ScenarioError, parse_scenario


def rebuild(problem, switch_cost, prev_top):
    p = problem.params
    params = Params(C=p.C, l=p.l, kappa=p.kappa, delta_max=p.delta_max, switch_cost=switch_cost)
    return Problem.build(
        problem.Lg, problem.r, problem.s, problem.u_max, problem.pi_star, problem.T, params, prev_top=prev_top
    )


def test_switch_costs_charge_only_robots_that_had_a_task_and_leave_it():
    problem = rebuild(random_problem(np.random.default_rng(0), 3, 3), 0.5, [2, -1, 0])
    assert switch_costs(problem).tolist() == [[0.5, 0.5, 0.0], [0.0, 0.0, 0.0], [0.0, 0.5, 0.5]]
    assert switch_cost_of(np.array([2, 1, 1]), problem) == 0.5
    assert switch_cost_of(np.array([0, 0, -1]), problem) == 0.5  # a robot without a task pays nothing


def test_zero_switch_cost_changes_nothing_bit_for_bit():
    rng = np.random.default_rng(1)
    for _ in range(10):
        base = random_problem(rng, 6, 4)
        with_prev = rebuild(base, 0.0, rng.integers(-1, 4, size=6))
        a, b = solve(base), solve(with_prev)
        assert np.array_equal(a.top, b.top) and np.array_equal(a.u, b.u) and a.objective == b.objective


def test_a_large_switch_cost_keeps_the_previous_allocation_and_is_paid_otherwise():
    rng = np.random.default_rng(2)
    for _ in range(10):
        base = random_problem(rng, 4, 3)
        free = solve(base)
        prev = (free.top + 1) % 3  # every robot had another task than the free optimum
        sticky = solve(rebuild(base, 1e6, prev))
        assert sticky.top.tolist() == prev.tolist()
        # a tiny switch cost: the free optimum plus its price, and never worse than staying put
        cheap = rebuild(base, 1e-9, prev)
        sol = solve(cheap)
        assert sol.objective == pytest.approx(solve_by_enumeration(cheap).objective, rel=1e-6)
        assert sol.objective <= free.objective + 4e-9 + 1e-6 * max(1.0, free.objective)


def test_switch_term_is_in_the_reported_objective():
    rng = np.random.default_rng(3)
    for _ in range(5):
        base = random_problem(rng, 3, 2)
        problem = rebuild(base, 0.25, 1 - solve(base).top)
        sol = solve(problem)
        assert sol.objective == pytest.approx(solve_by_enumeration(problem).objective, rel=1e-6)
        # the same allocation without the switch term, plus 0.25 per robot that left its previous task
        plain = fixed_alpha_qp(base, tuple(sol.top))[0]
        assert sol.objective == pytest.approx(plain + 0.25 * np.sum(sol.top != problem.prev_top), rel=1e-6)


def test_prev_top_is_validated():
    base = random_problem(np.random.default_rng(4), 2, 2)
    with pytest.raises(ValueError, match="prev_top"):
        rebuild(base, 1.0, [0, 2])


def test_controller_passes_its_remembered_tops_as_the_previous_allocation(monkeypatch):
    from mrta.config import load_scenario, team_config

    sc = load_scenario("exp1")
    cfg = team_config(sc, "baseline")
    seen = []
    real = team_solve.solve

    def spy(problem, **kw):
        seen.append(problem.prev_top.copy())
        return real(problem, **kw)

    monkeypatch.setattr(team_solve, "solve", spy)
    alloc = controller_mod.AdaptiveAllocator(cfg, dict(zip(sc.robot_ids, sc.initial_specializations())))
    models, states = sc.models(), sc.initial_states()
    d1 = alloc.step(sc.robot_ids, models, states)
    alloc.commit(sc.robot_ids, d1.u)
    d2 = alloc.step(sc.robot_ids, models, states)
    assert seen[0].tolist() == [-1] * len(sc.robot_ids)  # nobody had a task yet
    assert seen[1].tolist() == d1.top.tolist() and d2.status == "optimal"


GOOD = {
    "C": 1000.0,
    "l": 0.001,
    "kappa": 100.0,
    "delta_max": 1000.0,
    "pi_star": [0.5, 0.5],
    "switch_cost": 2.0,
    "robots": [
        {"s": [1, 0.5], "u_max": [0.2, 0.2], "Lg": [[-1, 0], [0, 1]], "r": [0.1, 0.05], "previous": 1},
        {"s": [0.2, 1], "u_max": [0.2, 0.2], "Lg": [[1, 1], [0.5, -1]], "r": [0.2, 0.1], "previous": -1},
    ],
}


def test_instance_json_reads_switch_cost_and_previous():
    problem, _ = parse_instance(GOOD)
    assert problem.params.switch_cost == 2.0 and problem.prev_top.tolist() == [1, -1]
    out = solve_instance(GOOD)
    assert out["alpha"][0] == [0, 1]  # switching would cost 2.0, far more than anything else here
    assert out["objective"] == pytest.approx(solve_by_enumeration(problem).objective, rel=1e-6)
    plain = copy.deepcopy(GOOD)
    del plain["switch_cost"], plain["robots"][0]["previous"], plain["robots"][1]["previous"]
    problem, _ = parse_instance(plain)
    assert problem.params.switch_cost == 0.0 and problem.prev_top.tolist() == [-1, -1]


@pytest.mark.parametrize(
    "path,value,field",
    [
        (("switch_cost",), -1.0, "switch_cost"),
        (("switch_cost",), "high", "switch_cost"),
        (("robots", 0, "previous"), 2, "robots[0].previous"),
        (("robots", 0, "previous"), -2, "robots[0].previous"),
        (("robots", 1, "previous"), 0.5, "robots[1].previous"),
        (("robots", 1, "previous"), True, "robots[1].previous"),
    ],
)
def test_malformed_switch_fields_name_the_field(path, value, field):
    data = copy.deepcopy(GOOD)
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    with pytest.raises(InstanceError) as err:
        solve_instance(data)
    assert str(err.value).startswith(field)


SCENARIO = {
    "name": "t",
    "robots": [
        {"id": "a", "kind": "unicycle", "x": 0.0, "y": 0.0},
        {"id": "b", "kind": "single_integrator", "x": 0.5, "y": 0.0},
    ],
    "tasks": [{"id": "g1", "goal": [1.0, 0.5], "pi_star": 0.5}, {"id": "g2", "goal": [-1.0, 0.5], "pi_star": 0.5}],
}


def test_scenario_miqp_switch_cost_is_parsed_and_validated():
    assert parse_scenario(copy.deepcopy(SCENARIO)).params.switch_cost == 0.0
    data = copy.deepcopy(SCENARIO)
    data["miqp"] = {"switch_cost": 0.5}
    assert parse_scenario(data).params.switch_cost == 0.5
    for bad, msg in ((-0.1, "miqp.switch_cost: must be >= 0"), ("x", "miqp.switch_cost: expected a number")):
        data["miqp"] = {"switch_cost": bad}
        with pytest.raises(ScenarioError, match=msg):
            parse_scenario(data)


@pytest.mark.parametrize("name", ["gurobi", "scip"])
def test_anchors_include_the_switch_term(name):
    from mrta.bench import anchors
    from mrta.bench import solver as bench

    if not anchors.available()[name]:
        pytest.skip(f"{name} not installed")
    solve_anchor = anchors.solve_gurobi if name == "gurobi" else anchors.solve_scip
    rng = np.random.default_rng(6)
    for _ in range(3):
        base = random_problem(rng, 3, 3)
        problem = rebuild(base, 0.05, (solve(base).top + 1) % 3)
        truth = solve_by_enumeration(problem)
        res = solve_anchor(problem, time_limit=30)
        assert res.status == "optimal"
        assert bench.ExactEvaluator(problem)(res.top) == pytest.approx(truth.objective, rel=1e-6)
        assert res.objective == pytest.approx(truth.objective, rel=1e-3)
