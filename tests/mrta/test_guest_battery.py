"""A guest's battery and park (docs/missions.md sec. 4, docs/method.md secs. 12.3 and 13): a robot that joins an open
team at run time gets its kind's [battery.<kind>] table (over [battery]'s keys), [battery]'s alone when it says
robots = "all", or none, never the first robot's own; and its kind's [park], never the first robot's own. Its own
process (with_guest) and the allocator (by its kind) agree on it."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from mrta.allocator.battery import Persistence, needed
from mrta.config import ScenarioError, parse_scenario
from mrta.config.files import read_toml, resolve_path
from mrta.config.guests import with_guest
from mrta.config.team import scenario_allocator, team_config
from mrta.sim.kinds import ROBOT_KINDS

BASE = read_toml(resolve_path("persistent"))  # 4 unicycles, each with its own battery = { start = ... }
R1_PARK, UNICYCLE_PARK = [1.2, -0.8], [-1.2, -0.8]


def _scenario(every: bool = False, kind_table: bool = True):
    data = copy.deepcopy(BASE)
    data["battery"].pop("robots")
    if every:
        data["battery"]["robots"] = "all"
    if kind_table:
        data["battery"]["single_integrator"] = {"capacity": 50.0, "start": 40.0, "drain_idle": 0.5}
    data["team"] = {"open": True, "allow_idle": True}
    data["park"] = {"unicycle": UNICYCLE_PARK}
    data["robots"][0]["park"] = R1_PARK
    return parse_scenario(data, "guests")


def test_a_guest_gets_its_kinds_battery_or_none_never_the_first_robots():
    sc = _scenario()
    r1 = sc.robots[0]
    assert r1.battery is not None and r1.battery.start == 35.0 and tuple(r1.park) == tuple(R1_PARK)
    quad = with_guest(sc, "g1", "single_integrator", [0.0, 0.5]).robots[-1]
    assert quad.battery is not None
    assert (quad.battery.capacity, quad.battery.start, quad.battery.drain_idle) == (50.0, 40.0, 0.5)
    assert quad.battery.charge_rate == BASE["battery"]["charge_rate"]  # [battery]'s key under its kind's
    rover = with_guest(sc, "g2", "unicycle", [0.0, 0.5]).robots[-1]
    assert rover.battery is None  # no [battery.unicycle] and no robots = "all": none
    every = with_guest(_scenario(every=True, kind_table=False), "g3", "unicycle", [0.0, 0.5]).robots[-1]
    assert every.battery is not None and every.battery.start == every.battery.capacity == 100.0


def test_a_guest_gets_its_kinds_park_or_none_never_the_first_robots():
    sc = _scenario()
    assert tuple(with_guest(sc, "g2", "unicycle", [0.0, 0.5]).robots[-1].park) == tuple(UNICYCLE_PARK)
    assert with_guest(sc, "g1", "single_integrator", [0.0, 0.5]).robots[-1].park == ()
    cfg = team_config(sc, "baseline")  # the allocator's side: by its kind
    assert tuple(cfg.park("g2", "unicycle")) == tuple(UNICYCLE_PARK) and cfg.park("g1", "single_integrator") is None
    assert tuple(cfg.park("r1", "unicycle")) == tuple(R1_PARK)


def test_a_guest_whose_kinds_battery_cannot_reach_a_station_from_its_pose_is_refused_naming_the_flag():
    data = copy.deepcopy(BASE)
    data["battery"]["single_integrator"] = {"start": 11.0}
    sc = parse_scenario(data, "guests")
    assert with_guest(sc, "g1", "single_integrator", [0.0, -0.6]).robots[-1].battery.start == 11.0  # at the station
    with pytest.raises(ScenarioError, match="--pose") as err:
        with_guest(sc, "g1", "single_integrator", [1.4, 0.8])
    assert "battery.start" in str(err.value)


def test_the_allocator_plans_a_guests_barrier_with_its_kinds_battery():
    sc = _scenario()
    power = scenario_allocator(sc, "baseline").power
    assert isinstance(power, Persistence)
    models = [ROBOT_KINDS["unicycle"](), ROBOT_KINDS["single_integrator"](), ROBOT_KINDS["unicycle"]()]
    points = np.array([[-0.9, 0.3], [1.0, 0.5], [0.9, 0.5]])
    tasks = [t.task for t in sc.tasks]
    # r1 without a reading: no forecast lead of its own in g1's wait (docs/method.md sec. 13)
    terms = power.step(["r1", "g1", "g2"], models, points, [None, 9.0, 9.0], [0, 0, 1], tasks)
    assert terms is not None
    guest = next(b for k, b in sc.kind_batteries if k == "single_integrator")
    station, u_max = sc.tasks[-1].task.place, [models[1].output_speed_limit] * 2
    assert terms.h[1] == pytest.approx(9.0 - needed(guest, points[1], station, u_max))  # its kind's battery's
    assert terms.h[1] != pytest.approx(9.0 - needed(sc.robots[0].battery, points[1], station, u_max))
    assert terms.charging[1] == 0  # 9 J is short of its way home: it charges
    assert terms.h[2] == np.inf and terms.charging[2] == -1  # g2's kind has no battery: no barrier
