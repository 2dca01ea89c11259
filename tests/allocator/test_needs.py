"""Head counts, capabilities and requirements, idle robots (docs/method.md sec. 12): exact against enumeration."""

import copy
import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.allocator import InstanceError, solve_instance
from mrta.allocator.assignment import slot_increments
from mrta.allocator.bounded_assignment import assign_bounded, assign_milp
from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.instance_json import parse_instance
from mrta.allocator.miqp import solve
from mrta.allocator.problem import Needs, Problem, idle_costs
from mrta.allocator.random_instances import adversarial_problem, random_problem, with_needs, with_switching

REL = 1e-6


def brute_assignment(costs, eligible, inc, idle, lo, hi, capable=None, n_cap=None):
    """Every choice of every robot, by hand: the smallest value meeting the head counts and the capable
    head counts (inf: none)."""
    N, M = costs.shape
    capable = np.zeros((N, M), dtype=bool) if capable is None else capable
    n_cap = np.zeros(M, dtype=int) if n_cap is None else n_cap
    options = list(range(M)) + ([-1] if idle is not None else [])
    best = np.inf
    for top in itertools.product(options, repeat=N):
        value = sum(idle[i] if m < 0 else costs[i, m] for i, m in enumerate(top))
        heads = [sum(1 for m in top if m == t) for t in range(M)]
        able = [sum(1 for i, m in enumerate(top) if m == t and capable[i, t]) for t in range(M)]
        if not np.isfinite(value) or any(h < a or h > b for h, a, b in zip(heads, lo, hi)):
            continue
        if any(c < n for c, n in zip(able, n_cap)):
            continue
        elig = [sum(1 for i, m in enumerate(top) if m == t and eligible[i, t]) for t in range(M)]
        best = min(best, value + sum(inc[t, : elig[t]].sum() for t in range(M)))
    return best


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    N=st.integers(1, 6),
    M=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
    idle=st.booleans(),
    counted=st.booleans(),
)
def test_bounded_assignment_equals_brute_force_and_the_milp_reference(N, M, seed, idle, counted):
    rng = np.random.default_rng(seed)
    costs = rng.uniform(-1.0, 3.0, (N, M)) * rng.choice([1e-3, 1.0, 1e3])
    costs[rng.uniform(size=(N, M)) < 0.15] = np.inf
    eligible = rng.uniform(size=(N, M)) > 0.3
    inc = slot_increments(rng.dirichlet(np.ones(M)), rng.uniform(0, 2, M), float(rng.choice([1.0, 1e3])), N)
    idle_c = rng.uniform(0, 3, N) if idle else None
    lo = rng.integers(0, 3, M)
    hi = lo + rng.integers(0, 4, M)
    # capable head counts: every eligible robot capable, some others too
    capable = (eligible | (rng.uniform(size=(N, M)) < 0.4)) if counted else None
    n_cap = rng.integers(0, 4, M) if counted else None
    truth = brute_assignment(costs, eligible, inc, idle_c, lo, hi, capable, n_cap)
    as_rows = {} if capable is None else {"capability": capable.astype(float), "requires": np.diag(n_cap)}
    for top, value in (
        assign_bounded(costs, eligible, inc, idle_c, lo, hi, capable, n_cap),
        assign_milp(costs, eligible, inc, idle_c, lo, hi, **as_rows),
    ):
        if not np.isfinite(truth):
            assert top is None
            continue
        assert value == pytest.approx(truth, rel=1e-9, abs=1e-9 * max(1.0, abs(truth)))
        heads = np.bincount(top[top >= 0], minlength=M)
        assert np.all(heads >= lo) and np.all(heads <= hi) and (idle or np.all(top >= 0))
        if capable is not None:
            on = top >= 0
            able = np.bincount(top[on], weights=capable[np.flatnonzero(on), top[on]], minlength=M)
            assert np.all(able >= n_cap)


def test_bounded_assignment_refuses_an_eligible_robot_outside_the_capable_set():
    costs, eligible = np.zeros((2, 1)), np.ones((2, 1), dtype=bool)
    inc = slot_increments(np.ones(1), np.ones(1), 1.0, 2)
    with pytest.raises(ValueError, match="capable"):
        assign_bounded(costs, eligible, inc, None, [0], [2], np.array([[True], [False]]), [1])


def _objective_of(problem, sol):
    """The MIQP objective of the returned (top, u, delta), from its terms."""
    from mrta.allocator.problem import distribution_cost, eligible_counts, switch_cost_of

    p = problem.params
    return (
        np.sum(sol.u**2)
        + p.l * np.sum(problem.s * sol.delta**2)
        + distribution_cost(eligible_counts(sol.top, problem), problem)
        + switch_cost_of(sol.top, problem)
    )


@pytest.mark.parametrize("engine", ["native", "piqp"])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    N=st.integers(1, 5),
    M=st.integers(1, 3),
    seed=st.integers(0, 2**31 - 1),
    family=st.sampled_from(["paper", "adversarial", "switch"]),
)
def test_search_with_needs_matches_enumeration(engine, N, M, seed, family):
    """Random head counts, requirements and idling: the search's optimum is enumeration's, and its answer
    meets every need; where enumeration finds no allocation, the search says infeasible and why."""
    if (M + 1) ** N > 1100:
        N = 4
    rng = np.random.default_rng(seed)
    base = random_problem(rng, N, M) if family == "paper" else adversarial_problem(rng, N, M)
    if family == "switch":
        base = with_switching(rng, base)
    problem = with_needs(rng, base)
    ours, truth = solve(problem, engine=engine), solve_by_enumeration(problem)
    if truth.status == "infeasible":
        assert ours.status == "infeasible"
        assert ours.reason or ours.infeasible_robots
        return
    assert ours.status == "optimal", ours.reason
    assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
    assert ours.bound <= ours.objective + 1e-9 * max(1.0, abs(ours.objective))
    needs = problem.needs
    if needs is not None:
        assert needs.counts_ok(ours.top) and not needs.shortfall(ours.top).any()
    idle = ours.top < 0
    assert np.all(ours.u[idle] == 0.0)
    assert ours.objective == pytest.approx(_objective_of(problem, ours), rel=1e-8, abs=1e-10)


def _team(n_robots=4, n_tasks=2, seed=3, **needs):
    p = random_problem(np.random.default_rng(seed), n_robots, n_tasks)
    need = Needs.build(n_robots, n_tasks, **needs)
    return Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=need)


def test_head_counts_are_met_and_bind():
    free = solve(_team())
    heads = np.bincount(free.top, minlength=2)
    busy = int(np.argmax(heads))
    bound = solve(_team(n_max=[heads[busy] - 1 if m == busy else 4 for m in range(2)]))
    assert bound.status == "optimal"
    assert np.bincount(bound.top, minlength=2)[busy] == heads[busy] - 1
    assert bound.objective >= free.objective - 1e-12


def test_specialization_is_zero_by_construction_where_a_required_capability_lacks():
    plain = random_problem(np.random.default_rng(3), 4, 2)
    problem = _team(capability=[[1.0], [0.0], [2.0], [0.0]], requires=[[1.0], [0.0]])
    assert np.all(problem.s[[1, 3], 0] == 0.0)
    assert np.array_equal(problem.s[[0, 2], 0], plain.s[[0, 2], 0]) and np.array_equal(problem.s[:, 1], plain.s[:, 1])


def test_requirement_is_met_by_the_capable_robots():
    sol = solve(_team(capability=[[1.0], [0.0], [1.0], [0.0]], requires=[[2.0], [0.0]]))
    assert sol.status == "optimal" and sol.top[0] == 0 and sol.top[2] == 0


def test_an_idle_robot_stops_and_pays_its_least_slacks():
    sol = solve(_team(n_max=[1, 1], allow_idle=True))
    problem = _team(n_max=[1, 1], allow_idle=True)
    idle = np.flatnonzero(sol.top < 0)
    assert sol.status == "optimal" and len(idle) == 2
    assert np.all(sol.u[idle] == 0.0)
    expected = problem.params.l * np.sum(problem.s[idle] * np.maximum(problem.r[idle], 0.0) ** 2, axis=1)
    assert np.allclose(idle_costs(problem)[idle], expected)


def test_without_idling_too_few_places_is_infeasible_with_the_reason_and_a_fallback():
    sol = solve(_team(n_max=[1, 1]))
    assert sol.status == "infeasible" and "n_max" in sol.reason
    assert np.all(sol.top >= 0) and np.all(np.isfinite(sol.u))  # the optimum without the head counts


def test_robots_lost_at_run_time_name_the_task():
    """Three robots needed on task 0 when two are left: the status says which task, the robots still move."""
    p = random_problem(np.random.default_rng(3), 2, 2)
    lost = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=Needs.build(2, 2, n_min=[3, 0]))
    sol = solve(lost)
    assert sol.status == "infeasible" and "task 0" in sol.reason and "only 2 robots" in sol.reason
    assert np.all(sol.top >= 0)


GOOD = {
    "C": 1000.0,
    "l": 0.001,
    "kappa": 100.0,
    "delta_max": 1000.0,
    "pi_star": [0.5, 0.5],
    "n_min": [1, 0],
    "n_max": [1, 2],
    "requires": [{"camera": 1.0}, {}],
    "allow_idle": True,
    "robots": [
        {"s": [1, 0.5], "u_max": [0.2, 0.2], "Lg": [[-1, 0], [0, 1]], "r": [0.1, 0.05]},
        {"s": [0.2, 1], "u_max": [0.2, 0.2], "Lg": [[1, 1], [0.5, -1]], "r": [0.2, 0.1], "capabilities": {"camera": 1}},
        {"s": [0.5, 0.5], "u_max": [0.2, 0.2], "Lg": [[1, 0], [0.5, 1]], "r": [0.2, 0.1]},
    ],
}


def test_instance_json_reads_the_needs_and_the_solution_meets_them():
    problem, _ = parse_instance(GOOD)
    assert problem.needs is not None and problem.needs.features == ("camera",)
    assert problem.s[0, 0] == 0.0 and problem.s[2, 0] == 0.0  # no camera
    out = solve_instance(GOOD)
    assert out["status"] == "optimal" and out["alpha"][1] == [1, 0]
    assert out["objective"] == pytest.approx(solve_by_enumeration(problem).objective, rel=1e-6)


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"n_min": [2, 0]}, "task 0: n_min 2 > n_max 1"),
        ({"n_min": [1, 3]}, "task 1: n_min 3 > n_max 2"),
        ({"requires": [{"camera": 2.0}, {}]}, "task 0: requires camera 2"),
        ({"n_max": [1, 1], "allow_idle": False}, "n_max sums to 2 < 3 robots"),
        ({"n_min": [1.5, 0]}, "n_min[0]"),
        ({"requires": [{"camera": -1}, {}]}, "requires[0].camera"),
        ({"allow_idle": 1}, "allow_idle"),
        ({"requires": [{f"f{k}": 1.0 for k in range(20)}, {f"g{k}": 1.0 for k in range(20)}]}, "at most 32"),
    ],
)
def test_instance_json_rejects_needs_no_allocation_meets_naming_the_task(change, needle):
    data = copy.deepcopy(GOOD)
    data.update(change)
    with pytest.raises(InstanceError, match=None) as err:
        parse_instance(data)
    assert needle in str(err.value)


def test_jointly_unmeetable_needs_are_rejected_before_the_solve():
    data = copy.deepcopy(GOOD)
    data["requires"] = [{"camera": 1.0}, {"camera": 1.0}]  # one camera, two tasks that need it
    with pytest.raises(InstanceError) as err:
        parse_instance(data)
    assert "cannot be met together" in str(err.value)


def test_cli_exits_2_with_one_line_naming_the_task(tmp_path):
    data = copy.deepcopy(GOOD)
    data["n_min"] = [2, 0]
    path = tmp_path / "instance.json"
    path.write_text(json.dumps(data))
    proc = subprocess.run([sys.executable, "-m", "mrta.cli", "solve", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "task 0" in proc.stderr


def test_binding_requirements_branch_and_stay_exact():
    """Requirements over unequal capabilities (payloads of 1 and 2 kg, 3 kg needed) that the capable head
    count does not settle: the search branches (and fits its multipliers) and still finds enumeration's
    optimum."""
    rng = np.random.default_rng(5)
    branched = 0
    for _ in range(8):
        p = random_problem(rng, 6, 3)
        cap = np.stack([rng.uniform(size=6) < 0.5, rng.choice([1.0, 2.0], size=6, p=[0.7, 0.3])], axis=1)
        needs = Needs.build(6, 3, [1, 1, 1], [3, 3, 3], cap.astype(float), [[0.0, 3.0], [2.0, 0.0], [0.0, 0.0]])
        problem = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=needs)
        ours, truth = solve(problem), solve_by_enumeration(problem)
        assert ours.status == truth.status
        if truth.status == "optimal":
            assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
        branched += ours.stats["nodes"] > 1
    assert branched >= 2


def test_a_requirement_of_equal_capabilities_is_met_in_the_flow_without_branching():
    """Cameras of 1.0 each, two needed: a capable head count, which the bounded flow meets exactly: the
    search never branches, and agrees with enumeration."""
    rng = np.random.default_rng(11)
    for _ in range(6):
        p = random_problem(rng, 6, 3)
        cap = (rng.uniform(size=(6, 1)) < 0.6).astype(float)
        needs = Needs.build(6, 3, None, [3, 3, 3], cap, [[2.0], [0.0], [1.0]])
        problem = Problem.build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, needs=needs)
        ours, truth = solve(problem), solve_by_enumeration(problem)
        assert ours.status == truth.status and ours.stats["nodes"] == 1
        if truth.status == "optimal":
            assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
            assert not needs.shortfall(ours.top).any()
