"""`[[robot_grid]]`: a block of robots in a few lines, each expanded into a `[[robots]]` entry before parsing.

    [[robot_grid]]
    kind = "unicycle"           # every robot's kind (required)
    count = 500                 # robots (required, 1 .. MAX_GRID_ROBOTS)
    columns = 20                # robots per row (required, 1 .. count)
    origin = [-4.794, 3.1]      # m: the first robot's x, y (required)
    spacing = [0.512, -0.258]   # m: from one column to the next (x), from one row to the next (y); either sign
    id_prefix = "u"             # ids id_prefix + first, first + 1, ... (default "r", first 1)
    first = 1
    theta = 0.0                 # and s, capabilities, battery: every robot's, as on a [[robots]] entry

Robot k (0 .. count - 1) is at (origin_x + (k % columns) spacing_x, origin_y + (k // columns) spacing_y),
filling rows of `columns`. The grids' robots follow the [[robots]] entries, in order. Every robot is checked
as a [[robots]] entry is (its keys, inside the arena, no two on one spot, no id twice); an error in a grid's
own keys or in a robot it makes names the grid's key (`robot_grid[0].spacing`).
"""

from __future__ import annotations

from typing import Any

from mrta import validate
from mrta.sim.dynamics import Arena
from mrta.sim.robotarium import ROBOT_DIAMETER

MAX_GRID_ROBOTS = 100_000  # a grid's robots at most (a run of that many is already far beyond real time)
_PER_ROBOT = ("theta", "s", "capabilities", "battery")  # passed to each robot's table as they are
_KEYS = {"kind", "count", "columns", "origin", "spacing", "id_prefix", "first", *_PER_ROBOT}


def robot_tables(data: dict, arena: Arena) -> list[tuple[str, dict[str, Any]]]:
    """(where, table) of every robot: the [[robots]] entries (`robots[k].`), then each grid's robots
    (`robot_grid[g].`), validate.Invalid naming the key of a bad grid."""
    out = [(f"robots[{k}].", t) for k, t in enumerate(_array_of_tables(data, "robots"))]
    for g, grid in enumerate(_array_of_tables(data, "robot_grid")):
        out.extend((f"robot_grid[{g}].", t) for t in _expand(grid, f"robot_grid[{g}].", arena))
    return out


def _array_of_tables(data: dict, key: str) -> list:
    v = data.get(key, [])
    if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
        raise validate.Invalid(validate.BAD_FIELD, f"{key}: expected an array of tables ([[{key}]])")
    return v


def _expand(grid: dict, where: str, arena: Arena) -> list[dict[str, Any]]:
    validate.known_keys(grid, _KEYS, where)
    kind = validate.text(validate.required(grid, "kind", where), where + "kind")
    count = int(validate.number(validate.required(grid, "count", where), where + "count", integer=True, lo=1))
    if count > MAX_GRID_ROBOTS:
        raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}count: must be <= {MAX_GRID_ROBOTS}, got {count}")
    columns = validate.number(validate.required(grid, "columns", where), where + "columns", integer=True, lo=1)
    columns = int(columns)
    if columns > count:
        raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}columns: must be <= count ({count}), got {columns}")
    ox, oy = validate.vector(validate.required(grid, "origin", where), where + "origin", 2, lo=-1e3, hi=1e3)
    dx, dy = validate.vector(validate.required(grid, "spacing", where), where + "spacing", 2, lo=-1e3, hi=1e3)
    rows = -(-count // columns)
    for axis, step, used in ((0, dx, columns > 1), (1, dy, rows > 1)):
        if used and abs(step) < ROBOT_DIAMETER:  # else two of its robots on one spot
            raise validate.Invalid(
                validate.OUT_OF_RANGE,
                f"{where}spacing[{axis}]: |{step:g}| m puts robots closer than {ROBOT_DIAMETER} m",
            )
    prefix = validate.identifier(grid.get("id_prefix", "r"), where + "id_prefix")
    first = int(validate.number(grid.get("first", 1), where + "first", integer=True, lo=0, hi=10**9))
    if not validate.ID_RE.fullmatch(f"{prefix}{first + count - 1}"):
        raise validate.Invalid(validate.BAD_ID, f"{where}id_prefix: ids {prefix}{first}.. are too long")

    def at(c: int, r: int) -> tuple[float, float]:  # rounded: 0.1 + 2 * 0.2 is 0.5, not 0.5000000000000001
        return round(ox + c * dx, 9), round(oy + r * dy, 9)

    # its first row spans its x, its first column its y: these three inside the arena, every robot is
    for c, r in ((0, 0), (columns - 1, 0), (0, rows - 1)):
        x, y = at(c, r)
        if not arena.contains((x, y), margin=ROBOT_DIAMETER / 2):
            key = "origin" if (c, r) == (0, 0) else "spacing"
            raise validate.Invalid(
                validate.OUT_OF_RANGE, f"{where}{key}: a robot of the grid at ({x:g}, {y:g}) is outside the arena"
            )
    shared = {k: grid[k] for k in _PER_ROBOT if k in grid}
    out = []
    for k in range(count):
        x, y = at(k % columns, k // columns)
        out.append({"id": f"{prefix}{first + k}", "kind": kind, "x": x, "y": y, **shared})
    return out
