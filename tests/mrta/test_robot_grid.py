"""`[[robot_grid]]` (mrta.config.grid): a block of robots in a few lines, checked as [[robots]] entries are;
a bad grid is rejected naming the grid's key, and from the command line as one line, exit 2."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta import cli
from mrta.config import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario
from mrta.config.files import read_toml

GRID = {"kind": "single_integrator", "count": 5, "columns": 3, "origin": [-1.0, 0.5], "spacing": [0.3, -0.4]}
BASE = {
    "name": "g",
    "robots": [{"id": "a", "kind": "unicycle", "x": 1.2, "y": -0.8}],
    "robot_grid": [GRID],
    "tasks": [{"id": "g1", "goal": [1.0, 0.5], "pi_star": 0.5}, {"id": "g2", "goal": [-1.0, 0.5], "pi_star": 0.5}],
}


def with_grid(**changes):
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        if value is None:
            del data["robot_grid"][0][key]
        else:
            data["robot_grid"][0][key] = value
    return data


def test_a_grid_fills_rows_of_columns_after_the_listed_robots():
    sc = parse_scenario(with_grid(theta=0.5, s=[0.2, 0.9], id_prefix="q", first=7))
    assert [r.id for r in sc.robots] == ["a", "q7", "q8", "q9", "q10", "q11"]
    grid = sc.robots[1:]
    # rows of 3 from the origin: x by 0.3, then the next row 0.4 lower
    expected = [(-1.0, 0.5), (-0.7, 0.5), (-0.4, 0.5), (-1.0, 0.1), (-0.7, 0.1)]
    np.testing.assert_allclose([(r.x, r.y) for r in grid], expected, atol=1e-12)
    assert {(r.kind, r.theta, r.s) for r in grid} == {("single_integrator", 0.5, (0.2, 0.9))}


def test_default_ids_start_at_r1_and_a_grid_alone_is_a_team():
    data = with_grid()
    del data["robots"]
    sc = parse_scenario(data)
    assert sc.robot_ids == ["r1", "r2", "r3", "r4", "r5"] and sc.focus_robot == "r1"


@settings(max_examples=60, deadline=None)
@given(
    count=st.integers(1, 60),
    columns=st.integers(1, 12),
    origin=st.tuples(st.floats(-1.5, -1.0), st.floats(0.5, 0.9)),
    spacing=st.tuples(st.floats(0.12, 0.4), st.floats(-0.4, -0.12)),
)
def test_every_robot_of_a_grid_sits_on_its_lattice_point(count, columns, origin, spacing):
    """Against the lattice built another way (numpy indices): a grid inside the arena loads with each robot
    at origin + (column, row) * spacing; one reaching outside is refused naming origin or spacing."""
    columns = min(columns, count)
    data = with_grid(count=count, columns=columns, origin=list(origin), spacing=list(spacing))
    data["robots"] = []
    rows, cols = np.divmod(np.arange(count), columns)
    points = np.asarray(origin) + np.stack([cols, rows], axis=1) * np.asarray(spacing)
    inside = np.all((points >= [-1.6 + 0.055, -1.0 + 0.055]) & (points <= [1.6 - 0.055, 1.0 - 0.055]))
    if not inside:
        with pytest.raises(ScenarioError, match=r"robot_grid\[0\]\.(origin|spacing): a robot of the grid at"):
            parse_scenario(data)
        return
    sc = parse_scenario(data)
    np.testing.assert_allclose([(r.x, r.y) for r in sc.robots], points, atol=1e-8)


@pytest.mark.parametrize(
    "changes,key",
    [
        ({"colour": "red"}, "robot_grid[0].colour: unknown key"),
        ({"kind": None}, "robot_grid[0].kind: missing"),
        ({"kind": "tank"}, "robot_grid[0].kind: 'tank' is not one of"),
        ({"count": None}, "robot_grid[0].count: missing"),
        ({"count": 0}, "robot_grid[0].count: must be >= 1"),
        ({"count": 2.5}, "robot_grid[0].count: expected an integer"),
        ({"count": True}, "robot_grid[0].count: expected an integer"),
        ({"count": 10**7}, "robot_grid[0].count: must be <= 100000"),
        ({"columns": 0}, "robot_grid[0].columns: must be >= 1"),
        ({"columns": 6}, "robot_grid[0].columns: must be <= count (5)"),
        ({"origin": None}, "robot_grid[0].origin: missing"),
        ({"origin": [0.0]}, "robot_grid[0].origin: expected 2 items"),
        ({"origin": [0.0, "up"]}, "robot_grid[0].origin[1]: expected a number"),
        ({"origin": [float("nan"), 0.0]}, "robot_grid[0].origin[0]: must be finite"),
        ({"origin": [5.0, 0.5]}, "robot_grid[0].origin: a robot of the grid at (5, 0.5) is outside the arena"),
        ({"spacing": None}, "robot_grid[0].spacing: missing"),
        ({"spacing": [0.05, -0.4]}, "robot_grid[0].spacing[0]: |0.05| m puts robots closer than"),
        ({"spacing": [0.3, 0.0]}, "robot_grid[0].spacing[1]: |0| m puts robots closer than"),
        ({"spacing": [1.5, -0.4]}, "robot_grid[0].spacing: a robot of the grid at (2, 0.5) is outside the arena"),
        ({"spacing": [0.3, 1e9]}, "robot_grid[0].spacing[1]: must be <= 1000"),
        ({"id_prefix": "r ö"}, "robot_grid[0].id_prefix: not an id"),
        ({"id_prefix": "x" * 64}, "robot_grid[0].id_prefix: ids"),
        ({"first": -1}, "robot_grid[0].first: must be >= 0"),
        ({"theta": "north"}, "robot_grid[0].theta: expected a number"),
        ({"s": [2.0, 1.0]}, "robot_grid[0].s[0]: must be <= 1"),
        ({"s": [1.0]}, "robot_grid[0].s: expected 2 items"),
        ({"battery": {"volts": 12}}, "robot_grid[0].battery.volts: unknown key"),
        ({"id_prefix": "a", "first": 0, "count": 1, "columns": 1}, "robots: id 'a0' is used twice"),
    ],
)
def test_a_bad_grid_is_refused_naming_its_key(changes, key):
    if key.startswith("robots: id"):  # a grid's id taken by a listed robot
        data = with_grid(**changes)
        data["robots"][0]["id"] = "a0"
    else:
        data = with_grid(**changes)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert key in str(err.value)


def test_a_grid_on_a_listed_robot_is_refused_as_two_robots_on_one_spot():
    data = with_grid()
    data["robots"][0].update(kind="single_integrator", x=-0.7, y=0.1)
    with pytest.raises(ScenarioError, match="robots a and r5 are on one spot"):
        parse_scenario(data)


@pytest.mark.parametrize("value", [3, [1, 2], {"kind": "unicycle"}])
def test_robot_grid_must_be_an_array_of_tables(value):
    data = copy.deepcopy(BASE)
    data["robot_grid"] = value
    with pytest.raises(ScenarioError, match=r"robot_grid: expected an array of tables \(\[\[robot_grid\]\]\)"):
        parse_scenario(data)


def test_a_bad_grid_from_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    text = (SCENARIO_DIR / "team1000.toml").read_text(encoding="utf-8")
    assert "count = 260" in text
    path = tmp_path / "s.toml"
    path.write_text(text.replace("count = 260", "count = -3", 1), encoding="utf-8")
    status = cli.main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2 and "Traceback" not in err and len(lines) == 1, err
    assert "robot_grid[0].count: must be >= 1" in lines[0]
    assert not (tmp_path / "out").exists()


def test_team1000_is_four_grids_of_a_checkerboard():
    data = read_toml(SCENARIO_DIR / "team1000.toml")
    assert "robots" not in data and len(data["robot_grid"]) == 4
    sc = load_scenario("team1000")
    assert sc.robot_ids == [f"r{k}" for k in range(1, 1001)]
    kinds = {r.kind for r in sc.robots}
    assert kinds == {"unicycle", "single_integrator"}
    # output points on one 40 x 25 lattice: neighbours of the other kind along both axes
    by_point = {(round(r.x + 0.05 * (r.kind == "unicycle"), 3), round(r.y, 3)): r.kind for r in sc.robots}
    assert len(by_point) == 1000
    assert by_point[(-5.0, 3.1)] != by_point[(-4.744, 3.1)] and by_point[(-5.0, 3.1)] != by_point[(-5.0, 2.842)]
