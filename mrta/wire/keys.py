"""Where each message travels: the key expressions of a team (`Keys`, `parse_key`, `check_key`) and how each topic
is put (`QOS`, names that mrta.wire.session maps to zenoh's enums). No other module spells a topic by hand.
"""

from __future__ import annotations

import functools
import os
import re
from collections.abc import Collection
from dataclasses import dataclass
from typing import Any, NamedTuple, cast

from mrta.wire.fields import BAD_ID, BAD_KEY, BAD_SHAPE, ROLES, SPOOFED, WireError, _choice, _id, _int
from mrta.wire.messages import (
    Allocation,
    Command,
    Heartbeat,
    Message,
    Psi,
    RobotInfo,
    RobotState,
    Specializations,
)
from mrta.wire.tasks import TaskList, TaskOp, TaskReply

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
    TaskOp: "task_op",
    TaskReply: "task_reply",
    TaskList: "tasks",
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
        "task_op": QoS("drop", "data", False),
        "task_reply": QoS("drop", "data", False),
        "tasks": QoS("drop", "data", False),
    },
}


# --- a router's per-link budgets: what a peer may put on each robot's keys ------------------------------------
ROUTER_RATE_FACTOR = 4.0  # x the protocol's rate (docs/protocol.md sec. 4.3): the receivers' budgets hold the rest
INFO_PER_S = 1.0  # robot_info is put once a second
HEARTBEATS_PER_S = 2.0  # the most often a process puts its heartbeat (mrta.wire.process.HEARTBEAT_PERIOD)


def router_budgets(keys: Keys, robot_ids: Collection[str], dt: float) -> list[dict[str, Any]]:
    """zenoh's `downsampling` setting for a real-time router: on every link it receives (ingress), the robots'
    states, cell (near) copies and heartbeats at most ROUTER_RATE_FACTOR times their rate, robot_info
    ROUTER_RATE_FACTOR * INFO_PER_S a second, and each scenario robot's Psi ROUTER_RATE_FACTOR / dt. zenoh keeps
    a sample only when 1 / rate s have passed since the last one it kept from that link on that rule (no burst),
    hence the factor above the protocol's own rate: a robot's states bunched by its scheduler pass, a flood is
    cut to a few dozen a second before anyone receives it.

    A rule holds one link, not one key: the robot keys' rules name any robot id (a robot that joins an open team
    too), since a link is one process and a robot's process puts only its own (the ACL's grants); the learner
    puts every robot's Psi on its one link, hence a rule per scenario robot there. So a link from another router,
    which carries many robots, must not be budgeted (`mrta router` refuses --budgets with --connect)."""
    if not (isinstance(dt, float | int) and 0.0 < dt < 1e6):
        raise ValueError(f"dt must be a positive number of seconds, not {dt!r}")
    per_state = ROUTER_RATE_FACTOR / float(dt)
    rules = [
        {"key_expr": keys.all_states, "freq": per_state},
        {"key_expr": keys.all_near, "freq": per_state},
        {"key_expr": keys.all_info, "freq": ROUTER_RATE_FACTOR * INFO_PER_S},
        {"key_expr": keys.all_heartbeats, "freq": ROUTER_RATE_FACTOR * HEARTBEATS_PER_S},
    ]
    rules += [{"key_expr": keys.psi(rid), "freq": per_state} for rid in robot_ids]
    return [{"id": "mrta-robot-keys", "flows": ["ingress"], "messages": ["put", "delete"], "rules": rules}]
