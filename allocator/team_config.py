"""The allocator's configuration: the tasks it starts with and the method's constants (one home: the cores')."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mrta.allocator.problem import Params
from mrta.allocator.rows import Gamma
from mrta.allocator.specialization import BETA
from mrta.allocator.tasks import TaskSet, as_task_set, go_to_goal_tasks
from mrta.sim.robotarium import DT

MODES = ("robust", "baseline")


def _float_array(value: ArrayLike, shape: tuple[int, ...], name: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite array of shape {shape}, got {np.shape(value)}")
    return a


@dataclass(frozen=True)
class TeamConfig:
    """The tasks and the method's constants: everything the allocator needs besides the robots.

    Every constant defaults to the value the shipped scenarios use (one home:
    `Params`, `Gamma`, `mrta.allocator.specialization.BETA`, `mrta.sim.robotarium.DT`).
    `TeamConfig.go_to_goal(goals)` builds one from goal points alone.

    Attributes
    ----------
    tasks : TaskSet
        The M tasks, of any kinds in `mrta.allocator.tasks.TASK_KINDS` (go-to-goal,
        track, ...); anything `mrta.allocator.tasks.as_task_set` takes is accepted:
        a TaskSet, a sequence of tasks, or go-to-goal goals (M, 2) in m.
        `task_ids` are their names (allocations, trace columns ``s_<task id>``).
    pi_star : ndarray, shape (M,)
        Desired fraction of the team on each task, >= 0 (usually summing to 1).
    T : ndarray, shape (M,), optional
        Weight of each task in the distribution term, >= 0; default all 1.
    params : Params
        MIQP constants C, l, kappa, delta_max.
    gamma : Gamma
        Class-K function of the task rows; default linear, gain 0.08 1/s.
    beta : float
        Specialization update rate beta_1, 1/m^2, >= 0; default 1.
    dt : float
        Control period, s: the time between two `step` calls (the
        specialization law compares one step's progress with the model's);
        default 0.033, the Robotarium's.
    mode : str
        ``"robust"`` (rows and updates use the Psi hulls passed to `step`) or
        ``"baseline"`` (the nominal model, Psi ignored).
    capabilities : mapping of str to mapping of str to float, optional
        Per robot id or robot kind, its capabilities ({"camera": 1.0}) for the tasks' requirements
        (`TaskSpec.requires`, docs/method.md sec. 12); an id's table comes over its kind's.
    allow_idle : bool
        A robot may hold no task (it then stops, or drives to its park); default False.
    parks : mapping of str to (float, float), optional
        Per robot id or robot kind, where an idle robot goes (x, y in m; docs/method.md sec. 12.3); an id's
        over its kind's. A robot with none stops where it is.
    """

    tasks: TaskSet
    pi_star: np.ndarray
    T: np.ndarray | None = None
    params: Params = field(default_factory=Params)
    gamma: Gamma = field(default_factory=Gamma)
    beta: float = BETA
    dt: float = DT
    mode: str = "robust"
    capabilities: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    allow_idle: bool = False
    parks: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def park(self, rid: str, kind: str | None) -> tuple[float, float] | None:
        """Robot rid's park position, its own or its kind's; None: none."""
        return self.parks.get(rid) or self.parks.get(kind or "")

    def capability(self, rid: str, kind: str | None) -> dict[str, float]:
        """Robot rid's capabilities: its kind's, its own over them."""
        return {**self.capabilities.get(kind or "", {}), **self.capabilities.get(rid, {})}

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, not {self.mode!r}")
        tasks = as_task_set(self.tasks)
        M = len(tasks)
        if M == 0:
            raise ValueError("tasks: at least one task is needed")
        pi_star = _float_array(self.pi_star, (M,), "pi_star")
        T = np.ones(M) if self.T is None else _float_array(self.T, (M,), "T")
        if np.any(pi_star < 0) or np.any(T < 0):
            raise ValueError("pi_star and T must be >= 0")
        if not (np.isfinite(self.beta) and self.beta >= 0):
            raise ValueError(f"beta must be finite and >= 0, got {self.beta!r}")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {self.dt!r}")
        for name, value in (("tasks", tasks), ("pi_star", pi_star), ("T", T)):
            object.__setattr__(self, name, value)

    @classmethod
    def go_to_goal(
        cls,
        goals: ArrayLike,
        pi_star: ArrayLike | None = None,
        *,
        task_ids: Sequence[str] | None = None,
        T: ArrayLike | None = None,
        **constants: Any,
    ) -> TeamConfig:
        """A team whose tasks are "bring a robot's output point to this goal".

        Parameters
        ----------
        goals : array_like, shape (M, 2)
            Goal points, m (the Robotarium arena is [-1.6, 1.6] x [-1, 1]).
        pi_star : array_like, shape (M,), optional
            Desired fraction of the team per task; default 1/M each.
        task_ids : sequence of str, optional
            Task names; default ``"t1"``, ``"t2"``, ...
        T : array_like, shape (M,), optional
            Task weights in the distribution term; default all 1.
        **constants
            Any other field: params, gamma, beta, dt, mode (defaults as in the class).

        Returns
        -------
        TeamConfig
        """
        goals = np.asarray(goals, dtype=float)
        if goals.ndim != 2 or goals.shape[1] != 2:
            raise ValueError(f"goals must have shape (M, 2) (x, y in m), got {goals.shape}")
        M = len(goals)
        return cls(
            tasks=TaskSet(go_to_goal_tasks(goals, task_ids)),
            pi_star=np.full(M, 1.0 / max(M, 1)) if pi_star is None else np.asarray(pi_star),
            T=None if T is None else np.asarray(T),
            **constants,
        )

    @property
    def task_ids(self) -> tuple[str, ...]:
        """The tasks' names, in order (index m = column m of every row)."""
        return self.tasks.ids

    @property
    def n_tasks(self) -> int:
        """M, the number of tasks."""
        return len(self.task_ids)
