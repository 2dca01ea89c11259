"""Command-line flags checked as they are parsed: numbers within the range a run can finish, host names.

A bad value is one line naming its flag (`mrta run: error: argument --steps: ...`), exit status 2, before any
work (mrta.run.args.Parser).
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import re

MAX_STEPS = 1_000_000  # a run's steps: the scenario's duration / dt, or --steps
MAX_SECONDS = 86_400.0  # any duration or timeout given in seconds: one day
MAX_SEED = 2**32 - 1  # numpy's seeds
HOST_LABEL = re.compile(r"(?!-)[A-Za-z0-9-]{1,63}(?<!-)")


def bounded(kind: type, lo: float, hi: float, *, above: bool = False):
    """An argparse type: `kind` (int or float), finite, in [lo, hi] ((lo, hi] with `above`)."""

    def parse(text: str):
        try:
            v = kind(text)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}") from None
        if not math.isfinite(v) or v < lo or v > hi or (above and v == lo):
            show = str if kind is int else "{:g}".format
            raise argparse.ArgumentTypeError(
                f"must be {'>' if above else '>='} {show(lo)} and <= {show(hi)}, got {text[:40]}"
            )
        return v

    return parse


def seconds(hi: float = MAX_SECONDS):
    """A duration or timeout flag in seconds: > 0 and at most `hi`."""
    return bounded(float, 0.0, hi, above=True)


STEPS = bounded(int, 1, MAX_STEPS)
SEED = bounded(int, 0, MAX_SEED)
PORT = bounded(int, 1, 65535)


def is_host(text: str) -> bool:
    """An IP address or a DNS host name (RFC 1123 labels of letters, digits and '-', at most 253 characters)."""
    try:
        ipaddress.ip_address(text)
        return True
    except ValueError:
        pass
    name = text[:-1] if text.endswith(".") else text
    return 0 < len(name) <= 253 and all(HOST_LABEL.fullmatch(label) for label in name.split("."))


def host(text: str) -> str:
    """An argparse type: a host name or an IP address."""
    if not is_host(text):
        raise argparse.ArgumentTypeError("not a host name or an IP address")
    return text
