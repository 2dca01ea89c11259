"""The task lifecycle of AdaptiveAllocator (a mixin): add, update, cancel and list its tasks (docs/missions.md).

An operation is validated by mrta.allocator.mission.Mission (MissionError, nothing changed) and applied at
once: the allocator's config then covers the active tasks, weights normalised, and every robot's
specializations and held task move to the new columns, so the next step solves over the new set and a
robot that held a cancelled or done task is re-allocated in it. RobotMemory, what the allocator keeps of a
robot, lives here because the lifecycle moves it to the new columns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mrta import validate
from mrta.allocator.decision import Decision
from mrta.allocator.mission import ACTIVE, BAD_PARAMETERS, Mission, MissionError, parse_task, with_weights
from mrta.allocator.team_config import TeamConfig


@dataclass
class RobotMemory:
    """What the allocator remembers of one robot between steps (its s, held task, last state and input)."""

    s: np.ndarray
    kind: str | None = None  # the robot's kind (the default specialization of a task added later)
    top: int = -1
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    psi: np.ndarray | None = None
    terms: tuple[Any, ...] | None = None  # rows.robot_terms at x: the next update's predictions start there
    push: np.ndarray | None = None  # psi's vertices as pushes on the output point at x (rows.team_pushes)


@dataclass(frozen=True)
class TaskInfo:
    """One task as `AdaptiveAllocator.tasks()` reports it (and the wire's task list carries it)."""

    id: str
    kind: str
    state: str  # active | done | cancelled
    pi_star: float  # as given
    weight: float  # pi_star normalised over the active tasks (0 when not active)
    T: float
    holders: tuple[str, ...]  # robot ids holding it as of the last step
    energy: float | None  # the least V among its holders at the last step (None: nobody holds it)
    added_at: float | None  # s; None: a task of the start
    ended_at: float | None  # s, when done or cancelled
    params: dict[str, Any]  # the kind's own keys (goal, ...)


class TaskLifecycle:
    """Needs self.mission, self.config, self.memory, self.last_decision, self._t, self.idle, self._s0."""

    mission: Mission
    config: TeamConfig
    memory: dict[str, RobotMemory]
    last_decision: Decision | None
    _t: float | None
    idle: bool

    def allocation(self) -> dict[str, str | None]:
        raise NotImplementedError  # AdaptiveAllocator's

    def _s0(self, rid: str, kind: str | None, tid: str) -> float:
        raise NotImplementedError  # AdaptiveAllocator's

    # --- the task lifecycle (docs/missions.md) -------------------------------------------------------
    def tasks(self) -> list[TaskInfo]:
        """Every task the allocator knows, in order of addition, as `TaskInfo` (holders as of the last step)."""
        held: dict[str, list[str]] = {}
        d = self.last_decision
        for rid, tid in self.allocation().items():
            if tid is not None:
                held.setdefault(tid, []).append(rid)
        energy: dict[str, float | None] = {}
        if d is not None and d.h is not None and len(d.ids):
            for m, tid in enumerate(d.task_ids):
                rows = [i for i, j in enumerate(np.asarray(d.top).tolist()) if j == m]
                energy[tid] = float(min(-d.h[i, m] for i in rows)) if rows else None
        pi, _ = self.mission.weights()
        weight = dict(zip(self.mission.active_ids(), pi.tolist()))
        return [
            TaskInfo(
                tid,
                e.spec.kind,
                e.state,
                e.spec.pi_star,
                weight.get(tid, 0.0),
                e.spec.T,
                tuple(held.get(tid, ())),
                energy.get(tid) if e.state == ACTIVE else None,
                e.added_at,
                e.ended_at,
                dict(e.spec.table),
            )
            for tid, e in self.mission.entries.items()
        ]

    def add_task(self, task_id: str, kind: str = "go_to_goal", *, t: float | None = None, **keys: Any) -> TaskInfo:
        """Add an active task from the keys of a [[tasks]] table (goal=[x, y], pi_star, T, s, complete_when, ...).

        pi_star defaults to the mean of the active tasks' (an equal share). Allocated from the next step.
        Raises MissionError (reason duplicate_task, bad_parameters) and then changes nothing.
        """
        return self.add_task_table({"id": task_id, "kind": kind, **keys}, t)

    def add_task_table(self, table: dict[str, Any], t: float | None = None) -> TaskInfo:
        """`add_task` from one table (a scenario event's or an operator's)."""
        active = self.mission.active_specs()
        mean = float(np.mean([s.pi_star for s in active])) if active else 1.0
        try:
            spec = parse_task(table, default_pi=mean)
        except validate.Invalid as exc:
            raise MissionError(BAD_PARAMETERS, str(exc)) from None
        before = self._needs_reason()
        self.mission.add(spec, self._t if t is None else t)
        if not before and self._needs_reason():
            reason = self._needs_reason()
            del self.mission.entries[spec.id]
            self.mission.version -= 1
            raise MissionError(BAD_PARAMETERS, reason)
        return self._synced(spec.id)

    def update_task(self, task_id: str, **changes: Any) -> TaskInfo:
        """Change an active task's keys (its kind's parameters, pi_star, T, complete_when); its specializations
        are kept. Raises MissionError (unknown_task, not_active, bad_parameters) and then changes nothing."""
        before, entry = self._needs_reason(), self.mission.entries.get(task_id)
        spec = entry.spec if entry is not None else None
        self.mission.update(task_id, changes)
        if entry is not None and spec is not None and not before and self._needs_reason():
            reason = self._needs_reason()
            entry.spec = spec
            self.mission.version -= 1
            raise MissionError(BAD_PARAMETERS, reason)
        return self._synced(task_id)

    def _needs_reason(self) -> str:
        """Why the active tasks' head counts and requirements cannot be met by the robots known now ("": they
        can, or no robot is known yet): an operation that makes a team's needs unmeetable is refused, as a file
        that does is (mrta.config.needs), not left to make every step infeasible."""
        from mrta.allocator.needs import check_needs
        from mrta.allocator.team_solve import team_needs

        if not self.memory or not self.mission.active_ids():
            return ""
        needs = team_needs(
            with_weights(self.config, self.mission),
            self.mission.active_specs(),
            list(self.memory),
            [m.kind for m in self.memory.values()],
        )
        return "" if needs is None else check_needs(needs)

    def cancel_task(self, task_id: str, t: float | None = None) -> TaskInfo:
        """Cancel an active task: from the next step nobody holds it. MissionError (unknown_task, not_active,
        no_task_left: the last active task) and then nothing changes."""
        self.mission.cancel(task_id, self._t if t is None else t)
        return self._synced(task_id)

    def mission_points(self, t: float | None) -> dict[str, tuple[float, float]]:
        """{task id: (x, y)}: where every task (active or not) is drawn at time t (its goal; (0, 0) if none)."""
        out = {}
        for tid, e in self.mission.entries.items():
            m = e.spec.task.marker(0.0 if t is None else t)
            out[tid] = (0.0, 0.0) if m is None else (float(m[0]), float(m[1]))
        return out

    def _synced(self, tid: str) -> TaskInfo:
        self._sync()
        return next(i for i in self.tasks() if i.id == tid)

    def _sync(self) -> None:
        """The config over the mission's active tasks; each robot's s and held task moved to the new columns."""
        if not self.mission.active_ids():
            self.idle = True  # the config keeps the last tasks' columns; nobody holds them
            for mem in self.memory.values():
                mem.top = -1
            return
        self.idle = False
        before = self.config.task_ids
        old = {tid: m for m, tid in enumerate(before)}
        self.config = with_weights(self.config, self.mission)
        new = self.config.task_ids
        for rid, mem in self.memory.items():
            held = before[mem.top] if mem.top >= 0 else None
            mem.s = np.array([mem.s[old[t]] if t in old else self._s0(rid, mem.kind, t) for t in new])
            mem.top = new.index(held) if held in new else -1  # a cancelled or done task's holder: re-allocated
