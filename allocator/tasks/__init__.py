"""The task kinds: `TASK_KINDS` maps a kind's name to its task class, and `TaskSet` evaluates a team's tasks.

A task kind is one module here (a frozen dataclass implementing
`mrta.allocator.tasks.base.Task`: its energy, gradient and time derivative through
`evaluator`, its scenario table through `from_table`, what to draw through
`marker` and `path`) plus one line below. Rows, the specialization law, the
trace, the scenario parser, plots and the Rerun view read them from here.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, cast

from mrta.allocator.tasks.base import Task, Values, distance_values
from mrta.allocator.tasks.charge import Charge
from mrta.allocator.tasks.go_to_goal import GoToGoal, go_to_goal_tasks
from mrta.allocator.tasks.track import Track
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

TASK_KINDS: dict[str, type[Task]] = {cls.kind: cls for cls in (GoToGoal, Track, Charge)}


def task_kind(name: str) -> type:
    """The task class of kind `name`; ValueError naming the known kinds otherwise."""
    try:
        return TASK_KINDS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task kind {name!r}; expected one of {', '.join(sorted(TASK_KINDS))}") from None


class TaskSet:
    """A team's tasks in order (index m = column m of every row), each kind evaluated in one vectorised call."""

    def __init__(self, tasks: Iterable[Task]):
        self.tasks = tuple(tasks)
        self.ids = tuple(t.id for t in self.tasks)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f"task ids must be unique, got {list(self.ids)}")
        order: dict[type[Task], list[int]] = {}
        for m, task in enumerate(self.tasks):
            order.setdefault(type(task), []).append(m)
        self._groups = [(np.array(idx), cls.evaluator([self.tasks[m] for m in idx])) for cls, idx in order.items()]
        self.moving = any(t.moving for t in self.tasks)

    def __len__(self) -> int:
        return len(self.tasks)

    def __iter__(self) -> Iterator[Task]:
        return iter(self.tasks)

    def __getitem__(self, m: int) -> Task:
        return self.tasks[m]

    def __repr__(self) -> str:
        return f"TaskSet({list(self.tasks)!r})"

    def values(self, p: np.ndarray, t: float | None = None) -> Values:
        """(h (M,), grad_p h (M, 2), dh/dt (M,)) at output point p and time t (s; needed when a task moves).

        p (N, 2), N robots' points at once: (N, M), (N, M, 2), (N, M), each robot's the same as alone.
        """
        if t is None and self.moving:
            raise ValueError("a moving task needs the time t of the step")
        if len(self._groups) == 1:
            return self._groups[0][1](p, t)
        lead = np.shape(p)[:-1]
        M = len(self.tasks)
        h, grad_p, dh_dt = np.empty(lead + (M,)), np.empty(lead + (M, 2)), np.empty(lead + (M,))
        for idx, values in self._groups:
            h[..., idx], grad_p[..., idx, :], dh_dt[..., idx] = values(p, t)
        return h, grad_p, dh_dt

    def energies(self, p: np.ndarray, t: float | None = None) -> np.ndarray:
        """V_m = -h_m of every task at output point p and time t."""
        v: np.ndarray = -self.values(p, t)[0]
        return v

    def marker_points(self, t: float) -> np.ndarray:
        """(M, 2): where each task is drawn at time t (its goal there), NaN for a task without a point."""
        out = np.full((len(self.tasks), 2), np.nan)
        for m, task in enumerate(self.tasks):
            mark = task.marker(t)
            if mark is not None:
                out[m] = mark
        return out


def as_task_set(tasks: TaskSet | Sequence[Task] | ArrayLike) -> TaskSet:
    """A TaskSet from a TaskSet, a sequence of tasks, or go-to-goal goals (M, 2) (named t1 ... tM)."""
    if isinstance(tasks, TaskSet):
        return tasks
    if isinstance(tasks, np.ndarray):
        return TaskSet(go_to_goal_tasks(tasks))
    items = cast("Sequence[Any]", tasks)  # tasks, or goal points
    if len(items) and not isinstance(items[0], Task):
        return TaskSet(go_to_goal_tasks(items))
    return TaskSet(items)


__all__ = [
    "TASK_KINDS",
    "Charge",
    "GoToGoal",
    "Task",
    "TaskSet",
    "Track",
    "as_task_set",
    "distance_values",
    "go_to_goal_tasks",
    "task_kind",
]
