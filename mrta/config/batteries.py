"""A scenario's batteries: `battery = { ... }` on a robot, and a top-level `[battery]` table every robot
with a battery starts from (docs/method.md sec. 13; the keys: mrta.sim.battery.KEYS).

A robot has a battery when it has its own `battery` table or the scenario has a `[battery]` table with
`robots = "all"`. Each is checked at load: a battery needs a station (a `charge` task) it can reach from
the robot's start with its `start` charge, so a file whose robot would run out before any plan could
save it is refused, naming the key.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from mrta import validate
from mrta.allocator.battery import check_reachable
from mrta.sim.battery import KEYS, Battery
from mrta.sim.kinds import ROBOT_KINDS


def batteries(scenario: Any) -> list:
    """Each robot's Battery of a mrta.config Scenario, None for a robot without one."""
    return [r.battery for r in scenario.robots]


def stations(scenario: Any) -> list:
    """The stations (mrta.sim.battery.Station) of a Scenario's charge tasks, in task order."""
    return [t.task.place for t in scenario.tasks if t.kind == "charge"]


def attach_batteries(data: dict, robot_tables: list, robots: list, tasks: list) -> list:
    """The RobotSpecs with their batteries (None where a robot has none); validate.Invalid naming the key.
    robot_tables: each robot's (where, table), mrta.config.grid.robot_tables."""
    team = data.get("battery", {})
    if not isinstance(team, dict):
        raise validate.Invalid(validate.BAD_FIELD, "battery: expected a table ([battery])")
    every = team.get("robots", "")
    if every not in ("", "all"):
        raise validate.Invalid(validate.OUT_OF_RANGE, 'battery.robots: expected "all" (or leave it out)')
    base = {k: v for k, v in team.items() if k != "robots"}
    if base:
        validate.known_keys(base, set(KEYS), "battery.")
    stations = [t.task.place for t in tasks if t.kind == "charge"]
    out = []
    for (at, table), spec in zip(robot_tables, robots):  # (where, table): mrta.config.grid.robot_tables
        where = f"{at}battery."
        own = table.get("battery")
        if own is None and every != "all":
            out.append(spec)
            continue
        battery = Battery.from_table({} if own is None else own, where if own is not None else "battery.", base)
        model = ROBOT_KINDS[spec.kind]()
        start = model.point(ROBOT_KINDS[spec.kind].pose_state(spec.x, spec.y, spec.theta))
        try:
            check_reachable(battery, start, stations, [model.output_speed_limit] * 2, at)
        except ValueError as exc:
            raise validate.Invalid(validate.OUT_OF_RANGE, str(exc)) from None
        out.append(replace(spec, battery=battery))
    return out
