"""A robot's battery (docs/method.md sec. 13): its parameters and one true step of its charge.

The charge E (J) obeys, over one control period,

    E' = charge_rate                                   while the output point is within a station's radius
    E' = -(drain_idle + drain_per_input * ||w||)       elsewhere, w = dp/dx g(x) u the output point's velocity

(u the applied, clipped input), clipped to [0, capacity]. The simulated world and an agent's simulated
body step it with `charge_step`, in plain floats, so both discharge bit for bit alike. A scenario
states a battery as `battery = { capacity = ..., ... }` on a robot, or once for every robot in a
top-level `[battery]` table (a robot's own keys override it); `Battery.from_table` is its parser.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from mrta import validate

# keys of a battery table; reserve, leave and gain default from capacity (below)
KEYS = ("capacity", "start", "drain_idle", "drain_per_input", "charge_rate", "reserve", "leave", "gain", "stall")
CAPACITY_MAX = 1e9  # J
RATE_MAX = 1e6  # J/s and J/m
RESERVE_SHARE = 0.05  # default reserve: this share of the capacity
GAIN = 0.2  # 1/s, the barrier's default class-K gain
# s a robot may stand stopped on its way to a station (its watchdog: commands late on a loaded host); the barrier
# keeps drain_idle times it in hand (docs/method.md sec. 13); by default none (5 s cost persistent.toml its target)
STALL = 0.0
STALL_MAX = 1e4  # s


@dataclass(frozen=True)
class Battery:
    """One robot's battery: J, J/s and J/m; `reserve` is what the barrier keeps in hand on arrival at a
    station, `leave` the charge at which a charging robot returns to work, `gain` the barrier's 1/s, `stall` the
    time (s) the barrier budgets for the robot standing stopped on its way (drain_idle x stall more in hand)."""

    capacity: float
    start: float
    drain_idle: float = 0.0  # J/s, whatever the robot does
    drain_per_input: float = 0.0  # J/m: J/s per m/s of the output point's commanded speed
    charge_rate: float = 0.0  # J/s while at a station
    reserve: float = 0.0
    leave: float = 0.0
    gain: float = GAIN
    stall: float = 0.0

    @classmethod
    def from_table(cls, table: Any, where: str, base: dict[str, Any] | None = None) -> Battery:
        """The battery of a scenario table (keys KEYS; `base`: the team's [battery] table, overridden key by
        key); validate.Invalid naming the key."""
        if not isinstance(table, dict):
            raise validate.Invalid(validate.BAD_FIELD, f"{where.rstrip('.')}: expected a table {{ capacity = ... }}")
        validate.known_keys(table, set(KEYS), where)
        t = {**(base or {}), **table}

        def num(key: str, default: float | None = None, **bounds: Any) -> float:
            if key not in t and default is not None:
                return default
            return float(validate.number(validate.required(t, key, where), where + key, **bounds))

        capacity = num("capacity", positive=True, hi=CAPACITY_MAX)
        b = cls(
            capacity=capacity,
            start=num("start", capacity, nonneg=True, hi=capacity),
            drain_idle=num("drain_idle", 0.0, nonneg=True, hi=RATE_MAX),
            drain_per_input=num("drain_per_input", 0.0, nonneg=True, hi=RATE_MAX),
            charge_rate=num("charge_rate", 0.0, nonneg=True, hi=RATE_MAX),
            reserve=num("reserve", RESERVE_SHARE * capacity, nonneg=True, hi=capacity),
            leave=num("leave", capacity, positive=True, hi=capacity),
            gain=num("gain", GAIN, positive=True, hi=1e3),
            stall=num("stall", STALL, nonneg=True, hi=STALL_MAX),
        )
        if b.leave <= b.reserve:
            raise validate.Invalid(
                validate.OUT_OF_RANGE, f"{where}leave: {b.leave:g} J must be above reserve ({b.reserve:g} J)"
            )
        if b.leave <= b.reserve + b.drain_idle * b.stall:
            raise validate.Invalid(
                validate.OUT_OF_RANGE,
                f"{where}stall: reserve plus drain_idle x stall ({b.reserve + b.drain_idle * b.stall:g} J) must be "
                f"below leave ({b.leave:g} J)",
            )
        if b.charge_rate == 0.0 and (b.drain_idle > 0 or b.drain_per_input > 0):
            raise validate.Invalid(
                validate.OUT_OF_RANGE, f"{where}charge_rate: a battery that drains needs a charge_rate > 0 J/s"
            )
        return b


@dataclass(frozen=True)
class Station:
    """Where a battery charges: within `radius` (m) of the point (x, y) (a `charge` task's station)."""

    x: float
    y: float
    radius: float


def at_station(p: Sequence[float], stations: Sequence[Station]) -> int:
    """The index of the station whose radius holds output point p, or -1."""
    for k, s in enumerate(stations):
        if math.hypot(p[0] - s.x, p[1] - s.y) <= s.radius:
            return k
    return -1


def charge_step(
    battery: Battery, charge: float, p: Sequence[float], w: Sequence[float], dt: float, stations: Sequence[Station]
) -> float:
    """E after one period dt (s) from E = `charge` with the output point at p (m) commanded at w (m/s)."""
    if at_station(p, stations) >= 0:
        rate = battery.charge_rate
    else:
        rate = -(battery.drain_idle + battery.drain_per_input * math.hypot(w[0], w[1]))
    return min(battery.capacity, max(0.0, charge + rate * dt))


def body_charge_step(
    model: Any,
    battery: Battery,
    charge: float,
    x: Sequence[float],
    u: Sequence[float],
    dt: float,
    stations: Sequence[Station],
) -> float:
    """charge_step for a robot at state x (its kind's `model`) applying the clipped input u over dt."""
    J, _ = model.point_map(x)
    w = (J[0] * u[0] + J[1] * u[1], J[2] * u[0] + J[3] * u[1])
    return charge_step(battery, charge, model.point(x), w, dt, stations)
