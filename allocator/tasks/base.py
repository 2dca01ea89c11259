"""What every task kind provides (the `Task` protocol), and the distance energy the point tasks share.

A task is an energy V(p, t) >= 0 on a robot's output point p (and time); its
CBF is h = -V (docs/method.md sec. 3). The rows the MIQP needs are
built generically from h, grad_p h and dh/dt (allocator/rows.py), the gradient
with respect to the full state by the chain rule through the robot kind's
output Jacobian: grad_x h = grad_p h dp/dx. So a task kind declares only
functions of (p, t), and works for every robot kind.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Protocol, runtime_checkable

from mrta import validate
from mrta.sim.dynamics import Arena
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

# (h, grad_p h, dh/dt): (K,), (K, 2), (K,) at one point (N points: (N, K), (N, K, 2), (N, K))
Values = tuple["np.ndarray", "np.ndarray", "np.ndarray"]
# (p (2,), t) -> Values for the K tasks of one kind, in their order (t: s, None for tasks that do not move).
Evaluator = Callable[["np.ndarray", Any], Values]


@runtime_checkable
class Task(Protocol):
    """One task of a kind; frozen and hashable. Class-level declarations:

    kind: the registry name (scenario `kind = "..."`); moving: whether h depends
    on t (then every evaluation needs the step's time); TABLE_KEYS: the keys its
    scenario table takes besides the common id, kind, pi_star and T.
    """

    @property
    def id(self) -> str:
        """The task's name (frozen dataclasses: read-only)."""
        ...

    kind: ClassVar[str]
    moving: ClassVar[bool]
    TABLE_KEYS: ClassVar[frozenset[str]]

    @classmethod
    def evaluator(cls, tasks: Sequence[Any]) -> Evaluator:  # Any: each kind takes its own tasks
        """One vectorised function for these tasks (all of this kind), built once per task set."""
        ...

    @classmethod
    def from_table(cls, task_id: str, table: dict[str, Any], where: str, arena: Arena | None = None) -> Task:
        """The task from its scenario table (a dict of the TOML's [[tasks]] entry), inside `arena` (default: the
        Robotarium's); ValueError "<where><key>: why"."""
        ...

    def marker(self, t: float) -> np.ndarray | None:
        """The point to draw for the task at time t (its goal), or None."""
        ...

    def path(self) -> np.ndarray | None:
        """A static curve (K, 2) to draw (a moving goal's closed path), or None."""
        ...


def distance_values(p: np.ndarray, targets: np.ndarray, target_velocities: np.ndarray | None = None) -> Values:
    """h = -||p - g||^2, grad_p h = -2 (p - g) and dh/dt = 2 (p - g)^T g' for every target g (rows of `targets`).

    p: one point (2,) -> h (K,), grad_p (K, 2), dh/dt (K,); or N points (N, 2) -> (N, K), (N, K, 2), (N, K)
    (the same values, point by point). dh/dt is the partial derivative in t at fixed p:
    d/dt [-(p - g)^T (p - g)] = -2 (p - g)^T (-g'). A static target has g' = 0 and dh/dt = 0.
    """
    diff = p[..., None, :] - targets  # (K, 2) or (N, K, 2)
    h = -np.sum(diff**2, axis=-1)
    grad_p = -2.0 * diff
    if target_velocities is None:
        return h, grad_p, np.zeros(h.shape)
    return h, grad_p, 2.0 * np.sum(diff * target_velocities, axis=-1)


def table_number(table: dict[str, Any], key: str, where: str, default: float | None = None, **bounds: Any) -> float:
    """table[key] checked by mrta.validate.number(**bounds), `default` when absent (None: required)."""
    if key not in table and default is not None:
        return default
    return validate.number(validate.required(table, key, where), where + key, **bounds)
