"""bytes <-> messages: `encode`, `decode` (with the key, team and kind checks a receiver needs) and `DropCounter`.

Everything a receiver can reject raises `WireError`, whose ``reason`` is one of a fixed set (`REASONS`), so
`DropCounter` counts drops per topic and reason without unbounded labels. Decoding never formats untrusted values
into its messages (only type names, lengths and field names), so no payload can make an error message expensive.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from collections.abc import Collection, Mapping
from typing import Any

import msgpack

from mrta.wire.fields import (
    _ID_MATCH,
    _UNPACK_LIMITS,
    BAD_FIELD,
    BAD_TYPE,
    BAD_VERSION,
    EMPTY,
    EXTRA_FIELD,
    MAX_AHEAD,
    MAX_INT,
    MAX_PAYLOAD_BYTES,
    MISSING_FIELD,
    NOT_A_MAP,
    OUT_OF_RANGE,
    TOO_DEEP,
    TOO_LARGE,
    UNDECODABLE,
    UNKNOWN_ROBOT,
    VERSION,
    WireError,
    _plain,
    _too_deep,
)
from mrta.wire.keys import check_key
from mrta.wire.messages import (
    _FIELDS,
    _NAMES,
    _OPTIONAL,
    _REQUIRED,
    MESSAGE_TYPES,
    Command,
    Message,
    Psi,
    RobotInfo,
    RobotState,
)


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


def encode_commands(
    robots: list[str],
    step: int,
    u: list[list[float]],
    instance: str,
    seq0: int,
    answers: list[int],
    issued_at: float,
    ahead: list[float | None],
) -> list[bytes] | None:
    """The payloads `encode(Command(robots[i], step, u[i], instance, seq0 + i, answers[i], issued_at, ahead[i]))`
    gives, byte for byte, in one pass that builds no message (a step's commands, every period: the dataclass's
    checks were most of a command's cost), or None if any value is not one this fast path vouches for: then
    build the Commands, whose checks say why. u: pairs of Python floats; ahead: floats or None."""
    if not (
        type(step) is int
        and -1 <= step <= MAX_INT
        and type(seq0) is int
        and 0 <= seq0
        and seq0 + len(robots) <= MAX_INT
        and type(instance) is str
        and _ID_MATCH(instance)
        and type(issued_at) is float
        and issued_at - issued_at == 0.0
        and len(u) == len(robots) == len(answers) == len(ahead)
    ):
        return None
    pack = msgpack.Packer(use_bin_type=True).pack
    out: list[bytes] = []
    for i, (rid, ui, a, h) in enumerate(zip(robots, u, answers, ahead)):
        if not (
            type(rid) is str
            and _ID_MATCH(rid)
            and _plain(ui, 2)
            and type(a) is int
            and 0 <= a <= MAX_INT
            and (h is None or (type(h) is float and -MAX_AHEAD <= h <= MAX_AHEAD))
        ):
            return None
        body = {"v": VERSION, "type": Command.TAG, "robot": rid, "step": step, "u": ui, "instance": instance}
        body.update(seq=seq0 + i, answers=a, issued_at=issued_at)  # encode's order: Command's fields'
        if h is not None:
            body["ahead"] = h
        payload = pack(body)
        if len(payload) > MAX_PAYLOAD_BYTES:
            return None
        out.append(payload)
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


_STATE_NAMES = frozenset(("v", "type", *_REQUIRED[RobotState]))
_STATE_CHARGED = _STATE_NAMES | {"charge"}


def decode_state(payload: Any, key: str, kinds: Mapping[str, str]) -> RobotState:
    """`decode(payload, RobotState, key, known_robots=kinds, kinds=kinds)`: the same state or the same WireError,
    cheaper for the common payload (a guard decodes its neighbours' every period): a flat map of the state's
    fields, of which the map's header says how many (so no key is duplicated), built and checked as decode
    would. Anything else, and every error, goes through decode for its reason."""
    if type(payload) is bytes and 0 < len(payload) <= MAX_PAYLOAD_BYTES and payload[0] & 0xF0 == 0x80:
        try:
            body = msgpack.unpackb(payload, raw=False, strict_map_key=True, use_list=False, **_UNPACK_LIMITS)
        except Exception:
            body = None
        v = body.get("v") if type(body) is dict else None
        if (
            type(v) is int
            and v == VERSION
            and len(body) == payload[0] & 0x0F
            and body.get("type") == RobotState.TAG
            and (body.keys() == _STATE_NAMES or body.keys() == _STATE_CHARGED)
        ):
            msg = object.__new__(RobotState)
            fields = msg.__dict__
            fields.update(body)
            del fields["v"], fields["type"]
            fields.setdefault("charge", None)
            try:
                msg.__post_init__()  # what the dataclass's __init__ runs after setting the fields
                check_key(msg, key)
                ok = kinds.get(msg.robot) == msg.kind
            except WireError:
                ok = False
            if ok:
                return msg
    return decode(payload, RobotState, key, known_robots=kinds, kinds=kinds)  # type: ignore[return-value]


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


log = logging.getLogger("mrta.wire")  # the package's name: what operators filter on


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
