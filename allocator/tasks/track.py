"""Follow a moving goal g(t): V = ||p - g(t)||^2, h = -V, with the feed-forward dh/dt = 2 (p - g)^T g'(t).

The row asks the robot to move with the goal and, on top, to close the gap at the static rate; the
tracking error then settles to at most sqrt(delta_max / (kappa k)) while the robot can produce
|g'| + k |p - g| / 2 (docs/method.md sec. 3). Two goal paths (scenario table, besides id, kind, pi_star, T):

    centre = [x, y], radius = 0.4, period = 60.0       # a circle: m, m, s per lap
    phase = 0.0, direction = "ccw"                     # rad at t = 0 (0: the +x side); "ccw" | "cw"
    waypoints = [[x, y], ...], speed = 0.05            # or a closed loop: m (at least 2), m/s
    offset = 0.0                                       # m along the loop at t = 0 (0: the first waypoint)

The goal's speed is at most TRACK_SPEED_MAX (half the robots' output speed limit), so a robot can both
keep up and close a gap; the path stays in the arena.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from mrta import validate
from mrta.allocator.tasks.base import Evaluator, Values, distance_values, table_number
from mrta.sim.dynamics import Arena
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it
from mrta.sim.robotarium import OUTPUT_SPEED_MAX

TRACK_SPEED_MAX = 0.5 * OUTPUT_SPEED_MAX  # m/s: the rest of the robot's speed closes the gap
CIRCLE_KEYS = frozenset({"centre", "radius", "period", "phase", "direction"})
LOOP_KEYS = frozenset({"waypoints", "speed", "offset"})
PATH_SAMPLES = 180  # points of a drawn circle


@dataclass(frozen=True)
class Circle:
    """g(t) = centre + radius [cos phi, sin phi], phi = phase +- 2 pi t / period (+ for ccw)."""

    centre: tuple[float, ...]  # (x, y)
    radius: float
    period: float
    phase: float = 0.0
    direction: str = "ccw"

    @property
    def speed(self) -> float:
        return 2.0 * math.pi * self.radius / self.period

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(g (2,), g' (2,)) at time t."""
        rate = (2.0 * math.pi / self.period) * (1.0 if self.direction == "ccw" else -1.0)
        phi = self.phase + rate * t
        c, s = math.cos(phi), math.sin(phi)
        return (
            np.array([self.centre[0] + self.radius * c, self.centre[1] + self.radius * s]),
            np.array([-self.radius * rate * s, self.radius * rate * c]),
        )

    def points(self) -> np.ndarray:
        phi = np.linspace(0.0, 2.0 * math.pi, PATH_SAMPLES + 1)
        return np.column_stack([self.centre[0] + self.radius * np.cos(phi), self.centre[1] + self.radius * np.sin(phi)])


@dataclass(frozen=True)
class Loop:
    """g(t) moves at `speed` along the closed polyline through `waypoints`, starting `offset` m along it."""

    waypoints: tuple[tuple[float, ...], ...]  # ((x, y), ...)
    speed: float
    offset: float = 0.0

    if TYPE_CHECKING:  # per instance, set by __post_init__ (frozen: object.__setattr__); ClassVar: not fields
        _start: ClassVar[np.ndarray]
        _unit: ClassVar[np.ndarray]
        _cum: ClassVar[np.ndarray]

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=float)
        seg = np.roll(w, -1, axis=0) - w
        length = np.linalg.norm(seg, axis=1)
        object.__setattr__(self, "_start", w)
        object.__setattr__(self, "_unit", seg / length[:, None])
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(length)]))

    @property
    def length(self) -> float:
        return float(self._cum[-1])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(g (2,), g' (2,)) at time t; g' jumps at the corners (h stays continuous)."""
        sigma = (self.offset + self.speed * t) % self.length
        k = min(int(np.searchsorted(self._cum, sigma, side="right")) - 1, len(self._start) - 1)
        return self._start[k] + (sigma - self._cum[k]) * self._unit[k], self.speed * self._unit[k]

    def points(self) -> np.ndarray:
        return np.vstack([self._start, self._start[:1]])


@dataclass(frozen=True)
class Track:
    """Keep the output point on a goal that moves along `route` (a Circle or a Loop)."""

    id: str
    route: Circle | Loop

    kind: ClassVar[str] = "track"
    moving: ClassVar[bool] = True
    TABLE_KEYS: ClassVar[frozenset[str]] = CIRCLE_KEYS | LOOP_KEYS

    def goal(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(g (2,), g' (2,)) at time t (s)."""
        return self.route.at(t)

    @classmethod
    def evaluator(cls, tasks: Sequence[Track]) -> Evaluator:
        routes = [task.route for task in tasks]
        last: dict[str, Any] = {}  # the goals at the last time asked for: every robot of a step asks for the same t

        def values(p: np.ndarray, t: float) -> Values:
            if last.get("t") != t:
                at = [route.at(t) for route in routes]
                last.update(t=t, g=np.array([g for g, _ in at]), v=np.array([v for _, v in at]))
            return distance_values(p, last["g"], last["v"])

        return values

    @classmethod
    def from_table(cls, task_id: str, table: dict[str, Any], where: str, arena: Arena | None = None) -> Track:
        circle, loop = CIRCLE_KEYS & set(table), LOOP_KEYS & set(table)
        if circle and loop:
            raise validate.Invalid(
                validate.EXTRA_FIELD,
                f"{where}{sorted(loop)[0]}: a track is a circle "
                f"({', '.join(sorted(CIRCLE_KEYS))}) or a loop ({', '.join(sorted(LOOP_KEYS))}), "
                "not both",
            )
        if not circle and not loop:
            raise validate.Invalid(
                validate.MISSING_FIELD,
                f"{where}centre: missing (a circle: centre, radius, period; or a loop: waypoints, speed)",
            )
        route = _circle(table, where) if circle else _loop(table, where)
        speed = route.speed
        if speed > TRACK_SPEED_MAX:
            key = "period" if circle else "speed"
            raise validate.Invalid(
                validate.OUT_OF_RANGE,
                f"{where}{key}: the goal moves at {speed:.3g} m/s, at most "
                f"{TRACK_SPEED_MAX:g} m/s lets a robot ({OUTPUT_SPEED_MAX:g} m/s) keep up",
            )
        arena = arena or Arena()
        if not all(arena.contains(q) for q in route.points()):
            key = "radius" if circle else "waypoints"
            raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}{key}: the path leaves the arena {arena.describe()}")
        return cls(task_id, route)

    def marker(self, t: float) -> np.ndarray:
        g: np.ndarray = self.route.at(t)[0]
        return g

    def path(self) -> np.ndarray:
        return self.route.points()


def _circle(table: dict[str, Any], where: str) -> Circle:
    centre = validate.vector(validate.required(table, "centre", where), where + "centre", 2)
    return Circle(
        centre,
        table_number(table, "radius", where, positive=True),
        table_number(table, "period", where, positive=True, hi=1e6),  # s
        table_number(table, "phase", where, 0.0, lo=-1e3, hi=1e3),  # rad
        validate.choice(table.get("direction", "ccw"), where + "direction", ("ccw", "cw")),
    )


def _loop(table: dict[str, Any], where: str) -> Loop:
    points = validate.array(validate.required(table, "waypoints", where), where + "waypoints", max_items=1024)
    if len(points) < 2:
        raise validate.Invalid(
            validate.BAD_SHAPE, f"{where}waypoints: a loop needs at least 2 points, got {len(points)}"
        )
    w = tuple(validate.vector(q, f"{where}waypoints[{k}]", 2) for k, q in enumerate(points))
    for k in range(len(w)):
        if w[k] == w[(k + 1) % len(w)]:
            raise validate.Invalid(
                validate.OUT_OF_RANGE,
                f"{where}waypoints[{(k + 1) % len(w)}]: the same point as "
                f"waypoints[{k}] (every leg of the loop needs a length)",
            )
    return Loop(
        w,
        table_number(table, "speed", where, positive=True, hi=100.0),
        table_number(table, "offset", where, 0.0, nonneg=True),
    )
