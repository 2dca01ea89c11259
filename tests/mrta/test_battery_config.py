"""Battery keys of a scenario file (mrta.config.batteries): a bad one is one line naming the key, exit 2.

And the checks made at load: a battery needs a station it can reach from its start.
"""

from __future__ import annotations

import pytest

from mrta import cli
from mrta.config import SCENARIO_DIR, ScenarioError, load_scenario, parse_scenario
from mrta.config.batteries import batteries, stations
from mrta.config.files import read_toml

PERSISTENT = (SCENARIO_DIR / "persistent.toml").read_text(encoding="utf-8")


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("battery = { start = 35.0 }", "battery = { start = 35.0, volts = 12 }", "robots[0].battery.volts"),
        ("battery = { start = 35.0 }", "battery = { start = -1.0 }", "robots[0].battery.start"),
        ("battery = { start = 35.0 }", "battery = { start = 500.0 }", "robots[0].battery.start"),
        ("battery = { start = 35.0 }", 'battery = { start = "full" }', "robots[0].battery.start"),
        ("battery = { start = 35.0 }", "battery = 3", "robots[0].battery"),
        ("capacity = 100.0 ", "capacity = nan ", "battery.capacity"),
        ("capacity = 100.0 ", "capacity = 1e300 ", "battery.capacity"),
        ("drain_idle = 1.0 ", "drain_idle = -1.0 ", "battery.drain_idle"),
        ("charge_rate = 12.0 ", "charge_rate = 0.0 ", "battery.charge_rate"),
        ("reserve = 5.0 ", "reserve = 100.0 ", "battery.leave"),
        ('robots = "all"', 'robots = "some"', "battery.robots"),
        ("gain = 0.2              # 1/s, the", "gian = 0.2 # 1/s, the", "battery.gian"),
        ("battery = { start = 35.0 }", "battery = { start = 6.0 }", "robots[0].battery.start"),  # unreachable
        ("radius = 0.08", "radius = -0.08", "tasks[2].radius"),
        ("station = [0.0, -0.7]", "station = [0.0, -7.0]", "tasks[2].station"),
    ],
)
def test_a_bad_battery_key_is_one_line_naming_it_exit_2(old, new, key, tmp_path, capsys):
    assert old in PERSISTENT
    path = tmp_path / "s.toml"
    path.write_text(PERSISTENT.replace(old, new, 1), encoding="utf-8")
    status = cli.main(["run", str(path), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert status == 2 and "Traceback" not in err and len(lines) == 1, err
    assert key in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_a_battery_without_a_station_is_refused():
    data = read_toml(SCENARIO_DIR / "persistent.toml")
    data["tasks"] = [t for t in data["tasks"] if t.get("kind") != "charge"]
    with pytest.raises(ScenarioError, match=r"robots\[0\]\.battery: a robot with a battery needs a charge task"):
        parse_scenario(data)


def test_the_team_table_gives_every_robot_its_battery_and_a_robot_overrides_it():
    s = load_scenario("persistent")
    assert [b.start for b in batteries(s)] == [35.0, 100.0, 60.0, 80.0]
    assert {b.capacity for b in batteries(s)} == {100.0} and len(stations(s)) == 1
    assert s.tasks[2].pi_star == 0.0 and s.tasks[2].T == 0.0


def _with_kinds(team: dict, kinds: dict) -> dict:
    """persistent.toml with r3 and r4 as quadcopters ("single_integrator"), the [battery] table replaced."""
    data = read_toml(SCENARIO_DIR / "persistent.toml")
    for r in data["robots"][2:]:
        r["kind"] = "single_integrator"
        r.pop("theta", None)
    for r in data["robots"]:
        r.pop("battery", None)
    data["battery"] = {**team, **kinds}
    return data


def test_a_kind_table_gives_that_kind_its_battery_over_the_team_table_and_under_a_robots_own():
    base = {"capacity": 100.0, "drain_idle": 1.0, "charge_rate": 12.0}
    data = _with_kinds(base, {"single_integrator": {"capacity": 50.0, "drain_idle": 2.0}})
    got = batteries(parse_scenario(data))
    assert got[:2] == [None, None]  # no robots = "all": only the kind's robots have one
    assert [(b.capacity, b.drain_idle, b.charge_rate) for b in got[2:]] == [(50.0, 2.0, 12.0)] * 2
    data["robots"][3]["battery"] = {"capacity": 40.0}
    data["battery"]["robots"] = "all"
    got = batteries(parse_scenario(data))
    assert [b.capacity for b in got] == [100.0, 100.0, 50.0, 40.0] and got[3].drain_idle == 2.0


@pytest.mark.parametrize(
    "kinds, key",
    [
        ({"hovercraft": {"capacity": 5.0}}, "battery.hovercraft"),
        ({"single_integrator": {"volts": 12.0}}, "battery.single_integrator.volts"),
        ({"single_integrator": {"capacity": -5.0}}, "battery.single_integrator.capacity"),
        ({"single_integrator": {"start": 2.0, "capacity": 100.0}}, "battery.start"),  # cannot reach the station
    ],
)
def test_a_bad_kind_table_is_refused_naming_the_key(kinds, key):
    data = _with_kinds({"capacity": 100.0, "drain_idle": 1.0, "charge_rate": 12.0}, kinds)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data)
    assert key in str(err.value), str(err.value)
