"""The wire's constants, its reasons and its field validators (the shared checks of mrta.validate, raising
WireError): what every message class (mrta.wire, mrta.wire.tasks) is checked with. Re-exported by mrta.wire."""

from __future__ import annotations

import re
from collections.abc import Callable, Collection, Iterator, Mapping
from typing import Any, cast

from mrta import validate
from mrta.sim.kinds import ROBOT_KINDS
from mrta.validate import BAD_FIELD as BAD_FIELD  # re-exported: receivers count drops by these
from mrta.validate import BAD_ID as BAD_ID
from mrta.validate import BAD_SHAPE as BAD_SHAPE
from mrta.validate import EXTRA_FIELD as EXTRA_FIELD
from mrta.validate import MISSING_FIELD as MISSING_FIELD
from mrta.validate import NON_FINITE as NON_FINITE
from mrta.validate import OUT_OF_RANGE as OUT_OF_RANGE

VERSION = 2
ENCODING = "application/msgpack"  # the zenoh encoding string senders attach

# Limits.  The payload limit is checked before unpacking; the msgpack limits
# stop a tiny payload that *declares* a huge array/map/str from allocating.
MAX_PAYLOAD_BYTES = 1 << 20
MAX_ITEMS = 1024  # robots, tasks, any array
MAX_ID_LEN = validate.MAX_ID_LEN
MAX_STATUS_LEN = 64
_UNPACK_LIMITS = dict(max_str_len=256, max_bin_len=0, max_ext_len=0, max_array_len=MAX_ITEMS, max_map_len=16)
MAX_DEPTH = 3  # the deepest any message nests: map -> matrix -> row
MAX_INT = 2**53  # exactly representable in every client language's double
MAX_AHEAD = 60.0  # s, |command.ahead|: a sanity bound; the agent applies its own, tighter one (agents/phase.py)


class _StateSizes(Mapping[str, int]):
    """kind -> state dimension n, read from the robot-kind registry (mrta.sim.kinds.ROBOT_KINDS) at every use."""

    def __getitem__(self, kind: str) -> int:
        return ROBOT_KINDS[kind].n_state

    def __iter__(self) -> Iterator[str]:
        return iter(ROBOT_KINDS)

    def __len__(self) -> int:
        return len(ROBOT_KINDS)


KINDS = _StateSizes()
ROLES = ("allocator", "learner", "agent", "launcher")

_STATUS_RE = re.compile(rf"[A-Za-z0-9_.:=+ -]{{1,{MAX_STATUS_LEN}}}", re.ASCII)

# The reasons a message is rejected (WireError.reason): the value checks' (mrta.validate) and the wire's own.
TOO_LARGE, EMPTY, UNDECODABLE, NOT_A_MAP = "too_large", "empty", "undecodable", "not_a_map"
BAD_VERSION, BAD_TYPE, BAD_KEY = "bad_version", "bad_type", "bad_key"
SPOOFED, UNKNOWN_ROBOT = "spoofed", "unknown_robot"
TOO_DEEP = "too_deep"
# Plausibility (mrta.wire.bounds): well-formed messages that cannot be true.
OUTSIDE_ARENA, IMPLAUSIBLE, OLD, BEYOND_D_MAX = "outside_arena", "implausible", "old", "beyond_d_max"
# A peer's key sent more often than the protocol allows (mrta.wire.bounds.Budget): dropped before decoding.
OVER_BUDGET = "over_budget"
REASONS = validate.REASONS | {
    TOO_LARGE,
    EMPTY,
    UNDECODABLE,
    NOT_A_MAP,
    BAD_VERSION,
    BAD_TYPE,
    BAD_KEY,
    SPOOFED,
    UNKNOWN_ROBOT,
    TOO_DEEP,
    OUTSIDE_ARENA,
    IMPLAUSIBLE,
    OLD,
    BEYOND_D_MAX,
    OVER_BUDGET,
}


class WireError(validate.Invalid):
    """A message that must not be used. ``reason`` is one of `REASONS`; ``str()`` starts with it."""

    def __init__(self, reason: str, detail: str = ""):
        assert reason in REASONS, reason
        super().__init__(reason, detail)

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}" if self.detail else self.reason


_ID_MATCH = validate.ID_RE.fullmatch
_FLOATS = frozenset((float,))
_ARRAYS = (list, tuple)

# --- field validators: the shared checks (mrta.validate), raising WireError ---
# Their details name fields, types and lengths, never an untrusted value's repr. A value the
# checks reject for its type or shape that nests deeper than any message does is `too_deep`
# (counted on its own; measured iteratively, so a 1 KB payload nested 1000 deep costs nothing).
# The common case (a finite float, an int in range, a list of floats) takes a fast path: a
# flood of messages is decoded here.


def _depth(v: Any, limit: int = MAX_DEPTH + 1) -> int:
    """Nesting depth of lists/dicts in v, counted iteratively and only up to `limit`."""
    deepest, stack = 0, [(v, 0)]
    while stack:
        item, d = stack.pop()
        if isinstance(item, (list, tuple, dict)):
            d += 1
            deepest = max(deepest, d)
            if deepest >= limit:
                return deepest
            stack.extend((x, d) for x in (item.values() if isinstance(item, dict) else item))
    return deepest


def _too_deep(v: Any) -> None:
    if isinstance(v, (list, tuple, dict)) and _depth(v) > MAX_DEPTH:
        raise WireError(TOO_DEEP, f"a {type(v).__name__} nested deeper than {MAX_DEPTH}")


def _shallow(check: Callable[..., Any], v: Any, *args: Any, **kw: Any) -> Any:
    """check(v, ...), with a rejection of a too-deep value turned into TOO_DEEP."""
    try:
        return check(v, *args, error=WireError, **kw)
    except WireError as e:
        if e.reason in (BAD_FIELD, BAD_SHAPE):
            _too_deep(v)
        raise


def _int(v: Any, name: str, lo: int = 0, hi: int = MAX_INT) -> int:
    if type(v) is int and lo <= v <= hi:
        return v
    return cast(int, _shallow(validate.number, v, name, integer=True, lo=lo, hi=hi))


def _float(v: Any, name: str) -> float:
    if type(v) is float and v - v == 0.0:  # finite: inf - inf and nan - nan are nan
        return v
    return cast(float, _shallow(validate.number, v, name))


def _bounded(v: Any, name: str, bound: float) -> float:
    """A float in [-bound, bound] (NaN fails the comparison: the general check then says why)."""
    if type(v) is float and -bound <= v <= bound:
        return v
    return cast(float, _shallow(validate.number, v, name, lo=-bound, hi=bound))


def _seq(v: Any, name: str) -> list[Any]:
    return cast(list[Any], _shallow(validate.array, v, name, max_items=MAX_ITEMS))


def _plain(v: Any, length: int) -> bool:
    """v is a list or tuple of `length` finite floats (the fast path's test; a sum overflowing to inf fails it)."""
    if type(v) in _ARRAYS and len(v) == length and {*map(type, v)} <= _FLOATS:
        total = sum(v)
        return total - total == 0.0  # all finite: inf - inf and nan - nan are nan
    return False


def _vec(v: Any, name: str, length: int | None = None) -> tuple[float, ...]:
    if type(v) in _ARRAYS and len(v) <= MAX_ITEMS and _plain(v, len(v) if length is None else length):
        return v if type(v) is tuple else tuple(v)
    items = _shallow(validate.array, v, name, length=length, max_items=MAX_ITEMS)
    return tuple(_float(x, f"{name}[{i}]") for i, x in enumerate(items))


def _mat(v: Any, name: str, rows: int, cols: int) -> tuple[tuple[float, ...], ...]:
    items = _shallow(validate.array, v, name, length=rows, max_items=MAX_ITEMS)
    return tuple(_vec(r, f"{name}[{i}]", cols) for i, r in enumerate(items))


def _id(v: Any, name: str) -> str:
    if type(v) is str and _ID_MATCH(v):
        return v
    return cast(str, _shallow(validate.identifier, v, name))


def _ids(v: Any, name: str) -> tuple[str, ...]:
    out = tuple(_id(x, f"{name}[{i}]") for i, x in enumerate(_seq(v, name)))
    if len(set(out)) != len(out):
        raise WireError(BAD_ID, f"{name} has duplicate ids")
    return out


def _choice(v: Any, name: str, choices: Collection[str]) -> str:
    if type(v) is str and v in choices:
        return v
    return cast(str, _shallow(validate.choice, v, name, choices))


def _set(obj: Any, **values: Any) -> None:
    obj.__dict__.update(values)  # frozen dataclasses: normalise in __post_init__
