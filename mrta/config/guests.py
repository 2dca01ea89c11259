"""Robots beyond the scenario list (docs/missions.md sec. 4): a team that is open lets a robot the scenario does not
name join while it runs. The robot's own process reads the scenario with itself added (`with_guest`), so its body,
its safety filter and its checks are those of any robot; the allocator admits it from its announcements
(allocator/node/inbox.py), bounded by MAX_GUESTS and a join budget."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from mrta import validate
from mrta.config.files import ScenarioError
from mrta.sim.kinds import ROBOT_KINDS
from mrta.sim.robotarium import ROBOT_DIAMETER

MAX_GUESTS = 64  # robots beyond the scenario's that one allocator run admits at most (a robot back again is one)
JOIN_RATE, JOIN_BURST = 2.0, 8.0  # admissions per second after a burst: a flood of new ids is dropped, counted


def parse_team(team: dict) -> bool:
    """A scenario's [team] table: `open` (true: robots not in the scenario may join while the team runs)."""
    validate.known_keys(team, {"open"}, "team.")
    is_open = team.get("open", False)
    if not isinstance(is_open, bool):
        raise ScenarioError(f"team.open: must be true or false, got {is_open!r}")
    return is_open


def with_guest(scenario: Any, rid: str, kind: str, pose: list) -> Any:
    """The scenario with robot `rid` of `kind` added at `pose` (x, y[, theta]), checked as a [[robots]] entry is:
    ScenarioError naming the flag when the id is taken or invalid, the kind unknown or the pose outside the arena
    (the others have moved since they started: the safety filters keep them apart)."""
    try:
        validate.identifier(rid, "--id")
    except validate.Invalid as exc:
        raise ScenarioError(str(exc)) from None
    if rid in scenario.robot_ids:
        raise ScenarioError(f"--id: {rid!r} is a robot of scenario {scenario.name} already")
    if kind not in ROBOT_KINDS:
        raise ScenarioError(f"--kind: {kind!r} is not one of {', '.join(ROBOT_KINDS)}")
    if len(pose) not in (2, 3) or not all(math.isfinite(v) and abs(v) <= 1e3 for v in pose):
        raise ScenarioError(f"--pose: expected X,Y or X,Y,THETA (finite, m and rad), got {pose}")
    x, y, theta = (list(pose) + [0.0])[:3]
    if not scenario.arena.contains((x, y), margin=ROBOT_DIAMETER / 2):
        raise ScenarioError(f"--pose: ({x}, {y}) is outside the arena")
    # a RobotSpec made from the first's (the scenario module imports this one: no import of it here), with its
    # kind's capabilities, battery and park, never the first robot's own
    caps = dict(scenario.kind_capabilities).get(kind, ())
    battery, park = dict(scenario.kind_batteries).get(kind), dict(scenario.kind_parks).get(kind, ())
    guest = replace(scenario.robots[0], id=rid, kind=kind, x=x, y=y, theta=theta, s=(), capabilities=caps)
    guest = replace(guest, battery=battery, park=park)
    if battery is not None:
        from mrta.config.batteries import check_start, stations

        try:
            check_start(battery, guest, stations(scenario), "")
        except validate.Invalid as exc:
            raise ScenarioError(f"--pose: ({x}, {y}) with its kind's battery: {exc}") from None
    return replace(scenario, robots=scenario.robots + (guest,))
