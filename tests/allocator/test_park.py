"""Park positions for idle robots (docs/method.md sec. 12.3): the park drive's velocity against a generic QP
solver, the MIQP with it against enumeration, a scenario's idle robot reaching its park under the safety
filter, and bad park values refused with the key named."""

import copy
import dataclasses
import re

import numpy as np
import piqp
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mrta.allocator.enumerate import solve_by_enumeration
from mrta.allocator.miqp import solve
from mrta.allocator.park import least_velocity
from mrta.allocator.random_instances import adversarial_problem, random_problem, with_needs
from mrta.config.scenario import ScenarioError, parse_scenario

REL = 1e-6


def _qp_least_velocity(a, b, u):
    """min ||w||^2 s.t. a . w >= b, |w_k| <= u_k by PIQP (None: no w in the box meets the row)."""
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.eps_abs = 1e-11
    solver.settings.eps_rel = 1e-12
    scale = max(float(np.linalg.norm(a)), 1e-300)  # the row normalised: PIQP's tolerances are absolute
    G, h = -(a / scale).reshape(1, 2), np.array([-b / scale])
    solver.setup(P=2.0 * np.eye(2), c=np.zeros(2), G=G, h_u=h, x_l=-u, x_u=u)
    return np.array(solver.result.x) if solver.solve() == piqp.PIQP_SOLVED else None


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), axis_zero=st.sampled_from([None, 0, 1]))
def test_the_park_drive_is_the_least_norm_velocity_meeting_its_row(seed, axis_zero):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=2) * rng.choice([1e-3, 1.0, 10.0])
    if axis_zero is not None:
        a[axis_zero] = 0.0
    u = rng.uniform(0.05, 2.0, size=2)
    b = float(rng.uniform(-1.0, 1.5) * np.abs(a) @ u)  # some out of reach
    w = least_velocity(a[None], np.array([b]), u[None])[0]
    assert np.all(np.abs(w) <= u * (1 + 1e-12))
    reference = _qp_least_velocity(a, b, u)
    if reference is None or np.abs(a) @ u < b:  # out of reach: the box corner nearest the row
        assert np.abs(a) @ u < b * (1 + 1e-7) and np.allclose(w, u * np.sign(a))
        return
    assert a @ w >= b - 1e-9 * max(1.0, abs(b))  # feasible, and no larger than the QP solver's optimum
    assert w @ w <= reference @ reference * (1 + 1e-6) + 1e-12


@pytest.mark.parametrize("engine", ["native", "piqp"])
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(N=st.integers(1, 4), M=st.integers(1, 3), seed=st.integers(0, 2**31 - 1), adversarial=st.booleans())
def test_the_search_with_park_drives_matches_enumeration(engine, N, M, seed, adversarial):
    """Random needs with idling and each robot's idle w (within its limits): the search's optimum is
    enumeration's (which fixes an idle robot's w in its QP), and an idle robot is commanded its w."""
    rng = np.random.default_rng(seed)
    base = adversarial_problem(rng, N, M) if adversarial else random_problem(rng, N, M)
    problem = with_needs(rng, base, idle=True)
    idle_w = base.u_max * rng.uniform(-1.0, 1.0, size=(N, 2)) * (rng.uniform(size=(N, 1)) < 0.7)
    problem = dataclasses.replace(problem, idle_w=idle_w)
    ours, truth = solve(problem, engine=engine), solve_by_enumeration(problem)
    if truth.status == "infeasible":
        assert ours.status == "infeasible"
        return
    assert ours.status == "optimal", ours.reason
    assert abs(ours.objective - truth.objective) <= REL * max(1.0, abs(truth.objective))
    idle = ours.top < 0
    assert np.array_equal(ours.u[idle], idle_w[idle])


def test_idle_w_outside_the_limits_is_refused():
    p = random_problem(np.random.default_rng(0), 2, 2)
    for bad in ([[0.0, 0.0], [9.0, 0.0]], [[np.nan, 0.0], [0.0, 0.0]]):
        with pytest.raises(ValueError, match="idle_w"):
            type(p).build(p.Lg, p.r, p.s, p.u_max, p.pi_star, p.T, p.params, idle_w=np.array(bad))


# a camera task only robot "a" can do (n_max 1): robot "b" idles and has a park
PARK_TEAM = {
    "name": "park",
    "duration": 12.0,
    "dt": 0.033,
    "team": {"allow_idle": True},
    "gamma": {"gain": 1.0},
    "robots": [
        {"id": "a", "kind": "single_integrator", "x": -0.8, "y": 0.0, "capabilities": {"camera": 1.0}},
        {"id": "b", "kind": "unicycle", "x": 0.4, "y": 0.0, "park": [0.9, -0.5]},
    ],
    "tasks": [{"id": "look", "goal": [-0.8, 0.5], "pi_star": 0.5, "n_max": 1, "requires": {"camera": 1.0}}],
}


def test_an_idle_robot_drives_to_its_park_under_the_safety_filter():
    from mrta.run.embedded import run_embedded
    from mrta.run.trace import robot_series

    sc = parse_scenario(copy.deepcopy(PARK_TEAM))
    assert sc.robots[1].park == (0.9, -0.5)
    result = run_embedded(sc, "baseline")
    b = robot_series(result.trace.arrays(), "b")
    assert set(b["task"].tolist()) == {""}  # idle throughout
    gap = np.hypot(b["px"] - 0.9, b["py"] + 0.5)
    assert gap[0] > 0.5 and gap[-1] < 0.01
    assert np.all(np.diff(gap) <= 1e-9)  # never away from it
    assert result.violations["collisions"] == 0 and result.violations["out_of_arena"] == 0


@pytest.mark.parametrize(
    "edit,needle",
    [
        (lambda d: d["robots"][1].update(park=[9.0, 0.0]), "robots[1].park: [9.0, 0.0] is outside the arena"),
        (lambda d: d["robots"][1].update(park=[0.0]), "robots[1].park"),
        (lambda d: d["robots"][1].update(park="dock"), "robots[1].park"),
        (lambda d: d["robots"][1].update(park=[float("nan"), 0.0]), "robots[1].park"),
        (lambda d: d.update(park={"boat": [0.0, 0.0]}), "park.boat: not a robot kind"),
        (lambda d: d.update(park={"unicycle": [0.0, 5.0]}), "park.unicycle"),
        (lambda d: d.update(park=[0.0, 0.0]), "park: a table"),
        (
            lambda d: (d["team"].update(allow_idle=False), d["tasks"][0].pop("n_max")),
            "robots[1].park: a park position needs team.allow_idle",
        ),
    ],
)
def test_bad_park_values_are_refused_naming_the_key(edit, needle):
    data = copy.deepcopy(PARK_TEAM)
    edit(data)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_a_kinds_park_applies_under_a_robots_own():
    data = copy.deepcopy(PARK_TEAM)
    data["park"] = {"unicycle": [0.5, 0.5], "single_integrator": [-0.5, -0.5]}
    sc = parse_scenario(data)
    assert [r.park for r in sc.robots] == [(-0.5, -0.5), (0.9, -0.5)]


def test_the_instance_json_takes_an_idle_velocity_per_robot_and_refuses_a_bad_one():
    from mrta.allocator import InstanceError, solve_instance
    from mrta.allocator.instance_json import parse_instance

    data = {
        "C": 1000.0,
        "l": 0.001,
        "kappa": 100.0,
        "delta_max": 1000.0,
        "pi_star": [1.0],
        "n_max": [1],
        "allow_idle": True,
        "robots": [
            {"s": [1.0], "u_max": [0.2, 0.2], "Lg": [[-1, 0]], "r": [0.1]},
            {"s": [0.5], "u_max": [0.2, 0.2], "Lg": [[1, 1]], "r": [0.2], "idle_w": [0.1, -0.05]},
        ],
    }
    problem, _ = parse_instance(data)
    assert np.array_equal(problem.idle_w, [[0.0, 0.0], [0.1, -0.05]])
    out = solve_instance(data)
    idle = [i for i, row in enumerate(out["alpha"]) if not any(row)]
    assert idle and all(out["u"][i] == problem.idle_w[i].tolist() for i in idle)
    for change, needle in (
        ({"idle_w": [0.3, 0.0]}, "robots[1].idle_w: [0.3, 0.0] is beyond u_max"),
        ({"idle_w": [0.1]}, "robots[1].idle_w"),
        ({"idle_w": "fast"}, "robots[1].idle_w"),
    ):
        bad = copy.deepcopy(data)
        bad["robots"][1].update(change)
        with pytest.raises(InstanceError, match=re.escape(needle)):
            parse_instance(bad)
    bad = copy.deepcopy(data)
    bad["allow_idle"] = False
    bad["n_max"] = [2]
    with pytest.raises(InstanceError, match="needs allow_idle"):
        parse_instance(bad)
