"""The allocator as a library: TeamConfig's defaults and go_to_goal, and the column (rps-style) step."""

import numpy as np
import pytest

from mrta.allocator import AdaptiveAllocator, Decision, TeamConfig
from mrta.allocator.rows import Gamma, robot_rows
from mrta.config import parse_scenario, team_config
from mrta.sim import SingleIntegrator, Unicycle, pose_filter, safety_filter, states_from_poses

GOALS = [[1.0, 0.5], [-1.0, -0.5]]
TEAM = [Unicycle(), Unicycle(), SingleIntegrator()]
POSES = np.array([[0.0, 0.4, -0.4], [0.6, -0.6, 0.0], [0.0, 3.0, 0.0]])


def test_team_config_defaults_are_the_scenario_defaults():
    """One home: a scenario that sets nothing and go_to_goal(goals) give the same constants."""
    scenario = parse_scenario(
        {
            "robots": [{"id": "a", "kind": "unicycle", "x": 0.0, "y": 0.0}],
            "tasks": [{"id": "g", "goal": [1.0, 0.5], "pi_star": 1.0}],
        }
    )
    from_file = team_config(scenario, "robust")
    direct = TeamConfig.go_to_goal([[1.0, 0.5]])
    for name in ("params", "gamma", "beta", "dt", "mode"):
        assert getattr(from_file, name) == getattr(direct, name), name
    assert np.array_equal(from_file.T, direct.T) and np.array_equal(from_file.pi_star, direct.pi_star)
    assert direct.gamma == Gamma("linear", 0.08) and direct.dt == 0.033


def test_the_default_gamma_keeps_every_top_row_feasible_in_the_arena():
    """At 0.2 m/s per axis the top row must be satisfiable from any arena point for any goal in it."""
    cfg = TeamConfig.go_to_goal([[1.6, 1.0]])
    model = SingleIntegrator()
    for x in ([-1.6, -1.0], [-1.6, 1.0], [0.0, 0.0], [1.5, 0.9]):
        Lg, r = robot_rows(model, np.array(x), cfg.tasks, cfg.gamma)
        # max over |w_k| <= 0.2 of Lg . w is 0.2 |Lg|_1: the row Lg . w >= r is feasible iff that reaches r
        assert 0.2 * np.abs(Lg[0]).sum() >= r[0], x
    assert Gamma().gain == 0.08


def test_go_to_goal_fills_in_names_fractions_and_weights():
    cfg = TeamConfig.go_to_goal(GOALS)
    assert cfg.task_ids == ("t1", "t2") and cfg.n_tasks == 2
    assert np.array_equal(cfg.pi_star, [0.5, 0.5]) and np.array_equal(cfg.T, [1.0, 1.0])
    named = TeamConfig.go_to_goal(GOALS, [0.7, 0.3], task_ids=["ne", "sw"], beta=2.0, mode="baseline")
    assert named.task_ids == ("ne", "sw") and named.beta == 2.0 and named.mode == "baseline"


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"goals": [[1.0, 0.5, 0.0]]}, "goals"),
        ({"goals": GOALS, "pi_star": [0.5]}, "pi_star"),
        ({"goals": GOALS, "pi_star": [-0.5, 1.5]}, ">= 0"),
        ({"goals": GOALS, "task_ids": ["a", "a"]}, "unique"),
        ({"goals": [[np.nan, 0.0]]}, "finite"),
        ({"goals": GOALS, "dt": 0.0}, "dt"),
        ({"goals": GOALS, "mode": "fast"}, "mode"),
    ],
)
def test_a_bad_team_config_names_the_field(kwargs, message):
    with pytest.raises(ValueError, match=message):
        TeamConfig.go_to_goal(**kwargs)


def test_bad_initial_specializations_are_rejected():
    with pytest.raises(ValueError, match=r"initial_s\['a'\]"):
        AdaptiveAllocator(TeamConfig.go_to_goal(GOALS), {"a": [0.5]})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        AdaptiveAllocator(TeamConfig.go_to_goal(GOALS), {"a": [0.5, 1.5]})


def _integrate(poses, inputs, dt, push=0.0):
    """The caller's own simulator: unicycles in columns 0-1, a single integrator in column 2; `push` m/s along -x."""
    out = poses.copy()
    v, w = inputs[:, :2]
    out[0, :2] += dt * (v * np.cos(poses[2, :2]) - push)
    out[1, :2] += dt * v * np.sin(poses[2, :2])
    out[2, :2] += dt * w
    out[:2, 2] += dt * (inputs[:, 2] - [push, 0.0])
    return out


def test_step_poses_is_step_filter_commit_on_columns():
    """The column call and the row-API cycle (step, filter, commit) give identical inputs and specializations."""
    cfg = TeamConfig.go_to_goal(GOALS, beta=5.0)
    by_rows, by_columns = AdaptiveAllocator(cfg), AdaptiveAllocator(cfg)
    filt = safety_filter()
    certificate = pose_filter(filt, TEAM)
    ids = ["0", "1", "2"]
    poses = POSES.copy()
    for _ in range(40):
        states = states_from_poses(TEAM, poses)
        decision = by_rows.step(ids, TEAM, states)
        u_safe, _ = filt(TEAM, states, decision.u)
        by_rows.commit(ids, u_safe)
        inputs = by_columns.step_poses(poses, TEAM, safety=certificate)
        assert inputs.shape == (2, 3) and np.array_equal(inputs, u_safe.T)
        poses = _integrate(poses, inputs, cfg.dt, push=0.05)
    assert np.array_equal(by_rows.specializations(ids), by_columns.specializations(ids))
    assert by_columns.allocation() == by_rows.allocation()
    assert isinstance(by_columns.last_decision, Decision)
    assert by_columns.last_decision.tasks(cfg.task_ids) == by_columns.allocation()


def test_step_poses_commits_so_the_specializations_adapt():
    """A push the nominal model does not know (baseline) lowers s of the tasks the robots hold: the inputs were committed."""
    cfg = TeamConfig.go_to_goal(GOALS, beta=5.0, mode="baseline")
    alloc = AdaptiveAllocator(cfg)
    poses = POSES.copy()
    for _ in range(60):
        poses = _integrate(poses, alloc.step_poses(poses, TEAM), cfg.dt, push=0.05)
    s = alloc.specializations(["0", "1", "2"])
    # the unicycles drive to x = +1 against the push; the integrator goes to x = -1 with it (no loss)
    assert s[0].min() < 0.95 and s[1].min() < 0.95 and s[2].min() == 1.0, s
    assert set(alloc.allocation()) == {"0", "1", "2"}
    assert set(alloc.allocation().values()) <= set(cfg.task_ids)


def test_a_foreign_certificates_nan_never_reaches_a_robot():
    alloc = AdaptiveAllocator(TeamConfig.go_to_goal(GOALS))

    def broken(dxu, poses):  # an rps-style certificate gone wrong for robot 1
        out = dxu.copy()
        out[:, 1] = np.nan
        return out

    inputs = alloc.step_poses(POSES, TEAM, safety=broken, ids=["a", "b", "c"])
    assert np.all(np.isfinite(inputs)) and np.all(inputs[:, 1] == 0.0)
    assert alloc.events["nonfinite_commands"] == 1
    assert np.all(alloc.memory["b"].u == 0.0)  # what was committed is what was applied


def test_step_poses_checks_ids_against_columns():
    with pytest.raises(ValueError, match="2 ids for 3 pose columns"):
        AdaptiveAllocator(TeamConfig.go_to_goal(GOALS)).step_poses(POSES, TEAM, ids=["a", "b"])


def test_an_allocator_loads_the_compiled_kernels_when_built_not_in_its_first_step():
    """numba loads a kernel at its first call (~0.5 s): in a real-time allocator that was the first step's overrun.
    In a fresh process: building the allocator loads them, and its first step needs no other specialization."""
    import subprocess
    import sys

    code = """
import numpy as np
from mrta.allocator import AdaptiveAllocator, TeamConfig
from mrta.allocator import assignment, pair_qp
from mrta.sim import SingleIntegrator, Unicycle
kernels = (pair_qp._solve_all, assignment._flow)
assert [len(k.signatures) for k in kernels] == [0, 0]
alloc = AdaptiveAllocator(TeamConfig.go_to_goal([[1.0, 0.5], [-1.0, -0.5]]))
built = [len(k.signatures) for k in kernels]
alloc.step_poses(np.array([[0.0, 0.4, -0.4], [0.6, -0.6, 0.0], [0.0, 3.0, 0.0]]), [Unicycle(), Unicycle(), SingleIntegrator()])
print(built, [len(k.signatures) for k in kernels])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["[1,", "1]", "[1,", "1]"], out.stdout


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_state_is_refused_naming_the_robot(bad):
    """A NaN or inf state made rows the search never finished on (it spun in PIQP): refused at the door."""
    alloc = AdaptiveAllocator(TeamConfig.go_to_goal(GOALS))
    poses = POSES.copy()
    poses[1, 0] = bad
    with pytest.raises(ValueError, match=r"states\['0'\] must be 3 finite numbers"):
        alloc.step_poses(poses, TEAM)
    states = [np.array([0.0, 0.6, 0.0]), np.array([0.4, -0.6])]  # a unicycle given a single integrator's state
    with pytest.raises(ValueError, match=r"states\['b'\] must be 3 finite numbers"):
        alloc.step(["a", "b"], [Unicycle(), Unicycle()], states)
    with pytest.raises(ValueError, match="one entry per robot"):
        alloc.step(["a", "b"], [Unicycle()], states[:1])
    assert alloc.step(["a"], [Unicycle()], states[:1]).status == "optimal"  # and it still works
