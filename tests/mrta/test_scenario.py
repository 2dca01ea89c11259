"""Scenario files: the shipped ones load by bare name; bad ones are rejected naming the key."""

import subprocess
import sys

import pytest
from kit import CHILD_GUARD

from mrta.config import ScenarioError, load_scenario, parse_scenario
from mrta.config.scenario import RobotSpec, Scenario, TaskSpec, default

BASE = {
    "name": "t",
    "robots": [
        {"id": "a", "kind": "unicycle", "x": 0.0, "y": 0.0},
        {"id": "b", "kind": "single_integrator", "x": 0.5, "y": 0.0},
    ],
    "tasks": [{"id": "g1", "goal": [1.0, 0.5], "pi_star": 0.5}, {"id": "g2", "goal": [-1.0, 0.5], "pi_star": 0.5}],
}


def variant(**changes):
    import copy

    data = copy.deepcopy(BASE)
    for path, value in changes.items():
        keys = path.split("__")
        target = data
        for k in keys[:-1]:
            target = target[int(k)] if k.isdigit() else target[k]
        target[keys[-1]] = value
    return data


@pytest.mark.parametrize("name", ["exp1", "exp2"])
def test_shipped_scenarios_load_by_bare_name(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.steps > 0 and sc.focus_robot in sc.robot_ids


@pytest.mark.parametrize(
    "changes,key",
    [
        ({"bogus": 1}, "bogus: unknown key"),
        ({"duration": "long"}, "duration: expected a number"),
        ({"robots__0__x": 5.0}, "robots[0].x: robot a at (5.0, 0.0) is outside the arena"),
        ({"robots__1__x": 0.02}, "robots[1].x: robots a and b are on one spot"),
        ({"robots__0__kind": "tank"}, "robots[0].kind"),
        ({"robots__0__s": [0.0, 1.0], "robots__1__s": [0.0, 0.5]}, "tasks[0]: no robot can ever do task 'g1'"),
        ({"robots__0__s": [2.0, 1.0]}, "robots[0].s"),
        ({"tasks__0__goal": [3.0, 0.0]}, "tasks[0].goal"),
        ({"tasks__1__id": "g1"}, "tasks: id 'g1' is used twice"),
        ({"robots__1__id": "rö"}, "robots[1].id: not an id"),  # ASCII only, as on the wire
        ({"miqp": {"kappa": 1.0}}, "miqp.kappa: must be > 1"),
        ({"miqp": {"delta_max": -1.0}}, "miqp.delta_max: must be > 0"),
        ({"miqp": {"lambda": 1.0}}, "miqp.lambda: unknown key"),
        ({"gamma": {"kind": "quadratic"}}, "gamma.kind"),
        ({"safety": {"decompose": "yes"}}, "safety.decompose: must be true or false"),
        ({"arena": {"x_max": -1.5}}, "arena.x_max: the arena must be at least"),
        ({"arena": {"y_min": "low"}}, "arena.y_min: expected a number"),
        ({"arena": {"z_max": 1.0}}, "arena.z_max: unknown key"),
        ({"arena": {"x_min": -1e9}}, "arena.x_min"),
        ({"focus_robot": "zz"}, "focus_robot"),
        ({"learner": {"share": "team"}}, "learner.share: 'team' is not one of robot, kind"),
        ({"learner": {"refit_delay": 0}}, "learner.refit_delay: must be > 0"),
        ({"learner": {"refit_samples": 2.5}}, "learner.refit_samples: expected an integer"),
        (
            {"disturbances": [{"id": "d", "x_min": 1, "x_max": 0, "y_min": 0, "y_max": 1, "a": 0.1}]},
            "disturbances[0].x_min",
        ),
    ],
)
def test_bad_scenarios_name_the_key(changes, key):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(variant(**changes))
    assert key in str(err.value)


def test_toml_syntax_error_names_the_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration = = 3\n')
    with pytest.raises(ScenarioError, match="line 2"):
        load_scenario(str(bad))


def test_cli_rejects_a_bad_scenario_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nwhat = 1\n')
    proc = subprocess.run(
        [sys.executable, "-m", "mrta.cli", "run", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=CHILD_GUARD,
    )
    assert proc.returncode == 2 and "what: unknown key" in proc.stderr and "Traceback" not in proc.stderr


def test_unknown_scenario_name_lists_known_ones():
    with pytest.raises(ScenarioError, match="exp1"):
        load_scenario("no_such_scenario")


def test_an_absent_key_takes_the_dataclass_default():
    """One home per default: what a file leaves out is what the dataclasses say."""
    sc = parse_scenario(BASE)
    for name in (
        "duration",
        "dt",
        "beta",
        "safety_radius",
        "barrier_gain",
        "gamma",
        "params",
        "learner",
        "description",
    ):
        assert getattr(sc, name) == default(Scenario, name), name
    assert sc.tasks[0].T == default(TaskSpec, "T") and sc.robots[0].theta == default(RobotSpec, "theta")
    with_region = variant(disturbances=[{"id": "d", "x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1, "a": 0.1}])
    assert parse_scenario(with_region).regions[0].affects == ("unicycle",)


TRACK = {"id": "c", "kind": "track", "centre": [0.0, 0.0], "radius": 0.4, "period": 50.0, "pi_star": 0.5}


@pytest.mark.parametrize(
    "task,key",
    [
        ({"kind": "patrol"}, "tasks[0].kind"),
        ({"goal": [0.0, 0.0], "centre": [0.0, 0.0]}, "tasks[0].centre: unknown key"),  # a go-to-goal has no centre
        ({**TRACK, "waypoints": [[0, 0], [1, 0]]}, "tasks[0].waypoints: a track is a circle"),
        ({"id": "c", "kind": "track", "pi_star": 0.5}, "tasks[0].centre: missing"),
        ({**TRACK, "radius": -1.0}, "tasks[0].radius: must be > 0"),
        ({**TRACK, "period": 5.0}, "tasks[0].period: the goal moves at 0.503 m/s, at most 0.1"),
        ({**TRACK, "radius": 1.2, "period": 120.0}, "tasks[0].radius: the path leaves the arena"),
        ({**TRACK, "direction": "up"}, "tasks[0].direction"),
        (
            {"id": "l", "kind": "track", "waypoints": [[0, 0]], "speed": 0.05, "pi_star": 0.5},
            "tasks[0].waypoints: a loop needs",
        ),
        (
            {"id": "l", "kind": "track", "waypoints": [[0, 0], [0, 0]], "speed": 0.05, "pi_star": 0.5},
            "tasks[0].waypoints[1]",
        ),
        (
            {"id": "l", "kind": "track", "waypoints": [[0, 0], [2.0, 0]], "speed": 0.05, "pi_star": 0.5},
            "tasks[0].waypoints: the path",
        ),
        ({"id": "l", "kind": "track", "waypoints": [[0, 0], [1, 0]], "pi_star": 0.5}, "tasks[0].speed: missing"),
        (
            {"id": "l", "kind": "track", "waypoints": [[0, 0], [1, "x"]], "speed": 0.05, "pi_star": 0.5},
            "tasks[0].waypoints[1][1]",
        ),
    ],
)
def test_bad_task_tables_name_the_key(task, key):
    data = variant()
    data["tasks"][0] = task
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert key in str(err.value)


def test_track_scenario_ships_and_moves():
    sc = load_scenario("track")
    kinds = {t.kind for t in sc.tasks}
    assert kinds == {"track", "go_to_goal"} and {r.kind for r in sc.robots} == {"unicycle", "single_integrator"}
    patrol = sc.tasks[0].task
    assert patrol.moving and not (patrol.marker(0.0) == patrol.marker(10.0)).all()


@pytest.mark.parametrize("name", ["team24", "team64", "team100", "team1000"])
def test_team_scenarios_ship_spread_out(name):
    """The benchmarks' teams load, and no two output points start within the filter's margin band (0.25 m)."""
    import numpy as np

    from mrta.sim.kinds import ROBOT_KINDS

    sc = load_scenario(name)
    assert len(sc.robot_ids) == int(name[4:])
    p = np.array([ROBOT_KINDS[r.kind]().output(x) for r, x in zip(sc.robots, sc.initial_states())])
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1)) + 9.0 * np.eye(len(p))
    assert d.min() > 0.25


def test_an_arena_table_moves_the_walls_for_robots_tasks_and_the_safety_filters():
    big = {"x_min": -6.0, "x_max": 6.0, "y_min": -4.0, "y_max": 4.0}
    sc = parse_scenario(variant(arena=big, robots__0__x=5.0, tasks__0__goal=[-5.5, 3.5]))
    assert (sc.arena.x_min, sc.arena.x_max, sc.arena.y_min, sc.arena.y_max) == (-6.0, 6.0, -4.0, 4.0)
    assert sc.safety_options()["arena"] == sc.arena
    assert parse_scenario(BASE).arena == default(Scenario, "arena")  # the Robotarium's
    with pytest.raises(ScenarioError, match="tasks.0..goal"):
        parse_scenario(variant(arena=big, tasks__0__goal=[6.5, 0.0]))


def test_safety_decompose_selects_the_whole_team_qp():
    assert parse_scenario(BASE).safety_decompose is True
    assert parse_scenario(variant(safety={"decompose": False})).safety_decompose is False
