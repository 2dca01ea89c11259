"""The wire protocol of distributed mrta: its one home (docs/protocol.md is the language-neutral description).

Every message that crosses Zenoh is a frozen dataclass below, encoded as one msgpack map
``{"v": 2, "type": <tag>, <fields>...}`` and validated on receipt in its ``__post_init__``, so a message
that can be constructed can be sent, and a payload that decodes is as trustworthy as one built locally.
Everything a receiver can reject raises `WireError`, whose ``reason`` is one of a fixed set (`REASONS`),
so `DropCounter` counts drops per topic and reason without unbounded labels. The key expressions (`Keys`,
`parse_key`) and the QoS table (`QOS`) are here too, so no other module spells a topic by hand. No zenoh
import: plain data in, bytes out (mrta.wire.session maps the QoS names to zenoh's enums).

Version 2 makes commands fresh and bound: a robot_state carries the robot's own counter (`seq`), and a
command names the state it answers (`answers`) and the allocator instance that computed it (`instance`).
Decoding never formats untrusted values into its messages (only type names, lengths and field names), so
no payload can make an error message expensive; a value nested deeper than any message is `too_deep`.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import os
import re
import threading
from collections import Counter
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, cast

import msgpack

from mrta.sim.kinds import ROBOT_KINDS, make_model
from mrta.validate import (  # noqa: F401  (re-exported: receivers count drops by these)
    BAD_FIELD,
    BAD_ID,
    BAD_SHAPE,
    EXTRA_FIELD,
    MISSING_FIELD,
    NON_FINITE,
    OUT_OF_RANGE,
)
from mrta.wire.fields import _ARRAYS as _ARRAYS
from mrta.wire.fields import _FLOATS as _FLOATS
from mrta.wire.fields import _ID_MATCH as _ID_MATCH
from mrta.wire.fields import _STATUS_RE as _STATUS_RE
from mrta.wire.fields import _UNPACK_LIMITS as _UNPACK_LIMITS
from mrta.wire.fields import BAD_KEY as BAD_KEY  # the one home of these; re-exported here
from mrta.wire.fields import BAD_TYPE as BAD_TYPE
from mrta.wire.fields import BAD_VERSION as BAD_VERSION
from mrta.wire.fields import BEYOND_D_MAX as BEYOND_D_MAX
from mrta.wire.fields import EMPTY as EMPTY
from mrta.wire.fields import ENCODING as ENCODING
from mrta.wire.fields import IMPLAUSIBLE as IMPLAUSIBLE
from mrta.wire.fields import KINDS as KINDS
from mrta.wire.fields import MAX_AHEAD as MAX_AHEAD
from mrta.wire.fields import MAX_DEPTH as MAX_DEPTH
from mrta.wire.fields import MAX_ID_LEN as MAX_ID_LEN
from mrta.wire.fields import MAX_INT as MAX_INT
from mrta.wire.fields import MAX_ITEMS as MAX_ITEMS
from mrta.wire.fields import MAX_PAYLOAD_BYTES as MAX_PAYLOAD_BYTES
from mrta.wire.fields import MAX_STATUS_LEN as MAX_STATUS_LEN
from mrta.wire.fields import NOT_A_MAP as NOT_A_MAP
from mrta.wire.fields import OLD as OLD
from mrta.wire.fields import OUTSIDE_ARENA as OUTSIDE_ARENA
from mrta.wire.fields import OVER_BUDGET as OVER_BUDGET
from mrta.wire.fields import REASONS as REASONS
from mrta.wire.fields import ROLES as ROLES
from mrta.wire.fields import SPOOFED as SPOOFED
from mrta.wire.fields import TOO_DEEP as TOO_DEEP
from mrta.wire.fields import TOO_LARGE as TOO_LARGE
from mrta.wire.fields import UNDECODABLE as UNDECODABLE
from mrta.wire.fields import UNKNOWN_ROBOT as UNKNOWN_ROBOT
from mrta.wire.fields import VERSION as VERSION
from mrta.wire.fields import WireError as WireError
from mrta.wire.fields import _bounded as _bounded
from mrta.wire.fields import _choice as _choice
from mrta.wire.fields import _depth as _depth
from mrta.wire.fields import _float as _float
from mrta.wire.fields import _id as _id
from mrta.wire.fields import _ids as _ids
from mrta.wire.fields import _int as _int
from mrta.wire.fields import _mat as _mat
from mrta.wire.fields import _plain as _plain
from mrta.wire.fields import _seq as _seq
from mrta.wire.fields import _set as _set
from mrta.wire.fields import _shallow as _shallow
from mrta.wire.fields import _StateSizes as _StateSizes
from mrta.wire.fields import _too_deep as _too_deep
from mrta.wire.fields import _vec as _vec

# --- the messages -------------------------------------------------------------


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
        ):
            return
        kind = _choice(self.kind, "kind", KINDS)
        n = KINDS[kind]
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

    def __post_init__(self) -> None:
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


if TYPE_CHECKING:  # the live-mission messages, registered at the end of this module
    from mrta.wire.tasks import TaskList, TaskOp, TaskReply

    Message = (
        RobotState
        | RobotInfo
        | Command
        | Allocation
        | Psi
        | Specializations
        | Heartbeat
        | TaskOp
        | TaskReply
        | TaskList
    )
else:
    Message = RobotState | RobotInfo | Command | Allocation | Psi | Specializations | Heartbeat
MESSAGE_TYPES: dict[str, type[Any]] = {c.TAG: c for c in Message.__args__}
_FIELDS = {c: tuple(f.name for f in dataclasses.fields(c)) for c in MESSAGE_TYPES.values()}
# Optional fields (a default of None): omitted from the map when None, so a message without one is byte for byte
# what v2 senders wrote before the field existed, and v2 receivers from before it still accept it.
_OPTIONAL = {c: frozenset(f.name for f in dataclasses.fields(c) if f.default is None) for c in MESSAGE_TYPES.values()}
_NAMES = {c: frozenset(names) for c, names in _FIELDS.items()}
_REQUIRED = {c: _NAMES[c] - _OPTIONAL[c] for c in _FIELDS}


# --- encode / decode ----------------------------------------------------------


def encode(msg: Message) -> bytes:
    """Message -> msgpack bytes: "v" and "type" first, then fields in class order (tuples pack as arrays)."""
    if type(msg) not in _FIELDS:
        raise TypeError(f"not a wire message: {type(msg).__name__}")
    body = {"v": VERSION, "type": msg.TAG}
    fields = msg.__dict__
    body.update((n, fields[n]) for n in _FIELDS[type(msg)])
    for n in _OPTIONAL[type(msg)]:
        if body[n] is None:
            del body[n]
    out: bytes = msgpack.packb(body, use_bin_type=True)
    if len(out) > MAX_PAYLOAD_BYTES:  # fail at the sender, not silently at every receiver
        raise WireError(TOO_LARGE, f"{len(out)} bytes > {MAX_PAYLOAD_BYTES}")
    return out


def _no_duplicate_keys(pairs: list[tuple[Any, Any]]) -> dict[Any, Any]:
    d = dict(pairs)
    if len(d) != len(pairs):
        raise ValueError("duplicate map key")  # would silently shadow a field
    return d


def decode(
    payload: Any,
    expected_type: type[Any] | None,
    key: str | None = None,
    *,
    known_robots: Collection[str] | None = None,
    kinds: Mapping[str, str] | None = None,
    max_bytes: int = MAX_PAYLOAD_BYTES,
) -> Message:
    """bytes -> validated message of `expected_type` (None: any type), or WireError.

    With `key` (the sample's key expression), the key must be the topic of that
    message type and its robot/sender id must equal the payload's (anti-spoofing).
    With `known_robots`, every robot id in the message must be in it. With `kinds`
    (robot id -> kind, a team's), a RobotState must be of its robot's kind.
    """
    if hasattr(payload, "to_bytes"):  # zenoh.ZBytes
        payload = payload.to_bytes()
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise WireError(UNDECODABLE, f"payload is {type(payload).__name__}, not bytes")
    if len(payload) == 0:
        raise WireError(EMPTY, "empty payload (a zenoh DELETE sample?)")
    if len(payload) > max_bytes:
        raise WireError(TOO_LARGE, f"{len(payload)} bytes > {max_bytes}")
    try:
        # arrays as tuples: what the messages' fields hold, so a common message passes its checks' fast path as is
        body = msgpack.unpackb(
            payload,
            raw=False,
            strict_map_key=True,
            use_list=False,
            object_pairs_hook=_no_duplicate_keys,
            **_UNPACK_LIMITS,
        )
    except msgpack.StackError:
        raise WireError(TOO_DEEP, "nesting deeper than the unpacker's stack") from None
    except Exception as e:  # msgpack raises ValueError, FormatError, TypeError, ...
        raise WireError(UNDECODABLE, type(e).__name__) from None
    if not isinstance(body, dict):
        raise WireError(NOT_A_MAP, f"top level is {type(body).__name__}")
    v = body.pop("v", None)
    if type(v) is not int or v != VERSION:
        _too_deep(v)
        got = f"v={v}" if type(v) is int else f"v is {type(v).__name__}"
        raise WireError(BAD_VERSION, f"{got}, this code speaks v={VERSION}")
    tag = body.pop("type", None)
    cls = MESSAGE_TYPES.get(tag) if isinstance(tag, str) else None
    if cls is None or (expected_type is not None and cls is not expected_type):
        _too_deep(tag)
        want = expected_type.TAG if expected_type is not None else "a known type"
        got = f"type ({len(tag)} characters)" if isinstance(tag, str) else f"type is {type(tag).__name__}"
        raise WireError(BAD_TYPE, f"{got}, expected {want}")
    names = _FIELDS[cls]
    if not _REQUIRED[cls] <= body.keys() <= _NAMES[cls]:  # the common case in one test; the details if not
        if missing := [n for n in names if n not in body and n not in _OPTIONAL[cls]]:
            raise WireError(MISSING_FIELD, ", ".join(missing))
        extra = [n for n in body if n not in names]
        raise WireError(EXTRA_FIELD, ", ".join(map(str, extra))[:200])
    try:
        msg: Message = cls(**body)
    except WireError:
        raise
    except Exception as e:  # belt and braces: nothing but WireError escapes (no repr of the value)
        raise WireError(BAD_FIELD, type(e).__name__) from None
    if key is not None:
        check_key(msg, key)
    if known_robots is not None:
        unknown = [r for r in _robot_ids(msg) if r not in known_robots]
        if unknown:
            raise WireError(UNKNOWN_ROBOT, ", ".join(unknown)[:200])
    if kinds is not None and isinstance(msg, (RobotState, RobotInfo)) and kinds.get(msg.robot, msg.kind) != msg.kind:
        raise WireError(OUT_OF_RANGE, f"{msg.robot} is a {kinds[msg.robot]}, its message says {msg.kind}")
    return msg


def decode_sample(sample: Any, expected_type: type[Any] | None, **kw: Any) -> Message:
    """decode() a zenoh Sample (duck-typed: .kind, .payload, .key_expr)."""
    if is_delete(sample):
        raise WireError(EMPTY, "DELETE sample")
    return decode(sample.payload, expected_type, str(sample.key_expr), **kw)


def is_delete(sample: Any) -> bool:
    """A zenoh DELETE sample (a liveliness token gone, or a deleted key)."""
    return str(getattr(sample, "kind", "")).endswith("DELETE")


def _robot_ids(msg: Message) -> tuple[str, ...]:
    if isinstance(msg, (RobotState, RobotInfo, Command, Psi)):
        return (msg.robot,)
    return getattr(msg, "robots", ())


# --- key expressions ----------------------------------------------------------
# mrta/<team>/robot/<id>/state   RobotState     mrta/<team>/allocation       Allocation
# mrta/<team>/robot/<id>/cmd     Command        mrta/<team>/specialization   Specializations
# mrta/<team>/robot/<id>/info    RobotInfo
# mrta/<team>/psi/<id>           Psi
# mrta/<team>/heartbeat/<name>   Heartbeat
# mrta/<team>/alive/<role>/<name>/<instance>   liveliness token (instance: changes at every start)
# mrta/<team>/near/<i>/<j>/<id>  RobotState     real time: a copy of the state on its output point's cell (i, j)
#                                               (agents/cells.py), for the guards of the robots near it

TOPIC_OF: dict[type, str] = {
    RobotState: "state",
    RobotInfo: "info",
    Command: "cmd",
    Allocation: "allocation",
    Psi: "psi",
    Specializations: "specialization",
    Heartbeat: "heartbeat",
}


class KeyInfo(NamedTuple):
    team: str
    topic: str  # one of TOPIC_OF's values or "alive"
    id: str | None  # robot id (state, info, cmd, psi), sender name (heartbeat, alive), else None
    role: str | None = None  # alive tokens only
    instance: str | None = None  # alive tokens only
    cell: tuple[int, int] | None = None  # near keys only: the cell (i, j) the key names


KEYS_KEPT = 4096  # concrete keys parse_key remembers (a team's keys many times over; bounded whatever arrives)


def new_instance() -> str:
    """A fresh process-instance id (16 hex digits): the last segment of the liveliness token, new at every start."""
    return os.urandom(8).hex()  # what secrets.token_hex(8) does; secrets imports hashlib: libcrypto, 3.4 MB


MAX_CELL = 10**6  # |i|, |j| of a cell index: far beyond any arena (a bound, so a key cannot name a huge number)
_CELL_RE = re.compile(r"0|-?[1-9][0-9]{0,6}", re.ASCII)  # one spelling per index: what f"{i}" writes


def _cell(cell: Any) -> str:
    """A cell (i, j) as key chunks "i/j" (two ints within MAX_CELL), or WireError."""
    if not (isinstance(cell, tuple) and len(cell) == 2):
        raise WireError(BAD_SHAPE, "cell is not a pair (i, j)")
    return "/".join(str(_int(v, f"cell[{k}]", -MAX_CELL, MAX_CELL)) for k, v in enumerate(cell))


def _cell_index(chunk: str, name: str) -> int:
    if not _CELL_RE.fullmatch(chunk) or abs(int(chunk)) > MAX_CELL:
        raise WireError(BAD_ID, f"{name} is not a cell index")
    return int(chunk)


class _TeamKey:
    """A fixed key expression under the team's root: `Keys("lab").allocation == "mrta/lab/allocation"`."""

    def __init__(self, tail: str):
        self.tail = tail

    def __get__(self, keys: Keys | None, owner: type | None = None) -> Any:
        return self if keys is None else f"{keys.root}/{self.tail}"


@dataclass(frozen=True)
class Keys:
    """Key expressions of one team. Publish on `for_message(msg)`; subscribe on the wildcards."""

    team: str = "default"

    def __post_init__(self) -> None:
        _id(self.team, "team")

    @property
    def root(self) -> str:
        return f"mrta/{self.team}"

    def state(self, robot: str) -> str:
        return f"{self.root}/robot/{_id(robot, 'robot')}/state"

    def cmd(self, robot: str) -> str:
        return f"{self.root}/robot/{_id(robot, 'robot')}/cmd"

    def info(self, robot: str) -> str:
        return f"{self.root}/robot/{_id(robot, 'robot')}/info"

    def psi(self, robot: str) -> str:
        return f"{self.root}/psi/{_id(robot, 'robot')}"

    def heartbeat(self, name: str) -> str:
        return f"{self.root}/heartbeat/{_id(name, 'name')}"

    def alive(self, role: str, name: str, instance: str) -> str:
        """The liveliness token of process `name` (of `role`) in this run of it (`instance`)."""
        return f"{self.root}/alive/{_choice(role, 'role', ROLES)}/{_id(name, 'name')}/{_id(instance, 'instance')}"

    def near(self, robot: str, cell: tuple[int, int]) -> str:
        """Where robot `robot` puts a copy of its state in real time: its output point's cell (agents/cells.py)."""
        return f"{self.root}/near/{_cell(cell)}/{_id(robot, 'robot')}"

    def near_cell(self, cell: tuple[int, int]) -> str:
        """The states put on one cell, whoever puts them (a guard subscribes to the cells near it)."""
        return f"{self.root}/near/{_cell(cell)}/*"

    def near_own(self, robot: str) -> str:
        """Every cell key of robot `robot` (access control grants it these)."""
        return f"{self.root}/near/*/*/{_id(robot, 'robot')}"

    def alive_any(self, role: str, name: str) -> str:
        """The liveliness tokens of process `name` in any run of it (access control grants this)."""
        return f"{self.root}/alive/{_choice(role, 'role', ROLES)}/{_id(name, 'name')}/*"

    def task_op(self, operator: str) -> str:
        """Where operator `operator` puts its task operations (mrta/wire/tasks.py)."""
        return f"{self.root}/task/op/{_id(operator, 'operator')}"

    def task_reply(self, operator: str) -> str:
        """Where the allocator answers operator `operator`."""
        return f"{self.root}/task/reply/{_id(operator, 'operator')}"

    allocation = _TeamKey("allocation")
    specialization = _TeamKey("specialization")
    tasks = _TeamKey("tasks")
    all_task_ops = _TeamKey("task/op/*")
    all_task_replies = _TeamKey("task/reply/*")
    # wildcards for subscribers
    all_states = _TeamKey("robot/*/state")
    all_cmds = _TeamKey("robot/*/cmd")
    all_info = _TeamKey("robot/*/info")
    all_psi = _TeamKey("psi/*")
    all_heartbeats = _TeamKey("heartbeat/*")
    all_near = _TeamKey("near/**")
    everything = _TeamKey("**")

    def all_alive(self, role: str | None = None) -> str:
        return f"{self.root}/alive/" + ("**" if role is None else f"{_choice(role, 'role', ROLES)}/*/*")

    def for_message(self, msg: Message) -> str:
        topic = TOPIC_OF[type(msg)]
        if topic in ("state", "cmd", "psi", "info"):
            return cast(str, getattr(self, topic)(cast(Any, msg).robot))  # the types of these topics have one
        if topic == "heartbeat":
            return self.heartbeat(cast(Heartbeat, msg).name)
        if topic in ("task_op", "task_reply"):
            return cast(str, getattr(self, topic)(cast(Any, msg).operator))
        return cast(str, getattr(self, topic))


def parse_key(key: Any) -> KeyInfo:
    """Split a concrete key expression (str or zenoh.KeyExpr) into KeyInfo, or WireError."""
    return _parse_key(str(key))


@functools.lru_cache(maxsize=KEYS_KEPT)
def _parse_key(key: str) -> KeyInfo:
    """parse_key on a str, remembered: a receiver sees the same few keys at every message (a rejected key is
    not remembered: lru_cache keeps no exception)."""
    parts = key.split("/")
    try:
        if len(parts) < 3 or parts[0] != "mrta":
            raise WireError(BAD_KEY, "not under mrta/<team>/")
        team, rest = _id(parts[1], "team"), parts[2:]
        if len(rest) == 3 and rest[0] == "robot" and rest[2] in ("state", "cmd", "info"):
            return KeyInfo(team, rest[2], _id(rest[1], "robot"))
        if len(rest) == 2 and rest[0] in ("psi", "heartbeat"):
            return KeyInfo(team, rest[0], _id(rest[1], "id"))
        if len(rest) == 1 and rest[0] in ("allocation", "specialization", "tasks"):
            return KeyInfo(team, rest[0], None)
        if len(rest) == 3 and rest[0] == "task" and rest[1] in ("op", "reply"):
            return KeyInfo(team, f"task_{rest[1]}", _id(rest[2], "operator"))
        if len(rest) == 4 and rest[0] == "near":
            return KeyInfo(
                team, "near", _id(rest[3], "robot"), cell=(_cell_index(rest[1], "i"), _cell_index(rest[2], "j"))
            )
        if len(rest) == 4 and rest[0] == "alive":
            return KeyInfo(team, "alive", _id(rest[2], "id"), _choice(rest[1], "role", ROLES), _id(rest[3], "instance"))
    except WireError as e:
        raise WireError(BAD_KEY, f"{str(key)[:120]!r}: {e}") from None
    raise WireError(BAD_KEY, f"{str(key)[:120]!r} is not an mrta key")


def robot_id_from_key(key: Any) -> str:
    """The robot id in a state/info/cmd/psi/near key, or WireError."""
    info = parse_key(key)
    if info.topic not in ("state", "info", "cmd", "psi", "near"):
        raise WireError(BAD_KEY, f"{str(key)[:120]!r} names no robot")
    return cast(str, info.id)  # every key of these topics names one


def check_key(msg: Message, key: Any) -> None:
    """The key must be msg's topic (for a RobotState, its robot's state key or one of its cell keys) and carry
    msg's own robot/sender id."""
    info = parse_key(key)
    if info.topic != TOPIC_OF[type(msg)] and not (info.topic == "near" and type(msg) is RobotState):
        raise WireError(BAD_KEY, f"a {msg.TAG} on a {info.topic} key")
    own = msg.name if isinstance(msg, Heartbeat) else getattr(msg, "robot", getattr(msg, "operator", None))
    if own is not None and own != info.id:
        raise WireError(SPOOFED, f"payload says {own!r}, key says {info.id!r}")


# --- QoS: how each topic is put (names, mapped to zenoh enums in zenoh_config) --


class QoS(NamedTuple):
    congestion: str  # "drop" | "block"
    priority: str  # zenoh Priority name, lower case
    express: bool  # send at once instead of batching


# Lock-step: a lost message stalls or desyncs the whole team, so block; one
# priority for everything keeps per-link FIFO order (zenoh queues per priority).
# Real time: freshness beats completeness, so drop; commands first. States are not express: every robot's state
# goes to every other robot's guard and to the allocator, so a link from the router carries a team's states
# within a few ms of each other (the event schedule aligns them); batched, they cost the router and every
# receiver one write/read and wake-up per batch instead of per message, and zenoh still sends a batch as soon as
# its link is free. Commands likewise: the allocator puts one per robot back to back on its one link. (The CPU
# per state and per command, express and batched: docs/performance.md sec. 3.)
QOS: dict[str, dict[str, QoS]] = {
    "lockstep": {t: QoS("block", "data", True) for t in TOPIC_OF.values()} | {"heartbeat": QoS("drop", "data", True)},
    "realtime": {
        "state": QoS("drop", "interactive_low", False),
        "info": QoS("drop", "data", False),
        "cmd": QoS("drop", "interactive_high", False),
        "allocation": QoS("drop", "data", False),
        "specialization": QoS("drop", "data", False),
        "psi": QoS("drop", "data", False),
        "heartbeat": QoS("drop", "data_high", True),
    },
}


# --- receivers: count and drop ------------------------------------------------

log = logging.getLogger("mrta.wire")


class DropCounter:
    """Thread-safe count of dropped messages per (topic, reason).

    Zenoh callbacks run on zenoh's threads, hence the lock.  The first drop of
    each (topic, reason) is logged as a warning, the rest at debug level.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: Counter[tuple[str, str]] = Counter()

    def drop(self, topic: str, reason: str, detail: str = "") -> None:
        with self._lock:
            self._counts[(topic, reason)] += 1
            first = self._counts[(topic, reason)] == 1
        log.log(logging.WARNING if first else logging.DEBUG, "dropped %s message: %s %s", topic, reason, detail)

    def count(self, topic: str | None = None, reason: str | None = None) -> int:
        with self._lock:
            return sum(n for (t, r), n in self._counts.items() if topic in (None, t) and reason in (None, r))

    def snapshot(self) -> dict[tuple[str, str], int]:
        with self._lock:
            return dict(self._counts)

    def decode_sample(
        self, sample: Any, expected_type: type[Any] | None, *, topic: str | None = None, **kw: Any
    ) -> Message | None:
        try:
            return decode_sample(sample, expected_type, **kw)
        except WireError as e:
            self.drop(topic or (expected_type.TAG if expected_type else "any"), e.reason, e.detail)
            return None


# --- the live-mission messages (mrta/wire/tasks.py): registered last, they use the validators of mrta.wire.fields
from mrta.wire.tasks import TaskList, TaskOp, TaskReply  # noqa: E402

for _cls, _topic in ((TaskOp, "task_op"), (TaskReply, "task_reply"), (TaskList, "tasks")):
    MESSAGE_TYPES[_cls.TAG] = _cls
    TOPIC_OF[_cls] = _topic
    _FIELDS[_cls] = tuple(f.name for f in dataclasses.fields(_cls))
    _OPTIONAL[_cls] = frozenset()
    _NAMES[_cls] = frozenset(_FIELDS[_cls])
    _REQUIRED[_cls] = _NAMES[_cls]
    QOS["lockstep"][_topic] = QoS("block", "data", True)
    QOS["realtime"][_topic] = QoS("drop", "data", False)
