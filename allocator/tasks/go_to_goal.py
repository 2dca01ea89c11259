"""Go to a fixed goal point: V = ||p - goal||^2, h = -V, dh/dt = 0 (the paper's experiments).

Scenario table (besides id, kind, pi_star, T):

    goal = [x, y]   # m, inside the arena
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from mrta import validate
from mrta.allocator.tasks.base import Evaluator, Values, distance_values
from mrta.sim.dynamics import Arena
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


@dataclass(frozen=True)
class GoToGoal:
    """Drive the output point to `goal` (m) and stay there."""

    id: str
    goal: tuple[float, ...]  # (x, y)

    kind: ClassVar[str] = "go_to_goal"
    moving: ClassVar[bool] = False
    TABLE_KEYS: ClassVar[frozenset[str]] = frozenset({"goal"})

    def __post_init__(self) -> None:
        try:
            g = tuple(float(v) for v in self.goal)
        except (TypeError, ValueError):
            g = ()
        if len(g) != 2 or not all(math.isfinite(v) for v in g):
            raise ValueError(f"task {self.id}: goal must be 2 finite numbers (m), got {self.goal!r}")
        object.__setattr__(self, "goal", g)

    @classmethod
    def evaluator(cls, tasks: Sequence[GoToGoal]) -> Evaluator:
        goals = np.array([t.goal for t in tasks], dtype=float).reshape(-1, 2)

        def values(p: np.ndarray, t: float | None) -> Values:
            return distance_values(p, goals)

        return values

    @classmethod
    def from_table(cls, task_id: str, table: dict[str, Any], where: str, arena: Arena | None = None) -> GoToGoal:
        goal = validate.vector(validate.required(table, "goal", where), where + "goal", 2)  # [x, y] m
        arena = arena or Arena()
        if not arena.contains(goal):
            raise validate.Invalid(
                validate.OUT_OF_RANGE, f"{where}goal: {list(goal)} is outside the arena {arena.describe()}"
            )
        return cls(task_id, goal)

    def marker(self, t: float) -> np.ndarray:
        return np.array(self.goal)

    def path(self) -> None:
        return None


def go_to_goal_tasks(goals: ArrayLike, ids: Sequence[str] | None = None) -> list[GoToGoal]:
    """One GoToGoal per row of `goals` (M, 2), named `ids` or t1 ... tM."""
    goals = np.asarray(goals, dtype=float).reshape(-1, 2)
    ids = list(ids) if ids is not None else [f"t{m + 1}" for m in range(len(goals))]
    if len(ids) != len(goals):
        raise ValueError(f"{len(goals)} goals but {len(ids)} ids")
    return [GoToGoal(tid, tuple(g)) for tid, g in zip(ids, goals)]
