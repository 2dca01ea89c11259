"""The live-mission messages (docs/protocol.md sec. 3.8, an addition to version 2): an operator's task operation,
the allocator's reply, and the task list it publishes. Registered with the other messages by mrta.wire.

    mrta/<team>/task/op/<operator>     task_op      operator -> allocator
    mrta/<team>/task/reply/<operator>  task_reply   allocator -> that operator
    mrta/<team>/tasks                  task_list    allocator -> all, on change and every TASK_LIST_PERIOD s

A task's parameters travel as two arrays, names and values (no nested map is valid on the wire): each value
an array of floats, read back as a number (1 float), a point [x, y] (2) or a list of points (an even number
above 2: waypoints). `energy_below` and `hold_s` are the completion rule's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from mrta.wire.fields import (
    BAD_FIELD,
    BAD_SHAPE,
    OUT_OF_RANGE,
    WireError,
    _choice,
    _float,
    _id,
    _ids,
    _int,
    _mat,
    _seq,
    _set,
    _vec,
)

OPS = ("add", "update", "cancel")
ACK = "ack"
# the allocator's refusals (allocator/mission.py REFUSALS, spelt here so that the wire does not import the solver)
REFUSALS = ("unknown_task", "duplicate_task", "bad_parameters", "no_task_left", "not_active")
RESULTS = (ACK, *REFUSALS)
TASK_STATES = ("active", "done", "cancelled")
MAX_PARAMS = 16  # names in one operation
MAX_DETAIL = 200  # characters of a reply's detail (one line)
MAX_TASK_KIND = 64
TASK_LIST_PERIOD = 1.0  # s between two task lists when nothing changes
COMPLETE_KEYS = ("energy_below", "hold_s")
COUNT_KEYS = ("n_min", "n_max")  # integers (docs/method.md sec. 12)


def _text(v: Any, name: str, limit: int) -> str:
    if not isinstance(v, str):
        raise WireError(BAD_FIELD, f"{name} must be a string")
    if len(v) > limit or not v.isprintable():
        raise WireError(OUT_OF_RANGE, f"{name}: at most {limit} printable characters")
    return v


@dataclass(frozen=True)
class TaskOp:
    """Operator -> allocator: add, update or cancel a task. `op_id` increases per operator (the reply names it)."""

    TAG: ClassVar[str] = "task_op"
    operator: str
    op_id: int
    op: str  # add | update | cancel
    task: str
    kind: str  # add: the task kind ("" = go_to_goal); otherwise ""
    params: tuple[str, ...]  # names: the kind's keys, pi_star, T, energy_below, hold_s
    values: tuple[tuple[float, ...], ...]  # one array of floats per name

    def __post_init__(self) -> None:
        params = _ids(self.params, "params")
        if len(params) > MAX_PARAMS:
            raise WireError(BAD_SHAPE, f"params: at most {MAX_PARAMS}")
        values = tuple(_seq(self.values, "values"))
        if len(values) != len(params):
            raise WireError(BAD_SHAPE, "params and values differ in length")
        values = tuple(_vec(v, f"values[{i}]") for i, v in enumerate(values))
        if any(not v for v in values) or sum(map(len, values)) > 1024:
            raise WireError(BAD_SHAPE, "values: 1 to 1024 numbers each, 1024 in all")
        kind = "" if self.kind == "" else _id(self.kind, "kind")
        _set(
            self,
            operator=_id(self.operator, "operator"),
            op_id=_int(self.op_id, "op_id"),
            op=_choice(self.op, "op", OPS),
            task=_id(self.task, "task"),
            kind=kind,
            params=params,
            values=values,
        )

    def table(self) -> dict[str, Any]:
        """The keys of a [[tasks]] table this operation gives (the id and, for add, the kind included)."""
        out: dict[str, Any] = {"id": self.task}
        if self.op == "add":
            out["kind"] = self.kind or "go_to_goal"
        rule: dict[str, Any] = {}
        for name, v in zip(self.params, self.values):
            value = (
                v[0] if len(v) == 1 else list(v) if len(v) == 2 else [list(v[i : i + 2]) for i in range(0, len(v), 2)]
            )
            if name in COUNT_KEYS and isinstance(value, float) and value.is_integer():
                value = int(value)  # a head count travels as a float: the task's check wants an integer
            (rule if name in COMPLETE_KEYS else out)[name] = value
        if rule:
            out["complete_when"] = rule
        return out


def op_values(table: dict[str, Any]) -> tuple[tuple[str, ...], tuple[tuple[float, ...], ...]]:
    """(params, values) of TaskOp for a table's keys (numbers, points, lists of points; complete_when unfolded)."""
    params: list[str] = []
    values: list[tuple[float, ...]] = []
    items = dict(table)
    items.update(items.pop("complete_when", None) or {})
    for name, v in items.items():
        if name in ("id", "kind"):
            continue
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            flat = [float(v)]
        elif isinstance(v, (list, tuple)) and all(isinstance(q, (list, tuple)) for q in v):
            flat = [float(c) for q in v for c in q]
        elif isinstance(v, (list, tuple)):
            flat = [float(c) for c in v]
        else:
            raise WireError(BAD_FIELD, f"{name}: a number, a point or a list of points")
        params.append(name)
        values.append(tuple(flat))
    return tuple(params), tuple(values)


@dataclass(frozen=True)
class TaskReply:
    """Allocator -> the operator: `ack`, or the refusal's reason and its one line. `version`: the task set's."""

    TAG: ClassVar[str] = "task_reply"
    operator: str
    op_id: int
    task: str
    result: str  # ack | a reason of REFUSALS
    detail: str  # "" for ack; one line naming the key
    version: int

    def __post_init__(self) -> None:
        _set(
            self,
            operator=_id(self.operator, "operator"),
            op_id=_int(self.op_id, "op_id"),
            task=_id(self.task, "task"),
            result=_choice(self.result, "result", RESULTS),
            detail=_text(self.detail, "detail", MAX_DETAIL),
            version=_int(self.version, "version"),
        )


@dataclass(frozen=True)
class TaskList:
    """Allocator -> all: every task of the mission, in order of addition, as of a step."""

    TAG: ClassVar[str] = "task_list"
    step: int  # -1 in real time
    t: float
    version: int  # +1 per change of the task set
    tasks: tuple[str, ...]
    kinds: tuple[str, ...]
    states: tuple[str, ...]  # active | done | cancelled
    weights: tuple[float, ...]  # pi_star normalised over the active tasks (0 for the others)
    holders: tuple[tuple[str, ...], ...]  # per task, the robots holding it
    energy: tuple[float, ...]  # per task, the least V (m^2) among its holders; -1 when nobody holds it
    points: tuple[tuple[float, ...], ...]  # per task, where it is drawn at t (its goal), m

    def __post_init__(self) -> None:
        tasks = _ids(self.tasks, "tasks")
        M = len(tasks)
        kinds = tuple(_id(k, f"kinds[{i}]") for i, k in enumerate(_seq(self.kinds, "kinds")))
        states = tuple(_choice(s, f"states[{i}]", TASK_STATES) for i, s in enumerate(_seq(self.states, "states")))
        holders = tuple(_ids(h, f"holders[{i}]") for i, h in enumerate(_seq(self.holders, "holders")))
        weights, energy = _vec(self.weights, "weights", M), _vec(self.energy, "energy", M)
        if not len(kinds) == len(states) == len(holders) == M:
            raise WireError(BAD_SHAPE, "kinds, states and holders need one entry per task")
        if any(not 0.0 <= w <= 1.0 for w in weights) or any(e < 0 and e != -1.0 for e in energy):
            raise WireError(OUT_OF_RANGE, "weights in [0, 1], energy >= 0 or -1")
        _set(
            self,
            step=_int(self.step, "step", -1),
            t=_float(self.t, "t"),
            version=_int(self.version, "version"),
            tasks=tasks,
            kinds=kinds,
            states=states,
            weights=weights,
            holders=holders,
            energy=energy,
            points=_mat(self.points, "points", M, 2),
        )
