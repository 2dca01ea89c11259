"""The driver seam: which Body an agent drives, chosen by name (`mrta agent --body NAME --body-option KEY=VALUE`).

A body is made by a factory with the signature

    factory(scenario, robot_id, **options) -> Body

(agents/body.py defines the Body protocol; docs/driver.md is the driver author's guide). NAME is
- a built-in: `sim` (the simulated robot, the default) or `ros2` (a ROS 2 robot: agents/ros2.py);
- `module:factory`, e.g. `my_driver.bodies:turtlebot`;
- a name registered by an installed package in the entry-point group `mrta.bodies`:
      [project.entry-points."mrta.bodies"]
      turtlebot = "my_driver.bodies:turtlebot"

Options arrive as strings (`KEY=VALUE` on the command line); `parse_options` turns numbers and
booleans into Python values, so factories get `watchdog=0.1`, not `"0.1"`.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable

from mrta.errors import UserError

ENTRY_POINT_GROUP = "mrta.bodies"
BUILTIN = {"sim": "mrta.agents.body:sim_body", "ros2": "mrta.agents.ros2:ros2_body"}


class BodyError(UserError):
    """A body that cannot be made: unknown name, bad option, a driver that failed to start."""


def parse_options(pairs) -> dict:
    """["k=v", ...] -> {k: value}: int, float, true/false, else the string. A repeated key is an error."""
    out: dict = {}
    for pair in pairs or ():
        key, sep, raw = pair.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise BodyError(f"--body-option {pair!r}: expected KEY=VALUE with KEY a Python identifier")
        if key in out:
            raise BodyError(f"--body-option {key}: given twice")
        out[key] = _value(raw.strip())
    return out


def _value(raw: str):
    if raw.lower() in ("true", "false"):
        return raw.lower() == "true"
    for cast in (int, float):
        try:
            v = cast(raw)
        except ValueError:
            continue
        if isinstance(v, float) and not math.isfinite(v):
            break  # "nan"/"inf" stay strings: never a non-finite number into a driver
        return v
    return raw


def find_factory(name: str) -> Callable:
    """The factory for a body name: built-in, `module:factory`, or an `mrta.bodies` entry point."""
    target = BUILTIN.get(name)
    if target is None and ":" not in name:
        from importlib.metadata import entry_points  # only for a name not built in: it costs an agent ~1.3 MB

        found = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
        if not found:
            known = sorted(set(BUILTIN) | {ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})
            raise BodyError(f"--body {name}: unknown body (known: {', '.join(known)}; or give module:factory)")
        try:
            return found[0].load()
        except Exception as exc:
            raise BodyError(f"--body {name}: cannot load {found[0].value}: {type(exc).__name__}: {exc}") from exc
    module, _, attr = (target or name).partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except ImportError as exc:
        hint = " (install the extra: pip install 'mrta[ros2]')" if name == "ros2" else ""
        raise BodyError(f"--body {name}: cannot import {module}: {exc}{hint}") from exc
    except AttributeError as exc:
        raise BodyError(f"--body {name}: {module} has no {attr!r}") from exc
    if not callable(factory):
        raise BodyError(f"--body {name}: {module}:{attr} is not callable")
    return factory


def make_body(name: str, scenario, robot_id: str, options: dict | None = None):
    """factory(scenario, robot_id, **options), with the driver's own errors turned into one-line BodyErrors."""
    factory = find_factory(name)
    try:
        return factory(scenario, robot_id, **(options or {}))
    except TypeError as exc:  # an unknown option, in the factory's own words
        raise BodyError(f"--body {name}: {exc}") from exc
    except (ValueError, OSError, RuntimeError) as exc:
        raise BodyError(f"--body {name}: {exc}") from exc
