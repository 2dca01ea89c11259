"""The batteries' terms in the MIQP (docs/method.md sec. 13: each robot's hard row, its allowed top tasks) are
exact: both engines against enumeration, with and without needs and idling, and through the instance JSON
(`mrta solve`), whose bad values are refused naming the field; the anchors (Gurobi, SCIP) carry them too."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.allocator import InstanceError, solve_instance
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.instance_json import parse_instance
from mrta.allocator.miqp import solve
from mrta.allocator.problem import Params, Problem
from mrta.allocator.random_instances import (
    adversarial_problem,
    random_problem,
    with_charges,
    with_needs,
    with_switching,
)
from mrta.bench import anchors

REL = 1e-6
ROW_TOL = 1e-7  # the hard row as the QPs meet it (their feasibility tolerance, m/s scaled)


def _meets_terms(problem: Problem, sol) -> None:
    """The answer keeps every hard row and takes only allowed top tasks; an idle robot stops."""
    if problem.barrier is not None:
        lhs = np.sum(problem.barrier[:, :2] * sol.u, axis=1)
        rb = problem.barrier[:, 2]
        scale = 1.0 + np.sum(np.abs(problem.barrier[:, :2]) * problem.u_max, axis=1)
        assert np.all(lhs >= rb - ROW_TOL * scale), (lhs, rb)
    if problem.allowed is not None:
        tasked = np.flatnonzero(sol.top >= 0)
        assert problem.allowed[tasked, sol.top[tasked]].all()
    assert np.all(sol.u[sol.top < 0] == 0.0)


@pytest.mark.parametrize("engine", ["native", "piqp"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    N=st.integers(1, 5),
    M=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
    family=st.sampled_from(["paper", "adversarial", "switch", "needs"]),
)
def test_search_with_charge_rows_matches_enumeration(engine, N, M, seed, family):
    """Random charges, reserves and leave levels (as a team's batteries make the rows), and arbitrary hard rows
    and disallowed tasks: the search's optimum is enumeration's and keeps the rows; where enumeration finds
    no allocation, the search says infeasible."""
    if (M + 1) ** N > 1100:
        N = 4
    rng = np.random.default_rng(seed)
    base = adversarial_problem(rng, N, M) if family == "adversarial" else random_problem(rng, N, M)
    if family == "switch":
        base = with_switching(rng, base)
    if family == "needs":
        base = with_needs(rng, base)
    problem = with_charges(rng, base)
    ours, truth = solve(problem, engine=engine), solve_by_enumeration(problem)
    if truth.status == "infeasible":
        assert ours.status == "infeasible"
        return
    assert ours.status == "optimal", (ours.status, ours.reason)
    assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
    assert ours.bound <= ours.objective + 1e-9 * max(1.0, abs(ours.objective))
    _meets_terms(problem, ours)


def _two_tasks(barrier=None, allowed=None, idle=False):
    """Robot 0's task 0 lies at +x, task 1 at -x; robot 1 is free."""
    from mrta.allocator.problem import Needs

    Lg = np.array([[[2.0, 0.0], [-2.0, 0.0]], [[2.0, 0.0], [-2.0, 0.0]]])
    needs = Needs.build(2, 2, allow_idle=True) if idle else None
    return Problem.build(
        Lg, np.full((2, 2), 0.05), np.ones((2, 2)), np.full((2, 2), 0.2), [0.5, 0.5],
        needs=needs, barrier=barrier, allowed=allowed,
    )  # fmt: skip


def test_an_idle_robot_whose_row_asks_it_to_move_does_not_idle():
    """w = 0 breaks a row with rb > 0: idling is then infeasible for that robot, in the search and the reference."""
    free = solve(_two_tasks(idle=True))
    barrier = np.array([[-1.0, 0.0, 0.05], [0.0, 0.0, -np.inf]])
    problem = _two_tasks(barrier=barrier, idle=True)
    sol, truth = solve(problem), solve_by_enumeration(problem)
    assert free.status == sol.status == truth.status == "optimal"
    assert sol.top[0] == 1 and sol.objective == pytest.approx(truth.objective, rel=REL)
    _meets_terms(problem, sol)


GOOD = {
    "C": 1000.0,
    "l": 0.001,
    "kappa": 100.0,
    "delta_max": 1000.0,
    "pi_star": [0.5, 0.5],
    "robots": [
        {"s": [1, 0.5], "u_max": [0.2, 0.2], "Lg": [[2, 0], [-2, 0]], "r": [0.05, 0.05], "barrier": [-1, 0, 0.05]},
        {"s": [0.2, 1], "u_max": [0.2, 0.2], "Lg": [[2, 0], [-2, 0]], "r": [0.05, 0.05], "allowed": [True, False]},
    ],
}


def test_instance_json_carries_the_charge_rows_to_the_solver():
    problem, _ = parse_instance(GOOD)
    assert problem.barrier.tolist() == [[-1.0, 0.0, 0.05], [0.0, 0.0, -np.inf]]
    assert problem.allowed.tolist() == [[True, True], [True, False]]
    out = solve_instance(GOOD)
    assert out["status"] == "optimal" and out["alpha"] == [[0, 1], [1, 0]]
    assert out["objective"] == pytest.approx(solve_by_enumeration(problem).objective, rel=REL)
    assert -out["u"][0][0] >= 0.05 - 1e-7


def _mutate(robot, key, value):
    data = copy.deepcopy(GOOD)
    data["robots"][robot][key] = value
    return data


@pytest.mark.parametrize(
    "robot,key,value,field",
    [
        (0, "barrier", [1.0, 0.0], "robots[0].barrier"),
        (0, "barrier", [1.0, 0.0, float("nan")], "robots[0].barrier[2]"),
        (0, "barrier", [1.0, "x", 0.0], "robots[0].barrier[1]"),
        (0, "barrier", [1.0, 0.0, 1e7], "robots[0].barrier[2]"),
        (0, "barrier", [1.0, 1.0, 0.5], "robots[0].barrier: no input"),
        (0, "barrier", {"Lb": [1, 0]}, "robots[0].barrier"),
        (1, "allowed", [True], "robots[1].allowed"),
        (1, "allowed", [1, 0], "robots[1].allowed[0]"),
        (1, "allowed", [False, False], "robots[1].allowed: no task"),
        (1, "allowed", "all", "robots[1].allowed"),
    ],
)
def test_bad_charge_rows_are_refused_naming_the_field(robot, key, value, field):
    with pytest.raises(InstanceError) as err:
        parse_instance(_mutate(robot, key, value))
    assert str(err.value).startswith(field), str(err.value)


def test_a_robot_allowed_nothing_may_idle_when_idling_is_allowed():
    data = _mutate(1, "allowed", [False, False])
    data["allow_idle"] = True
    out = solve_instance(data)
    assert out["status"] == "optimal" and out["alpha"][1] == [0, 0] and out["u"][1] == [0.0, 0.0]


# A well-scaled big-M (see tests/allocator/test_anchors.py): the anchors' objectives are then the exact optimum's.
WELL_SCALED = Params(C=1e3, l=1e-3, kappa=10.0, delta_max=30.0)


@pytest.mark.parametrize("name", ["gurobi", "scip"])
def test_anchors_with_charge_rows_match_enumeration(name):
    if not anchors.available()[name]:
        pytest.skip(f"{name} not available")
    solver = anchors.solve_gurobi if name == "gurobi" else anchors.solve_scip
    rng = np.random.default_rng(23)
    for k in range(6):
        N, M = 3, 2 + k % 2
        base = random_problem(rng, N, M, params=WELL_SCALED)
        problem = with_charges(rng, with_needs(rng, base) if k % 3 == 2 else base)
        truth, res = solve_by_enumeration(problem), solver(problem, time_limit=30)
        if truth.status == "infeasible":
            assert res.status == "infeasible", (k, res.status)
            continue
        assert res.status == "optimal", (k, res.status)
        assert res.objective == pytest.approx(truth.objective, rel=1e-4, abs=1e-6 * (N + M)), k
