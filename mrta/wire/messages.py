"""The messages of the wire protocol (docs/protocol.md): one frozen dataclass per type, validated on construction.

A message that can be constructed can be sent, and a payload that decodes (mrta.wire.codec) is as trustworthy as
one built locally: each ``__post_init__`` checks every field with the validators of mrta.wire.fields.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from mrta.sim.battery import CAPACITY_MAX as MAX_CHARGE  # J
from mrta.sim.kinds import ROBOT_KINDS, make_model
from mrta.wire.fields import (
    _ID_MATCH,
    _STATUS_RE,
    BAD_FIELD,
    BAD_SHAPE,
    KINDS,
    MAX_AHEAD,
    MAX_INT,
    OUT_OF_RANGE,
    ROLES,
    WireError,
    _bounded,
    _choice,
    _float,
    _id,
    _ids,
    _int,
    _mat,
    _plain,
    _seq,
    _set,
    _vec,
)
from mrta.wire.tasks import TaskList, TaskOp, TaskReply


@dataclass(frozen=True)
class RobotState:
    """Robot -> all. Measured state after a step (lock-step) or periodically."""

    TAG: ClassVar[str] = "robot_state"
    robot: str
    step: int  # lock-step: the step this state is the result of; -1 in real time
    seq: int  # the robot's own counter: +1 per robot_state it publishes (commands answer it)
    t: float  # seconds (sim time in lock-step, sender's clock in real time)
    kind: str  # a robot kind (KINDS): "unicycle" (x = [x, y, theta]) | "single_integrator" (x = [x, y])
    x: tuple[float, ...]
    xdot: tuple[float, ...]  # measured derivative, same length as x
    u: tuple[float, ...]  # input actually applied (after saturation/safety), len 2
    charge: float | None = None  # J, the battery's charge (optional: robots with a battery; docs/method.md sec. 12)

    def __post_init__(self) -> None:
        # the fields' checks below, in one expression for the common case (a state decoded or built from a body's
        # floats: every agent builds one a period and every guard decodes its neighbours'); tuples already, so
        # there is nothing to normalise
        kind, x, t = self.kind, self.x, self.t
        cls = ROBOT_KINDS.get(kind) if type(kind) is str else None
        if (
            cls is not None
            and type(x) is tuple
            and type(self.xdot) is tuple
            and type(self.u) is tuple
            and type(self.robot) is str
            and _ID_MATCH(self.robot)
            and type(self.step) is int
            and -1 <= self.step <= MAX_INT
            and type(self.seq) is int
            and 0 <= self.seq <= MAX_INT
            and type(t) is float
            and t - t == 0.0
            and _plain(x, cls.n_state)
            and _plain(self.xdot, cls.n_state)
            and _plain(self.u, 2)
            and (self.charge is None or (type(self.charge) is float and 0.0 <= self.charge <= MAX_CHARGE))
        ):
            return
        kind = _choice(self.kind, "kind", KINDS)
        n = KINDS[kind]
        charge = None if self.charge is None else _bounded(self.charge, "charge", MAX_CHARGE)
        if charge is not None and charge < 0.0:
            raise WireError(OUT_OF_RANGE, "charge: below 0 J")
        _set(
            self,
            robot=_id(self.robot, "robot"),
            step=_int(self.step, "step", -1),
            seq=_int(self.seq, "seq"),
            t=_float(self.t, "t"),
            kind=kind,
            x=_vec(self.x, "x", n),
            xdot=_vec(self.xdot, "xdot", n),
            u=_vec(self.u, "u", 2),
            charge=charge,
        )


@dataclass(frozen=True)
class RobotInfo:
    """Robot -> all, at start and then every second: the model its body declares (kind and parameters).

    The allocator plans with it (a TurtleBot's v_max 0.22, not the scenario kind's default); the kind
    must be the scenario's for that robot, every value within the kind's plausible range (its `param_range`).
    """

    TAG: ClassVar[str] = "robot_info"
    robot: str
    kind: str
    params: tuple[str, ...]  # parameter names of the kind's model, e.g. ("l_p", "v_max", "omega_max")
    values: tuple[float, ...]  # their values, SI units, same length

    def __post_init__(self) -> None:
        kind = _choice(self.kind, "kind", KINDS)
        params, values = _ids(self.params, "params"), _vec(self.values, "values")
        if len(params) != len(values):
            raise WireError(BAD_SHAPE, "params and values differ in length")
        try:
            make_model(kind, dict(zip(params, values)))
        except ValueError:
            raise WireError(OUT_OF_RANGE, "a parameter is not the kind's or outside its plausible range") from None
        _set(self, robot=_id(self.robot, "robot"), kind=kind, params=params, values=values)


@dataclass(frozen=True)
class Command:
    """Allocator -> one robot: the input to apply, computed from the robot's state `answers`."""

    TAG: ClassVar[str] = "command"
    robot: str
    step: int  # lock-step: the step this command is for; -1 in real time
    u: tuple[float, ...]  # len 2: [v, omega] (unicycle) or [vx, vy] (single integrator)
    instance: str  # the allocator instance that computed it (changes at every start)
    seq: int  # increasing per instance, for logs and loss counts; receivers do not order by it
    answers: int  # the seq of the robot_state it was computed from: its freshness
    issued_at: float  # seconds on the allocator's clock; not comparable across hosts
    # optional (omitted when None): the event schedule's phase hint, seconds from the allocator's receipt of
    # the answered state to the grid point of the step that used it (negative: the state came after it)
    ahead: float | None = None
    # optional (omitted when None): true when the robot is out of the team (a remove_robot event): it stops, leaves
    leave: bool | None = None

    def __post_init__(self) -> None:
        if self.leave is not None and self.leave is not True:
            raise WireError(BAD_FIELD, "leave must be true when present")
        _set(
            self,
            robot=_id(self.robot, "robot"),
            step=_int(self.step, "step", -1),
            u=_vec(self.u, "u", 2),
            instance=_id(self.instance, "instance"),
            seq=_int(self.seq, "seq"),
            answers=_int(self.answers, "answers"),
            issued_at=_float(self.issued_at, "issued_at"),
            ahead=None if self.ahead is None else _bounded(self.ahead, "ahead", MAX_AHEAD),
        )


@dataclass(frozen=True)
class _TeamStep:
    """The fields allocation and specializations share: the step, its time, and the robots and tasks it is about."""

    step: int  # -1 in real time
    t: float
    robots: tuple[str, ...]
    tasks: tuple[str, ...]

    def _team_fields(self) -> dict[str, Any]:
        """The shared fields, validated (ids unique), for `_set`."""
        return dict(
            step=_int(self.step, "step", -1),
            t=_float(self.t, "t"),
            robots=_ids(self.robots, "robots"),
            tasks=_ids(self.tasks, "tasks"),
        )


@dataclass(frozen=True)
class Allocation(_TeamStep):
    """Allocator -> all: the MIQP outcome of one step."""

    TAG: ClassVar[str] = "allocation"
    top: tuple[str, ...]  # per robot: its alpha_i = 1 task id, or "" for none
    status: str  # solver status, e.g. "optimal", "infeasible", "error: ..."
    objective: float | None  # None (nil) when there is no solution

    def __post_init__(self) -> None:
        team = self._team_fields()
        robots, tasks = team["robots"], team["tasks"]
        top = tuple(_seq(self.top, "top"))
        if len(top) != len(robots):
            raise WireError(BAD_SHAPE, f"top has {len(top)} entries for {len(robots)} robots")
        for i, m in enumerate(top):
            if m != "":
                _id(m, f"top[{i}]")
                if m not in tasks:
                    raise WireError(OUT_OF_RANGE, f"top[{i}] is not a listed task")
        if not isinstance(self.status, str):
            raise WireError(BAD_FIELD, "status must be a string")
        if not _STATUS_RE.fullmatch(self.status):
            raise WireError(OUT_OF_RANGE, "status is not a short status")
        obj = None if self.objective is None else _float(self.objective, "objective")
        _set(self, **team, top=top, objective=obj)


@dataclass(frozen=True)
class Psi:
    """Learner -> all: the vertices of robot's disturbance box D(x) at state x."""

    TAG: ClassVar[str] = "psi"
    robot: str
    step: int  # the step of the state whose x was used; -1 in real time
    answers: int  # the seq of that robot_state
    x: tuple[float, ...]  # len n, n = 2 or 3
    vertices: tuple[tuple[float, ...], ...]  # 2**n rows of n numbers; order not significant
    model_version: int  # increases each time the robot's GPs are refit
    n_samples: int  # training samples behind this model (0: prior only)

    def __post_init__(self) -> None:
        x = _vec(self.x, "x")
        if len(x) not in (2, 3):
            raise WireError(BAD_SHAPE, f"x has length {len(x)}, expected 2 or 3")
        _set(
            self,
            robot=_id(self.robot, "robot"),
            step=_int(self.step, "step", -1),
            answers=_int(self.answers, "answers"),
            x=x,
            vertices=_mat(self.vertices, "vertices", 2 ** len(x), len(x)),
            model_version=_int(self.model_version, "model_version"),
            n_samples=_int(self.n_samples, "n_samples"),
        )


@dataclass(frozen=True)
class Specializations(_TeamStep):
    """Allocator -> all: the specialization matrix s (robots x tasks) after a step."""

    TAG: ClassVar[str] = "specializations"
    s: tuple[tuple[float, ...], ...]  # len(robots) rows of len(tasks) numbers in [0, 1]

    def __post_init__(self) -> None:
        team = self._team_fields()
        s = _mat(self.s, "s", len(team["robots"]), len(team["tasks"]))
        if any(not 0.0 <= v <= 1.0 for row in s for v in row):
            raise WireError(OUT_OF_RANGE, "s outside [0, 1]")
        _set(self, **team, s=s)


@dataclass(frozen=True)
class Heartbeat:
    """Any process -> all, periodically: "I am alive and at seq"."""

    TAG: ClassVar[str] = "heartbeat"
    name: str
    role: str
    seq: int
    t: float  # seconds on the sender's clock

    def __post_init__(self) -> None:
        _set(
            self,
            name=_id(self.name, "name"),
            role=_choice(self.role, "role", ROLES),
            seq=_int(self.seq, "seq"),
            t=_float(self.t, "t"),
        )


Message = (
    RobotState | RobotInfo | Command | Allocation | Psi | Specializations | Heartbeat | TaskOp | TaskReply | TaskList
)
MESSAGE_TYPES: dict[str, type[Any]] = {c.TAG: c for c in Message.__args__}
_FIELDS = {c: tuple(f.name for f in dataclasses.fields(c)) for c in MESSAGE_TYPES.values()}
# Optional fields (a default of None): omitted from the map when None, so a message without one is byte for byte
# what v2 senders wrote before the field existed, and v2 receivers from before it still accept it.
_OPTIONAL = {c: frozenset(f.name for f in dataclasses.fields(c) if f.default is None) for c in MESSAGE_TYPES.values()}
_NAMES = {c: frozenset(names) for c, names in _FIELDS.items()}
_REQUIRED = {c: _NAMES[c] - _OPTIONAL[c] for c in _FIELDS}
