"""Waiting at an occupied station (docs/method.md sec. 13): the barrier budgets the wait, the station serves one
robot at a time and the others queue near it without pushing.

The embedded run: two robots, one station, both low (the second would arrive while the first charges); with
the wait in its barrier neither charge reaches zero, and without it (the same run, the wait taken as 0) the
second runs out: the budget is what saves it. The pure parts against their definitions, written here again.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mrta.allocator import battery as barrier
from mrta.allocator.battery import QUEUE_DISTANCE, station_time, team_batteries
from mrta.config.scenario import parse_scenario
from mrta.run.embedded import run_embedded
from mrta.run.trace import robot_series
from mrta.sim.battery import Battery, Station

STATION = Station(0.0, -0.6, 0.08)


def _two_low(duration: float = 40.0, stall: float = 0.0) -> dict:
    """r1 (20 J, near the station) must charge soon; r2 (31 J, farther) too, while r1 still charges. `stall`: the
    barrier's margin for stops (0: the wait budget alone)."""
    battery = {"robots": "all", "capacity": 60.0, "drain_idle": 1.0, "drain_per_input": 2.0, "charge_rate": 4.0}
    battery["stall"] = stall
    return {
        "name": "station_wait",
        "description": "two robots, one station, both low",
        "duration": duration,
        "dt": 0.033,
        "gamma": {"gain": 0.2},
        "battery": {**battery, "reserve": 2.0, "gain": 1.0},
        "robots": [
            {"id": "r1", "kind": "unicycle", "x": -0.3, "y": -0.2, "theta": 0.0, "battery": {"start": 20.0}},
            {"id": "r2", "kind": "unicycle", "x": 0.3, "y": 0.3, "theta": 3.14, "battery": {"start": 31.0}},
        ],
        "tasks": [
            {"id": "work", "goal": [0.0, 0.6], "pi_star": 1.0},
            {"id": "station", "kind": "charge", "station": [STATION.x, STATION.y]},
        ],
    }


def _least_charges(**kw) -> dict:
    sc = parse_scenario(_two_low(**kw), "station_wait")
    data = run_embedded(sc, "baseline").trace.arrays()
    return {r: float(np.min(robot_series(data, r)["charge"])) for r in ("r1", "r2")}


def test_two_low_robots_at_one_station_both_keep_their_reserve(monkeypatch):
    """With no stall margin (stall = 0) the wait budget alone, the queue forecast before the first robot commits,
    keeps both charges at or above the reserve (2 J); the same run with the wait left out runs the second out."""
    least = _least_charges()
    assert least["r1"] >= 2.0 and least["r2"] >= 2.0, least
    monkeypatch.setattr(barrier, "ahead", lambda *args: 0.0)  # the same run with the wait left out
    monkeypatch.setattr(barrier, "_forecast", lambda *args: [{} for _ in args[4]])
    unbudgeted = _least_charges()
    assert unbudgeted["r2"] == 0.0, unbudgeted


def test_the_queue_is_forecast_before_the_first_robot_commits():
    """r1 near the station is about to commit, r2 is farther and fuller: the wait r2 budgets the step before r1
    commits is already nearly r1's station time, so r1's commit does not make r2's
    barrier jump (it did, by the whole 20.9 s of r1's stay, when the queue held only committed robots)."""
    b = _battery()
    points = np.array([[-0.3, -0.2], [0.3, 0.3]])

    def terms(e1: float, committed: bool = False):
        held, charging = ([1, 0], [0, -1]) if committed else ([0, 0], [-1, -1])
        return team_batteries([b] * 2, [e1, 45.0], points, [U] * 2, [1], [STATION], 2, held, charging)

    lo, hi = 0.0, 60.0  # r1 commits at lo, not at hi: bisect to r1's commit level
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if terms(mid).charging[0] == 0 else (lo, mid)
    before, after = terms(hi), terms(lo, committed=True)
    assert before.charging == [-1, -1] and terms(lo).charging == [0, -1]
    t1 = station_time(b, lo, points[0], STATION, U)
    # the lead is a fixed point found in FORECAST_PASSES passes: within 5 % of the stay at the commit
    assert 0.95 * t1 <= before.wait[1] <= t1 and after.wait[1] == pytest.approx(t1, abs=1e-6)
    assert before.h[1] - after.h[1] <= 0.05 * b.drain_idle * t1
    assert terms(59.0).wait[1] == 0.0  # far from its commit r1 has no lead: r2 budgets nothing for it


def _battery(**kw) -> Battery:
    base = dict(capacity=60.0, start=60.0, drain_idle=1.0, drain_per_input=2.0, charge_rate=4.0, reserve=2.0)
    return Battery(**{**base, "leave": 60.0, **kw})


U = (0.2, 0.2)


def test_station_time_is_the_way_home_and_the_charge_to_leave():
    b = _battery()
    p = (0.0, 0.4)  # 1 m from the station
    way = (1.0 - STATION.radius / 2) / (0.5 * min(U))
    drain = b.drain_idle + b.drain_per_input * math.hypot(*U)
    assert station_time(b, 20.0, p, STATION, U) == pytest.approx(way + (60.0 - 20.0 + drain * way) / 4.0)
    assert station_time(b, 60.0, (0.0, -0.6), STATION, U) == 0.0


def test_a_robot_behind_another_budgets_its_time_and_waits_without_a_push():
    """r0 charges at the station; r1 committed after it budgets r0's station time, and near the station it has
    no row (it waits); r2, not committed, budgets both: its barrier is the plain one less drain_idle times the
    wait."""
    b = _battery()
    points = np.array([[0.0, -0.58], [0.0, -0.6 + QUEUE_DISTANCE - 0.05], [1.0, 0.0]])
    charges = [30.0, 25.0, 40.0]
    args = ([b] * 3, charges, points, [U] * 3, [1], [STATION], 2, [1, 1, 0], [0, 0, -1])
    terms = team_batteries(*args, order=[0, 1, 2])
    t0, t1 = (station_time(b, charges[i], points[i], STATION, U) for i in (0, 1))
    assert terms.wait == pytest.approx([0.0, t0, t0 + t1])  # r2 would queue behind both
    plain = team_batteries([b], charges[2:], points[2:], [U], [1], [STATION], 2, [0], [-1])  # r2 alone
    assert terms.h[2] == pytest.approx(plain.h[0] - b.drain_idle * (t0 + t1))
    assert terms.barrier[1, 2] == -math.inf and terms.charging[1] == 0
    far = team_batteries(*args[:2], points + [[0.0, 0.0], [0.0, 0.3], [0.0, 0.0]], *args[3:], order=[0, 1, 2])
    assert far.barrier[1, 2] > 0  # farther out it drives home at v_r at least
    # r0 is in the disk: it waits for nobody, whoever committed first
    swapped = team_batteries(*args, order=[1, 0, 2])
    assert swapped.wait[0] == 0.0 and swapped.wait[1] == pytest.approx(t0)
