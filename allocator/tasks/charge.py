"""Charge at a station: V = ||p - station||^2 (a go-to-goal at the station), for robots with a battery.

A charge task is where batteries charge (docs/method.md sec. 13): a robot charges while its output
point is within `radius` of the station. The persistification barrier (mrta.allocator.battery) makes a
robot's other top tasks infeasible when its charge runs low, so the search gives it this one; while it
charges it holds it until its battery reaches its `leave` level. Its weight pi_star and T default to 0:
the team does not want robots there, a charging robot is simply not on the team's tasks. Scenario table
(besides id, kind, pi_star, T):

    station = [x, y]    # m, inside the arena
    radius = 0.08       # m: where the battery charges (below the safety radius: one robot at a time)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

from mrta import validate
from mrta.allocator.tasks.base import Evaluator, Values, distance_values, table_number
from mrta.sim.battery import Station
from mrta.sim.dynamics import Arena
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

RADIUS = 0.08  # m


@dataclass(frozen=True)
class Charge:
    """Drive the output point to the station (x, y) and charge there."""

    id: str
    station: tuple[float, ...]  # (x, y) m
    radius: float = RADIUS

    kind: ClassVar[str] = "charge"
    moving: ClassVar[bool] = False
    TABLE_KEYS: ClassVar[frozenset[str]] = frozenset({"station", "radius"})

    def __post_init__(self) -> None:
        g = tuple(float(v) for v in self.station)
        if len(g) != 2 or not all(math.isfinite(v) for v in g) or not (self.radius > 0):
            raise ValueError(f"task {self.id}: station must be 2 finite numbers (m) and radius > 0")
        object.__setattr__(self, "station", g)

    @property
    def place(self) -> Station:
        return Station(self.station[0], self.station[1], self.radius)

    @classmethod
    def evaluator(cls, tasks: Sequence[Charge]) -> Evaluator:
        points = np.array([t.station for t in tasks], dtype=float).reshape(-1, 2)

        def values(p: np.ndarray, t: float | None) -> Values:
            return distance_values(p, points)

        return values

    @classmethod
    def from_table(cls, task_id: str, table: dict[str, Any], where: str, arena: Arena | None = None) -> Charge:
        station = validate.vector(validate.required(table, "station", where), where + "station", 2)
        arena = arena or Arena()
        if not arena.contains(station):
            raise validate.Invalid(
                validate.OUT_OF_RANGE, f"{where}station: {list(station)} is outside the arena {arena.describe()}"
            )
        return cls(task_id, station, table_number(table, "radius", where, RADIUS, positive=True, hi=1.0))

    def marker(self, t: float) -> np.ndarray:
        return np.array(self.station)

    def path(self) -> None:
        return None
