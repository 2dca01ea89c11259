"""A scenario's team checked, and its needs (docs/method.md sec. 12): robots' capabilities (their own,
[capabilities] per robot kind or id), [team] allow_idle, park positions (their own, [park] per robot kind or
id), and the check that some allocation meets the tasks' head counts and requirements."""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import replace

from mrta import validate
from mrta.allocator.features import feature_map
from mrta.config.files import ScenarioError
from mrta.sim.dynamics import Arena
from mrta.sim.kinds import ROBOT_KINDS
from mrta.sim.robotarium import ROBOT_DIAMETER


def robot_capabilities(table: dict, where: str) -> tuple:
    """A [[robots]] entry's own capabilities, ((feature, amount), ...) sorted."""
    return tuple(sorted(feature_map(table.get("capabilities", {}), f"{where}capabilities").items()))


def kind_capabilities(table: dict) -> tuple:
    """The [capabilities] tables of robot kinds, ((kind, ((feature, amount), ...)), ...): a guest's."""
    return tuple(
        (k, tuple(sorted(feature_map(v, f"capabilities.{k}").items()))) for k, v in table.items() if k in ROBOT_KINDS
    )


def with_capabilities(robots: list, table: dict) -> list:
    """[capabilities]: a table per robot kind or robot id ({ camera = 1.0 }); a robot's own capabilities
    come over its kind's, a robot id's table over both."""
    kinds = {k: feature_map(v, f"capabilities.{k}") for k, v in table.items()}
    ids = {r.id for r in robots}
    for k in kinds:
        if k not in ROBOT_KINDS and k not in ids:
            raise ScenarioError(f"capabilities.{k}: not a robot kind ({', '.join(ROBOT_KINDS)}) nor a robot id")
    return [
        replace(
            r,
            capabilities=tuple(
                sorted({**kinds.get(r.kind, {}), **dict(r.capabilities), **kinds.get(r.id, {})}.items())
            ),
        )
        for r in robots
    ]


def parse_idle(team: dict) -> bool:
    idle = team.get("allow_idle", False)
    if not isinstance(idle, bool):
        raise ScenarioError(f"team.allow_idle: must be true or false, got {idle!r}")
    return idle


def check_team_needs(robots: list, tasks: list, allow_idle: bool) -> None:
    """Head counts and requirements some allocation of the robots meets: else the error names the task."""
    if not (
        allow_idle or any(r.capabilities for r in robots) or any(t.n_min or t.n_max >= 0 or t.requires for t in tasks)
    ):
        return
    from mrta.allocator.needs import check_needs, needs_from_maps  # numpy: only a scenario with needs

    N = len(robots)
    needs = needs_from_maps(
        [dict(r.capabilities) for r in robots],
        [dict(t.requires) for t in tasks],
        [t.n_min for t in tasks],
        [t.n_max if t.n_max >= 0 else N for t in tasks],
        allow_idle,
        names=tuple(t.id for t in tasks),
    )
    reason = check_needs(needs)
    if reason:
        where = next((f"tasks[{m}]" for m, t in enumerate(tasks) if f"task {t.id!r}" in reason), "tasks")
        raise ScenarioError(f"{where}: {reason}")


def _first_close_pair(robots: list) -> tuple[int, int] | None:
    """(b, a), b < a, of the first robot a (then first b) closer than a diameter to an earlier one, or None.
    Robots bucketed in cells of two diameters (wider than needed: no rounding of x / cell can hide a close pair):
    only the 3 x 3 cells around one can hold a close robot, so a team of thousands is checked in linear time."""
    cells: dict = {}
    size = 2 * ROBOT_DIAMETER
    for a, r in enumerate(robots):
        cx, cy = math.floor(r.x / size), math.floor(r.y / size)
        near = [
            b
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for b in cells.get((cx + dx, cy + dy), ())
            if math.hypot(r.x - robots[b].x, r.y - robots[b].y) < ROBOT_DIAMETER
        ]
        if near:
            return min(near), a
        cells.setdefault((cx, cy), []).append(a)
    return None


def check_team(robots: list, tasks: list, team: dict) -> bool:
    """No two robots on one spot, no id used twice, every task doable by some robot, and the needs meetable
    (`check_team_needs`); returns [team] allow_idle."""
    allow_idle = parse_idle(team)
    pair = _first_close_pair(robots)
    if pair is not None:
        b, a = pair
        raise ScenarioError(
            f"robots[{a}].x: robots {robots[b].id} and {robots[a].id} are on one spot (closer than {ROBOT_DIAMETER} m)"
        )
    for name, ids in (("robots", [r.id for r in robots]), ("tasks", [t.id for t in tasks])):
        dup = sorted(i for i, n in Counter(ids).items() if n > 1)
        if dup:
            raise ScenarioError(f"{name}: id {dup[0]!r} is used twice")
    for m, t in enumerate(tasks):
        if all(r.s[m] == 0.0 for r in robots):
            raise ScenarioError(f"tasks[{m}]: no robot can ever do task {t.id!r} (every robot's s for it is 0)")
    check_team_needs(robots, tasks, allow_idle)
    return allow_idle


def _park(value: object, where: str, arena: Arena) -> tuple:
    spot = validate.vector(value, where, 2)  # [x, y] m
    if not arena.contains(spot, margin=ROBOT_DIAMETER / 2):
        raise ScenarioError(f"{where}: {list(spot)} is outside the arena {arena.describe()}")
    return tuple(spot)


def with_parks(data: dict, tables: list, robots: list, arena: Arena, team: dict) -> tuple[list, tuple]:
    """Park positions (docs/method.md sec. 12.3): a robot table's `park = [x, y]` (tables: (where, table) per
    robot, `grid.robot_tables`) over a [park] table per robot id or kind (an id's over its kind's), each
    inside the arena; only with team.allow_idle (an idle robot drives there, one that cannot never would).
    Returns the robots with their parks and ((kind, (x, y)), ...), the kinds' parks (a guest's)."""
    table = data.get("park", {})
    if not isinstance(table, dict):
        raise ScenarioError("park: a table of [x, y] per robot kind or robot id expected")
    ids = {r.id for r in robots}
    shared = {}
    for k, v in table.items():
        if k not in ROBOT_KINDS and k not in ids:
            raise ScenarioError(f"park.{k}: not a robot kind ({', '.join(ROBOT_KINDS)}) nor a robot id")
        shared[k] = _park(v, f"park.{k}", arena)
    out = []
    for r, (where, t) in zip(robots, tables):
        own = _park(t["park"], f"{where}park", arena) if "park" in t else None
        out.append(replace(r, park=own or shared.get(r.id) or shared.get(r.kind) or ()))
    if any(r.park for r in out) and not parse_idle(team):
        where = next((f"{w}park" for w, t in tables if "park" in t), "park")
        raise ScenarioError(f"{where}: a park position needs team.allow_idle = true (only an idle robot parks)")
    return out, tuple((k, v) for k, v in shared.items() if k in ROBOT_KINDS and parse_idle(team))
