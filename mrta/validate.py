"""One validator for ids and values: scenario files, instance JSON and the wire all check with these.

Each check returns the normalised value or raises ``error(reason, detail)``, where
``reason`` is one of a small fixed set (below; the wire counts drops by it) and
``detail`` is ``"<field>: <what is wrong>"``.  The default error is `Invalid`;
the wire passes its `WireError` (a subclass).  A parser of user files raises
`Invalid` from these checks and turns it into its own `UserError` once, at its
boundary (`mrta.config.scenario`, `mrta.allocator.instance_json`).

A rejected id or string value is never echoed (it may come from the network);
numbers are, since a number has no room for mischief and the user needs to see it.
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Callable, Collection
from typing import Any

MAX_ID_LEN = 64
ID_PATTERN = rf"[A-Za-z0-9_-]{{1,{MAX_ID_LEN}}}"  # docs/protocol.md; ASCII only: ids become key expressions
ID_RE = re.compile(ID_PATTERN, re.ASCII)

# The reasons a value is rejected (the wire adds its own: mrta.wire.REASONS).
BAD_FIELD, NON_FINITE, OUT_OF_RANGE = "bad_field", "non_finite", "out_of_range"
BAD_SHAPE, BAD_ID, MISSING_FIELD, EXTRA_FIELD = "bad_shape", "bad_id", "missing_field", "extra_field"
REASONS = frozenset({BAD_FIELD, NON_FINITE, OUT_OF_RANGE, BAD_SHAPE, BAD_ID, MISSING_FIELD, EXTRA_FIELD})


class Invalid(ValueError):
    """A value that failed a check. ``reason``: one of a fixed set; ``str()``: "<field>: <problem>"."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(detail or reason)
        self.reason = reason
        self.detail = detail


Error = Callable[[str, str], Exception]  # (reason, detail) -> the exception to raise


def number(
    v: Any,
    where: str,
    *,
    error: Error = Invalid,
    integer: bool = False,
    positive: bool = False,
    nonneg: bool = False,
    above: float | None = None,
    lo: float | None = None,
    hi: float | None = None,
) -> float | int:
    """A finite number (an int when `integer`), within the bounds asked for; bool is never a number.

    `positive`: > 0; `nonneg`: >= 0; `above`: > above; `lo`/`hi`: inclusive bounds.
    """
    ok = isinstance(v, numbers.Integral) if integer else isinstance(v, numbers.Real)
    if isinstance(v, bool) or not ok:
        raise error(BAD_FIELD, f"{where}: expected {'an integer' if integer else 'a number'}, got {type(v).__name__}")
    x: float
    if integer:
        x = int(v)
    else:
        try:
            x = float(v)  # ints too: some encoders (JSON, JavaScript msgpack) write 1.0 as 1
        except OverflowError:  # a Python int beyond float range
            raise error(NON_FINITE, f"{where}: overflows a float") from None
        if not math.isfinite(x):
            raise error(NON_FINITE, f"{where}: must be finite, got {x}")
    if positive and x <= 0:
        _out_of_range(error, where, "> 0", x)
    if nonneg and x < 0:
        _out_of_range(error, where, ">= 0", x)
    if above is not None and x <= above:
        _out_of_range(error, where, f"> {above:g}", x)
    if lo is not None and x < lo:
        _out_of_range(error, where, f">= {lo:g}", x)
    if hi is not None and x > hi:
        _out_of_range(error, where, f"<= {hi:g}", x)
    return x


def _out_of_range(error: Error, where: str, rule: str, x: float) -> None:
    raise error(OUT_OF_RANGE, f"{where}: must be {rule}, got {x:g}")


def text(v: Any, where: str, *, error: Error = Invalid) -> str:
    """A string."""
    if not isinstance(v, str):
        raise error(BAD_FIELD, f"{where}: expected a string, got {type(v).__name__}")
    return v


def identifier(v: Any, where: str, *, error: Error = Invalid) -> str:
    """An id: 1 to 64 ASCII letters, digits, '_' or '-' (robots, tasks, regions, team and node names)."""
    if not ID_RE.fullmatch(text(v, where, error=error)):
        raise error(BAD_ID, f"{where}: not an id of 1 to {MAX_ID_LEN} ASCII letters, digits, '_' or '-'")
    return v


def choice(v: Any, where: str, choices: Collection[str], *, error: Error = Invalid) -> str:
    """One of `choices`."""
    if text(v, where, error=error) not in choices:
        raise error(OUT_OF_RANGE, f"{where}: not one of {', '.join(sorted(choices))}")
    return v


def array(
    v: Any, where: str, *, error: Error = Invalid, length: int | None = None, max_items: int | None = None
) -> list:
    """A list (or tuple, or numpy array) of `length` items, at most `max_items`."""
    if hasattr(v, "tolist") and not isinstance(v, (str, bytes)):
        v = v.tolist()  # numpy arrays, for a sending side's convenience
    if not isinstance(v, (list, tuple)):
        raise error(BAD_FIELD, f"{where}: expected an array, got {type(v).__name__}")
    if max_items is not None and len(v) > max_items:
        raise error(BAD_SHAPE, f"{where}: has {len(v)} items, at most {max_items} allowed")
    if length is not None and len(v) != length:
        raise error(BAD_SHAPE, f"{where}: expected {length} items, got {len(v)}")
    return list(v)


def vector(
    v: Any,
    where: str,
    length: int | None = None,
    *,
    error: Error = Invalid,
    max_items: int | None = None,
    **bounds: Any,
) -> tuple[float, ...]:
    """An array of `length` numbers, each checked by `number(**bounds)`; item k is named where[k]."""
    items = array(v, where, error=error, length=length, max_items=max_items)
    return tuple(number(x, f"{where}[{k}]", error=error, **bounds) for k, x in enumerate(items))


def required(table: dict, key: str, where: str = "", *, error: Error = Invalid) -> Any:
    """table[key], or a MISSING_FIELD error naming where+key."""
    if key not in table:
        raise error(MISSING_FIELD, f"{where}{key}: missing")
    return table[key]


def known_keys(
    table: dict, allowed: Collection[str], where: str = "", *, error: Error = Invalid, word: str = "key"
) -> None:
    """No key outside `allowed`: an EXTRA_FIELD error naming the first unknown one and the allowed ones."""
    extra = sorted(str(k) for k in table if k not in allowed)
    if extra:
        raise error(EXTRA_FIELD, f"{where}{extra[0]}: unknown {word} (allowed: {', '.join(sorted(allowed))})")
