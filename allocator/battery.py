"""The persistification barrier (docs/method.md sec. 13): a robot's charge kept above what it needs to reach
a station, as one hard row of its QP, and the charging state that holds it at the station until charged.

With E the charge, q the station and d = ||p - q||, the barrier is

    h_E = E - reserve - drain_idle stall - c (d - radius / 2)_+,    c = D / v_r  (J/m),
    D = drain_idle + drain_per_input ||u_max||   (stall: the time it may stand stopped on the way, its watchdog),

v_r = RETURN_SHARE * min(u_max) the speed the budget assumes for the way back. Away from the station
E' >= -D for every input in the box, so dh_E/dt + gain h_E >= 0 holds whenever

    -c e . w >= D - gain h_E,    e = (p - q) / d             (the row Lb . w >= rb)

and within half the station's radius (inside the disk where E' = charge_rate >= 0) no row is needed. Pure functions of floats and
small arrays: the allocator evaluates them for its robots every step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mrta.sim.battery import Battery, Station
from mrta.sim.lazy import np  # numpy at first use: an agent reads scenarios without it

RETURN_SHARE = 0.5  # of the slowest axis' limit: the speed the energy budget of the way back assumes
# of a station's radius: the barrier's home, inside the disk where the battery charges, so that a robot
# skimming the edge of that disk (charging inside, draining outside) is inside the barrier's rows
HOME_SHARE = 0.5
# m from a station: within it a robot queued behind another drops its row (it waits, pulled only gently by
# its charge task) instead of driving home at v_r, which pushed the charging robot out of the station's disk
# or held two robots off it together (persistent.toml); twice the safety radius
QUEUE_DISTANCE = 0.35
FORECAST_PASSES = 8  # of the forecast's fixed point (_forecast): r2's lead of r1 within 3 % at r1's commit
REACH_SHARE = 1.0 - 1e-3  # a violated barrier (h_E < 0) asks at most this share of the most the box allows


@dataclass(frozen=True)
class BarrierRow:
    """Lb . w >= rb (Lb (2,), rb: J/s; rb = -inf: no row), with the barrier's value h (J) and station index."""

    Lb: tuple[float, float]
    rb: float
    h: float
    station: int


NO_ROW = BarrierRow((0.0, 0.0), -math.inf, math.inf, -1)


def drain_bound(battery: Battery, u_max: Sequence[float]) -> float:
    """D (J/s): the most the battery drains per second for any input in the box |w_k| <= u_max_k."""
    return battery.drain_idle + battery.drain_per_input * math.hypot(u_max[0], u_max[1])


def per_metre(battery: Battery, u_max: Sequence[float]) -> float:
    """c (J/m): the energy the way back costs per metre at the budgeted speed v_r."""
    return drain_bound(battery, u_max) / (RETURN_SHARE * min(u_max))


def margin(battery: Battery) -> float:
    """reserve + drain_idle stall (J): what the barrier keeps in hand on arrival, the stops on the way included."""
    return battery.reserve + battery.drain_idle * battery.stall


def needed(battery: Battery, p: Sequence[float], station: Station, u_max: Sequence[float]) -> float:
    """margin + c (d - radius / 2)_+: the least charge (J) from which the barrier still brings the robot home."""
    d = math.hypot(p[0] - station.x, p[1] - station.y)
    return margin(battery) + per_metre(battery, u_max) * max(d - HOME_SHARE * station.radius, 0.0)


def station_time(
    battery: Battery, charge: float, p: Sequence[float], station: Station, u_max: Sequence[float]
) -> float:
    """T (s): how long a robot committed to `station` keeps it busy from now on: its way home at v_r and its
    charge up to `leave`, the way's drain included. Driving home at v_r or faster and charging, dT/dt <= -1."""
    if battery.charge_rate <= 0.0:
        return 0.0  # a battery that does not drain never charges
    way = max(math.hypot(p[0] - station.x, p[1] - station.y) - HOME_SHARE * station.radius, 0.0)
    way /= RETURN_SHARE * min(u_max)
    return way + max(battery.leave - charge + drain_bound(battery, u_max) * way, 0.0) / battery.charge_rate


def best_station(
    battery: Battery, charge: float, p: Sequence[float], stations: Sequence[Station], u_max: Sequence[float],
    waits: Sequence[float],
) -> int:  # fmt: skip
    """The station whose way there and wait (waits[k], s: the robots queued there) cost the least charge,
    the nearest among equals; -1 without stations."""
    if not stations:
        return -1

    def cost(k: int) -> tuple[float, float]:
        return needed(battery, p, stations[k], u_max) + battery.drain_idle * waits[k], _distance(p, stations[k])

    return min(range(len(stations)), key=cost)


def _queues(
    batteries: Sequence[Battery | None],
    charges: Sequence[float | None],
    points: np.ndarray,
    u_max: Sequence[Sequence[float]],
    stations: Sequence[Station],
    charging: Sequence[int],
    order: Sequence[int],
) -> list[list[tuple[int, float]]]:
    """Per station, its committed robots in turn, [(robot, T (s): station_time)]: the one within the station's
    radius first (it charges), then the others in the order they committed."""
    queues: list[list[tuple[bool, int, float, int]]] = [[] for _ in stations]
    for i, k in enumerate(charging):
        b, e = batteries[i], charges[i]
        if k >= 0 and b is not None and e is not None:
            t = station_time(b, e, points[i], stations[k], u_max[i])
            queues[k].append((not _inside(points[i], stations[k]), order[i], t, i))
    return [[(i, t) for _, _, t, i in sorted(q)] for q in queues]


def _distance(p: Sequence[float], s: Station) -> float:
    return math.hypot(p[0] - s.x, p[1] - s.y)


def _inside(p: Sequence[float], s: Station) -> bool:
    return _distance(p, s) <= s.radius


def ahead(queue: Sequence[tuple[int, float]], i: int, p: Sequence[float], station: Station) -> float:
    """The wait (s) of robot i at output point p for a station with `queue`: the time of the robots queued
    before it (all, when it is not in the queue); none within the station's radius (it charges now)."""
    if _inside(p, station):
        return 0.0
    total = 0.0
    for j, t in queue:
        if j == i:
            break
        total += t
    return total


def _forecast(
    batteries: Sequence[Battery | None],
    charges: Sequence[float | None],
    points: np.ndarray,
    u_max: Sequence[Sequence[float]],
    stations: Sequence[Station],
    charging: Sequence[int],
    queues: Sequence[Sequence[tuple[int, float]]],
) -> list[dict[int, float]]:
    """Per station, the robots not yet committed that are heading to it (the station they would pick), {robot:
    lead (s)}: lead = (T_j - tau_j)_+, T_j its station time and tau_j the soonest it can commit (its barrier,
    the others' leads in its wait, down to D / gain at the most drain D). The lead grows to T_j as the commit
    nears, so a robot counts in the queue's wait before it commits and its commit adds nothing at once. The
    leads and the barriers they lower are a fixed point (tau falls as leads grow): FORECAST_PASSES passes."""
    leads: list[dict[int, float]] = [{} for _ in stations]
    for _ in range(FORECAST_PASSES):
        nxt: list[dict[int, float]] = [{} for _ in stations]
        for j, (b, e) in enumerate(zip(batteries, charges)):
            if b is None or e is None or charging[j] >= 0 or not stations or drain_bound(b, u_max[j]) <= 0.0:
                continue  # committed, no battery, or one that never drains (it never commits)
            d = drain_bound(b, u_max[j])
            waits = [_wait(q, lead, j, points[j], st) for q, lead, st in zip(queues, leads, stations)]
            k = best_station(b, e, points[j], stations, u_max[j], waits)
            h = e - b.drain_idle * waits[k] - needed(b, points[j], stations[k], u_max[j])
            lead = station_time(b, e, points[j], stations[k], u_max[j]) - max(h - d / b.gain, 0.0) / d
            if lead > 0.0 and not _inside(points[j], stations[k]):
                nxt[k][j] = lead
        leads = nxt
    return leads


def _wait(
    queue: Sequence[tuple[int, float]], leads: Mapping[int, float], i: int, p: Sequence[float], s: Station
) -> float:
    """The wait (s) a robot not committed budgets at station s: the committed queue's, and the leads of the
    other robots heading there (docs/method.md sec. 13, the forecast queue)."""
    if _inside(p, s):
        return 0.0
    return ahead(queue, i, p, s) + sum(t for j, t in leads.items() if j != i)


def barrier_row(
    battery: Battery,
    charge: float,
    p: Sequence[float],
    stations: Sequence[Station],
    u_max: Sequence[float],
    k: int,
    going: bool = False,
) -> BarrierRow:
    """The barrier's row for the robot at output point p (m) with `charge` (J), towards station k; `going`
    (a charging robot on its way): the row at min(h, 0), approach at least at v_r."""
    if k < 0:
        return NO_ROW
    s = stations[k]
    dx, dy = p[0] - s.x, p[1] - s.y
    d = math.hypot(dx, dy)
    h = charge - needed(battery, p, s, u_max)
    if d <= HOME_SHARE * s.radius:
        return BarrierRow((0.0, 0.0), -math.inf, h, k)
    c = per_metre(battery, u_max)
    Lb = (-c * dx / d, -c * dy / d)
    reach = abs(Lb[0]) * u_max[0] + abs(Lb[1]) * u_max[1]  # the most Lb . w can be in the box
    rb = min(drain_bound(battery, u_max) - battery.gain * (min(h, 0.0) if going else h), REACH_SHARE * reach)
    return BarrierRow(Lb, rb, h, k)


def binds(row: BarrierRow, u_max: Sequence[float]) -> bool:
    """Whether some input in the box violates the row (else the box implies it and it changes nothing)."""
    return row.rb > -(abs(row.Lb[0]) * u_max[0] + abs(row.Lb[1]) * u_max[1])


def next_charging(battery: Battery, charge: float, h: float, u_max: Sequence[float], was: bool, held: bool) -> bool:
    """Whether the robot is charging this step: its top task fixed to its station's charge task, and its row
    asking it home at least at the budgeted speed v_r. It starts when the barrier begins to bind for a
    robot at rest (h <= D / gain), or the step after the search gave it the charge task (`held`), and lasts
    until its charge reaches `leave` (it charges within the station's radius, and waits near it while
    another robot charges there)."""
    if charge >= battery.leave:
        return False
    return was or held or h <= drain_bound(battery, u_max) / battery.gain


def rows_array(rows: Sequence[BarrierRow]) -> np.ndarray:
    """(N, 3): [Lb_x, Lb_y, rb] per robot (rb = -inf: none), Problem.barrier's layout."""
    return np.array([[*r.Lb, r.rb] for r in rows], dtype=float).reshape(len(rows), 3)


def check_reachable(
    battery: Battery, start: Sequence[float], stations: Sequence[Station], u_max: Sequence[float], where: str
) -> None:
    """ValueError "<where>start: ..." when the battery cannot bring the robot from its start to any station."""
    if not stations:
        raise ValueError(f"{where}battery: a robot with a battery needs a charge task (a station)")
    best = min(needed(battery, start, s, u_max) for s in stations)
    if battery.start < best:
        raise ValueError(
            f"{where}battery.start: {battery.start:g} J cannot reach a station "
            f"(the nearest needs {best:g} J: reserve, drain_idle x stall and {per_metre(battery, u_max):.3g} J/m)"
        )


@dataclass
class TeamBatteries:
    """One step's battery terms for the team: Problem.barrier (N, 3), Problem.allowed (N, M) and each
    robot's station while it charges (-1: not charging), with the barriers' values h (J; inf: none) and the
    waits they budget (s)."""

    barrier: np.ndarray
    allowed: np.ndarray
    charging: list[int]
    h: list[float]
    wait: list[float]


def team_batteries(
    batteries: Sequence[Battery | None],
    charges: Sequence[float | None],
    points: np.ndarray,
    u_max: Sequence[Sequence[float]],
    station_cols: Sequence[int],
    stations: Sequence[Station],
    n_tasks: int,
    held: Sequence[int],
    charging: Sequence[int],
    order: Sequence[int] | None = None,
) -> TeamBatteries:
    """The battery terms of a step: robot i has `batteries[i]` (None: no battery) at charge `charges[i]` (J;
    None: no reading), output point points[i], box u_max[i], last top task held[i] (a column, -1: none) and last
    charging station charging[i] (-1: none), committed as order[i] (smaller: earlier; default i); station k is
    task column station_cols[k]. A robot without a battery or a reading may not take a charge task; a charging
    robot may take only its station's. The barrier budgets the wait at the robot's station (`wait`, s): the
    time of the robots committed there before it, drained at drain_idle (docs/method.md sec. 13)."""
    n = len(batteries)
    allowed = np.ones((n, n_tasks), dtype=bool)
    allowed[:, list(station_cols)] = False
    queues = _queues(batteries, charges, points, u_max, stations, charging, order or range(n))
    leads = _forecast(batteries, charges, points, u_max, stations, charging, queues)
    rows, hs, now, waits = [NO_ROW] * n, [math.inf] * n, [-1] * n, [0.0] * n
    for i, (b, e) in enumerate(zip(batteries, charges)):
        if b is None or e is None:
            continue
        if held[i] in station_cols:
            k = station_cols.index(held[i])
        elif charging[i] >= 0:
            k = charging[i]
        else:
            waits_k = [_wait(q, lead, i, points[i], st) for q, lead, st in zip(queues, leads, stations)]
            k = best_station(b, e, points[i], stations, u_max[i], waits_k)
        waits[i] = 0.0 if k < 0 else ahead(queues[k], i, points[i], stations[k])
        if k >= 0 and charging[i] < 0:
            waits[i] = _wait(queues[k], leads[k], i, points[i], stations[k])
        net = e - b.drain_idle * waits[i]  # the charge left for the way once the wait is paid
        row = barrier_row(b, net, points[i], stations, u_max[i], k)
        if next_charging(b, e, row.h, u_max[i], charging[i] >= 0, held[i] in station_cols):
            now[i] = k
            allowed[i] = False
            allowed[i, station_cols[k]] = True
            row = barrier_row(b, net, points[i], stations, u_max[i], k, going=True)
            front = not queues[k] or queues[k][0][0] == i
            if not front and _distance(points[i], stations[k]) < QUEUE_DISTANCE:
                row = BarrierRow((0.0, 0.0), -math.inf, row.h, k)  # it waits: no push into the robot ahead
        else:
            allowed[i, list(station_cols)] = True
        rows[i] = row if binds(row, u_max[i]) else NO_ROW
        hs[i] = row.h
    return TeamBatteries(rows_array(rows), allowed, now, hs, waits)


class Persistence:
    """A team's batteries across steps: `step` gives team_batteries' terms and remembers who charges where."""

    def __init__(self, batteries: Mapping[str, Battery]):
        self.batteries = dict(batteries)  # by robot id, and by kind (a robot not named: a guest's)
        self.charging: dict[str, int] = {}  # robot -> the station (among the charge tasks) it charges at
        self.order: dict[str, int] = {}  # robot -> when it committed to its station (its place in the queue)
        self.commits = 0

    def step(
        self,
        ids: Sequence[str],
        models: Sequence[Any],
        points: np.ndarray,
        charges: Sequence[float | None] | None,
        held: Sequence[int],
        tasks: Sequence[Any],
    ) -> TeamBatteries | None:
        """The step's terms for robots `ids` (their models, output points, charges and last top tasks) over the
        task set `tasks`; None when no task is a charge task."""
        cols = [m for m, task in enumerate(tasks) if task.kind == "charge"]
        if not cols:
            return None
        power = team_batteries(
            [self.batteries.get(rid) or self.batteries.get(m.kind) for rid, m in zip(ids, models)],
            list(charges) if charges is not None else [None] * len(ids),
            points,
            [[m.output_speed_limit] * 2 for m in models],
            cols,
            [tasks[m].place for m in cols],
            len(tasks),
            held,
            [self.charging.get(rid, -1) for rid in ids],
            [self.order.get(rid, self.commits + i) for i, rid in enumerate(ids)],
        )
        charging = {rid: k for rid, k in zip(ids, power.charging) if k >= 0}
        for rid, k in charging.items():
            if self.charging.get(rid) != k:
                self.order[rid], self.commits = self.commits, self.commits + 1
        self.charging = charging
        self.order = {rid: self.order[rid] for rid in charging}
        return power
