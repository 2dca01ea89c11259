"""A live mission: the task list that operations change while the team runs (docs/missions.md).

A task is `active`, `done` or `cancelled`; only active tasks are allocated. Operations (add, update,
cancel) are validated here, in one place, whatever they come from (a scenario's [[tasks]] and
[[events]], the library, `mrta task` over the wire), and refused with a `MissionError` whose
`reason` is one of REFUSALS and whose message names the key. Pure: no clock, no transport; the
allocator (allocator/controller.py) asks `Mission` for the active tasks and their weights.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from mrta import validate
from mrta.allocator.tasks import TASK_KINDS, Task, TaskSet
from mrta.sim.dynamics import Arena
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

if TYPE_CHECKING:
    from mrta.allocator.team_config import TeamConfig

ACTIVE, DONE, CANCELLED = "active", "done", "cancelled"
STATES = (ACTIVE, DONE, CANCELLED)
# Why an operation is refused (the wire's `task_reply.reason`, `mrta task`'s one line).
UNKNOWN_TASK, DUPLICATE_TASK, BAD_PARAMETERS, NO_TASK_LEFT, NOT_ACTIVE = (
    "unknown_task",
    "duplicate_task",
    "bad_parameters",
    "no_task_left",
    "not_active",
)
REFUSALS = (UNKNOWN_TASK, DUPLICATE_TASK, BAD_PARAMETERS, NO_TASK_LEFT, NOT_ACTIVE)
COMMON_KEYS = frozenset({"id", "kind", "pi_star", "T", "s", "complete_when", "n_min", "n_max", "requires"})
MAX_TASKS = 256  # tasks ever known to one mission (active or not): every one is a column of the trace


class MissionError(ValueError):
    """An operation refused; `reason` in REFUSALS, str(): one line naming the key."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


@dataclass(frozen=True)
class CompleteWhen:
    """Done once a robot holding the task is below `energy_below` (V, m^2) for `hold_s` s of steps in a row."""

    energy_below: float
    hold_s: float = 0.0


@dataclass(frozen=True)
class TaskSpec:
    """One task as a scenario, an event or an operation states it."""

    task: Task  # of a kind in mrta.allocator.tasks.TASK_KINDS
    pi_star: float  # desired fraction of the team (normalised over the active tasks)
    T: float = 1.0  # weight in the distribution term
    s: tuple[
        tuple[str, float], ...
    ] = ()  # ((robot id or robot kind, initial specialization in [0, 1]), ...); default 1
    complete_when: CompleteWhen | None = None
    table: dict[str, Any] = field(default_factory=dict, compare=False)  # the kind's own keys, for update_task
    # what the task needs (docs/method.md sec. 12): head counts (n_max -1: no bound) and requirements
    n_min: int = 0
    n_max: int = -1
    requires: tuple[tuple[str, float], ...] = ()  # ((feature, amount), ...)

    @property
    def id(self) -> str:
        return self.task.id

    @property
    def kind(self) -> str:
        return self.task.kind


def _bad(exc: validate.Invalid) -> MissionError:
    return MissionError(BAD_PARAMETERS, str(exc))


def parse_task(
    table: dict[str, Any], where: str = "", *, default_pi: float | None = None, arena: Arena | None = None
) -> TaskSpec:
    """A [[tasks]] table (or an add_task event's / operation's) -> TaskSpec inside `arena` (default: the
    Robotarium's); validate.Invalid naming the key."""
    if not isinstance(table, dict):
        raise validate.Invalid(validate.BAD_FIELD, f"{where.rstrip('.') or 'task'}: expected a table")
    kind = validate.text(table.get("kind", "go_to_goal"), where + "kind")
    if kind not in TASK_KINDS:
        raise validate.Invalid(
            validate.OUT_OF_RANGE, f"{where}kind: {kind!r} is not one of {', '.join(TASK_KINDS)}"[:200]
        )
    cls = TASK_KINDS[kind]
    validate.known_keys(table, COMMON_KEYS | cls.TABLE_KEYS, where)
    tid = validate.identifier(validate.required(table, "id", where), where + "id")
    task = cls.from_table(tid, table, where, arena)
    charge = kind == "charge"  # a station: no share of the team wanted there (docs/method.md sec. 13)
    if "pi_star" in table or (default_pi is None and not charge):
        pi = validate.number(validate.required(table, "pi_star", where), where + "pi_star", lo=0.0, hi=1e6)
    else:
        pi = 0.0 if default_pi is None or charge else default_pi
    T = validate.number(table.get("T", 0.0 if charge else 1.0), where + "T", lo=0.0, hi=1e6)
    return TaskSpec(
        task,
        pi,
        T,
        _parse_s(table.get("s", {}), where + "s"),
        _parse_complete(table.get("complete_when"), where),
        _own(table, cls),
        *_parse_needs(table, where),
    )


def _parse_needs(table: dict[str, Any], where: str) -> tuple[int, int, tuple[tuple[str, float], ...]]:
    """(n_min, n_max, requires) of a task table (docs/method.md sec. 12); n_max -1 when not given."""
    from mrta.allocator.features import feature_map

    n_min = int(validate.number(table.get("n_min", 0), where + "n_min", integer=True, lo=0, hi=1_000_000))
    n_max = int(validate.number(table.get("n_max", -1), where + "n_max", integer=True, lo=-1, hi=1_000_000))
    if n_max >= 0 and n_min > n_max:
        raise validate.Invalid(validate.OUT_OF_RANGE, f"{where}n_min: {n_min} is more than n_max {n_max}")
    requires = feature_map(table.get("requires", {}), where + "requires")
    return n_min, n_max, tuple(sorted(requires.items()))


def _own(table: dict[str, Any], cls: type[Task]) -> dict[str, Any]:
    return {k: v for k, v in table.items() if k in cls.TABLE_KEYS}


def _parse_s(v: Any, where: str) -> tuple[tuple[str, float], ...]:
    if not isinstance(v, dict) or len(v) > 1024:
        raise validate.Invalid(validate.BAD_FIELD, f"{where}: expected a table of robot id or kind = s in [0, 1]")
    return tuple(
        (validate.identifier(k, f"{where} key"), float(validate.number(x, f"{where}.{k}", lo=0.0, hi=1.0)))
        for k, x in sorted(v.items())
    )


def _parse_complete(v: Any, where: str) -> CompleteWhen | None:
    if v is None:
        return None
    w = where + "complete_when"
    if not isinstance(v, dict):
        raise validate.Invalid(validate.BAD_FIELD, f"{w}: expected a table {{ energy_below = E, hold_s = S }}")
    validate.known_keys(v, {"energy_below", "hold_s"}, w + ".")
    e = validate.number(validate.required(v, "energy_below", w + "."), w + ".energy_below", positive=True)
    return CompleteWhen(float(e), float(validate.number(v.get("hold_s", 0.0), w + ".hold_s", nonneg=True, hi=1e6)))


@dataclass
class TaskEntry:
    """A task of the mission and what happened to it (times in s of the allocator's clock)."""

    spec: TaskSpec
    state: str = ACTIVE
    added_at: float | None = None  # None: in the scenario from the start
    ended_at: float | None = None  # when it was done or cancelled
    since: float | None = None  # completion: the first step of the current run below energy_below


class Mission:
    """The tasks in order of addition (a cancelled or done task keeps its place, so ids stay unique)."""

    def __init__(self, specs: Iterable[TaskSpec]) -> None:
        self.entries: dict[str, TaskEntry] = {}
        for spec in specs:
            self._check_new(spec.id)
            self.entries[spec.id] = TaskEntry(spec)
        if not self.active_ids():
            raise MissionError(NO_TASK_LEFT, "tasks: at least one task is needed")
        self.version = 0  # +1 per change of the task set (the wire's task list carries it)

    # --- reading --------------------------------------------------------------------------------
    def active_ids(self) -> list[str]:
        return [tid for tid, e in self.entries.items() if e.state == ACTIVE]

    def active_specs(self) -> list[TaskSpec]:
        return [e.spec for e in self.entries.values() if e.state == ACTIVE]

    def task_set(self) -> TaskSet:
        return TaskSet(s.task for s in self.active_specs())

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """(pi_star normalised over the active tasks, T), each (M,): pi_m / sum of the active pi (kept at 0 if
        that sum is 0). Weights that already sum to 1 are returned bit for bit."""
        specs = self.active_specs()
        pi = np.array([s.pi_star for s in specs], dtype=float)
        total = float(pi.sum())
        return (pi / total if total > 0 else pi), np.array([s.T for s in specs], dtype=float)

    def initial_s(self, tid: str, rid: str, kind: str | None) -> float:
        """A robot's initial specialization for a task: the task's s for its id, else for its kind, else 1."""
        s = dict(self.entries[tid].spec.s)
        return float(s.get(rid, s.get(kind, 1.0) if kind is not None else 1.0))

    # --- operations (each raises MissionError and then changes nothing) ------------------------------
    def _check_new(self, tid: str) -> None:
        if tid in self.entries:
            raise MissionError(DUPLICATE_TASK, f"id: task {tid!r} exists already ({self.entries[tid].state})")
        if len(self.entries) >= MAX_TASKS:
            raise MissionError(BAD_PARAMETERS, f"id: a mission holds at most {MAX_TASKS} tasks")

    def _active(self, tid: str) -> TaskEntry:
        e = self.entries.get(tid)
        if e is None:
            raise MissionError(UNKNOWN_TASK, f"id: no task {tid!r}")
        if e.state != ACTIVE:
            raise MissionError(NOT_ACTIVE, f"id: task {tid!r} is {e.state}")
        return e

    def add(self, spec: TaskSpec, t: float | None) -> None:
        self._check_new(spec.id)
        if spec.kind == "charge":  # the world charges at the file's stations only: one added later never charges
            raise MissionError(
                BAD_PARAMETERS, f"{spec.id}: a station (kind charge) is a [[tasks]] entry of the file, not added later"
            )
        self.entries[spec.id] = TaskEntry(spec, added_at=t)
        self.version += 1

    def update(self, tid: str, changes: dict[str, Any]) -> None:
        """`changes`: the keys of a [[tasks]] table to change (not id or kind), merged over the task's own."""
        e = self._active(tid)
        for key in ("id", "kind"):
            if key in changes and changes[key] != getattr(e.spec, key):
                raise MissionError(BAD_PARAMETERS, f"{key}: a task's {key} cannot change (cancel it, add another)")
        old = e.spec
        table = {"id": tid, "kind": old.kind, "pi_star": old.pi_star, "T": old.T, **old.table}
        if old.s:
            table["s"] = dict(old.s)
        table.update({"n_min": old.n_min, "n_max": old.n_max, "requires": dict(old.requires)})  # kept, as s
        if old.complete_when is not None:
            table["complete_when"] = {
                "energy_below": old.complete_when.energy_below,
                "hold_s": old.complete_when.hold_s,
            }
        table.update(changes)
        try:
            e.spec = parse_task(table)
        except validate.Invalid as exc:
            raise _bad(exc) from None
        self.version += 1

    def cancel(self, tid: str, t: float | None) -> None:
        e = self._active(tid)
        if self.active_ids() == [tid]:
            raise MissionError(NO_TASK_LEFT, f"id: {tid!r} is the last active task (add another first)")
        e.state, e.ended_at = CANCELLED, t
        self.version += 1

    def complete(self, tid: str, t: float | None) -> None:
        """Mark done (its completion rule held): the last active task may be done too."""
        e = self._active(tid)
        e.state, e.ended_at = DONE, t
        self.version += 1

    def check_completion(self, top: Sequence[int], energy: np.ndarray, t: float, task_ids: Sequence[str]) -> list[str]:
        """The tasks whose completion rule holds after a step at time t: `top` (N,) indices into `task_ids`
        (the step's columns, -1: none), `energy` (N, M) the V of every robot and task there."""
        done: list[str] = []
        for m, tid in enumerate(task_ids):
            e = self.entries.get(tid)
            if e is None or e.state != ACTIVE or e.spec.complete_when is None:
                continue
            rule = e.spec.complete_when
            holders = [i for i, j in enumerate(top) if j == m]
            if any(energy[i][m] < rule.energy_below for i in holders):
                e.since = t if e.since is None else e.since
                if t - e.since >= rule.hold_s - 1e-9:
                    done.append(tid)
            else:
                e.since = None
        return done


def with_weights(config: TeamConfig, mission: Mission) -> TeamConfig:
    """`config` (a TeamConfig) over the mission's active tasks, weights normalised (dataclasses.replace)."""
    pi, T = mission.weights()
    return replace(config, tasks=mission.task_set(), pi_star=pi, T=T)
