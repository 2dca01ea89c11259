"""A scenario's batteries: `battery = { ... }` on a robot, a top-level `[battery]` table every robot
with a battery starts from, and `[battery.<kind>]` tables per robot kind over it (docs/method.md sec. 13;
the keys: mrta.sim.battery.KEYS).

A robot has a battery when it has its own `battery` table, its kind has a `[battery.<kind>]` table, or the
scenario has a `[battery]` table with `robots = "all"`. Each is checked at load: a battery needs a station (a `charge` task) it can reach from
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


def _kind_tables(team: dict) -> dict:
    """[battery.<kind>] sub-tables: {kind: its keys}; validate.Invalid naming a sub-table that is no robot kind."""
    kinds = {k: v for k, v in team.items() if isinstance(v, dict)}
    for k, v in kinds.items():
        if k not in ROBOT_KINDS:
            raise validate.Invalid(
                validate.BAD_FIELD, f"battery.{k}: not a robot kind ({', '.join(ROBOT_KINDS)}) nor a battery key"
            )
        validate.known_keys(v, set(KEYS), f"battery.{k}.")
    return kinds


def _team_tables(data: dict) -> tuple[str, dict, dict]:
    """[battery]'s `robots`, its own keys and its [battery.<kind>] tables; validate.Invalid naming the key."""
    team = data.get("battery", {})
    if not isinstance(team, dict):
        raise validate.Invalid(validate.BAD_FIELD, "battery: expected a table ([battery])")
    every = team.get("robots", "")
    if every not in ("", "all"):
        raise validate.Invalid(validate.OUT_OF_RANGE, 'battery.robots: expected "all" (or leave it out)')
    kinds = _kind_tables(team)
    base = {k: v for k, v in team.items() if k != "robots" and k not in kinds}
    if base:
        validate.known_keys(base, set(KEYS), "battery.")
    return every, base, kinds


def kind_batteries(data: dict) -> tuple:
    """((kind, Battery), ...): the battery a robot of each kind has by the file alone (its kind's table over
    [battery]'s, or [battery]'s with robots = "all"), kinds without one left out: a guest's (mrta/config/guests.py)."""
    every, base, kinds = _team_tables(data)
    return tuple(
        (k, Battery.from_table({}, f"battery.{k}." if k in kinds else "battery.", {**base, **kinds.get(k, {})}))
        for k in ROBOT_KINDS
        if k in kinds or every == "all"
    )


def attach_batteries(data: dict, robot_tables: list, robots: list, tasks: list) -> list:
    """The RobotSpecs with their batteries (None where a robot has none); validate.Invalid naming the key.
    robot_tables: each robot's (where, table), mrta.config.grid.robot_tables.

    A robot's battery: the [battery] table's keys, then its kind's [battery.<kind>] table's, then its own
    `battery = { ... }`'s, each over the one before; a robot has one when it has its own table, its kind has
    one, or [battery] says robots = "all"."""
    kind_batteries(data)  # each [battery] and [battery.<kind>] key checked first, named where it is written
    every, base, kinds = _team_tables(data)
    stations = [t.task.place for t in tasks if t.kind == "charge"]
    out = []
    for (at, table), spec in zip(robot_tables, robots):  # (where, table): mrta.config.grid.robot_tables
        where = f"{at}battery."
        own, kind = table.get("battery"), kinds.get(spec.kind)
        if own is None and kind is None and every != "all":
            out.append(spec)
            continue
        if own is None:
            where = f"battery.{spec.kind}." if kind is not None else "battery."
        battery = Battery.from_table({} if own is None else own, where, {**base, **(kind or {})})
        check_start(battery, spec, stations, at)
        out.append(replace(spec, battery=battery))
    return out


def check_start(battery: Battery, spec: Any, stations: list, where: str) -> None:
    """validate.Invalid "<where>battery.start: ..." when the robot of RobotSpec `spec` cannot reach a station."""
    model = ROBOT_KINDS[spec.kind]()
    start = model.point(ROBOT_KINDS[spec.kind].pose_state(spec.x, spec.y, spec.theta))
    try:
        check_reachable(battery, start, stations, [model.output_speed_limit] * 2, where)
    except ValueError as exc:
        raise validate.Invalid(validate.OUT_OF_RANGE, str(exc)) from None
