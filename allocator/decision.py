"""Decision: what one step of the allocator (mrta.allocator.controller.AdaptiveAllocator.step) answers."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class Decision:
    """One step's answer of the allocator, before the safety filter.

    Attributes
    ----------
    ids : list of str
        The robots, in the order of every array below (N).
    top : ndarray of int, shape (N,)
        Index into `TeamConfig.task_ids` of each robot's allocated task, -1 for none.
    w : ndarray, shape (N, 2)
        The MIQP's output-point velocities, m/s.
    u : ndarray, shape (N, 2)
        The same as each body's native input ([v, omega] in m/s, rad/s for a
        unicycle, [vx, vy] in m/s for a single integrator), before the safety filter.
    s : ndarray, shape (N, M)
        The specializations this step's MIQP used, in [0, 1].
    status : str
        The solver's status: ``"optimal"``, ``"infeasible"`` or ``"error: ..."``
        (then w = u = 0 and the previous allocation is kept).
    objective : float
        The MIQP's optimal value (nan on a solver error).
    solve_time : float
        Wall time of the MIQP solve, s.
    stats : dict
        Solver statistics (QP solves, bound rounds).
    points : ndarray, shape (N, 2), optional
        The robots' output points at the step's states, m.
    h : ndarray, shape (N, M), optional
        Every task's h = -V at those points and the step's time (the trace's energy is -h of the held task).
    """

    ids: list[str]
    top: np.ndarray
    w: np.ndarray
    u: np.ndarray
    s: np.ndarray
    status: str
    objective: float
    solve_time: float
    stats: dict[str, Any] = field(default_factory=dict)
    points: np.ndarray | None = None
    h: np.ndarray | None = None
    task_ids: tuple[str, ...] = ()  # the tasks of this step's columns (the active ones then); top indexes them

    def tasks(self, task_ids: Sequence[str]) -> dict[str, str | None]:
        """{robot id: allocated task id, or None}, task ids from `TeamConfig.task_ids`."""
        return {rid: (task_ids[m] if m >= 0 else None) for rid, m in zip(self.ids, self.top)}
