"""The persistification barrier (mrta.allocator.battery, docs/method.md sec. 13) against an independent check.

The check shares no code with the barrier's: a robot that spends as much as it can (it drives away from
the station as fast as its box and the barrier's row allow, the admissible input found by enumerating
the vertices of the 2-D feasible polygon) and a battery integrated here from the model's definition.
With the row in its QP the robot's charge never reaches 0, over a wide seeded family of batteries,
boxes, stations and starts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta.allocator.battery import barrier_row, binds, needed, per_metre
from mrta.allocator.miqp import solve
from mrta.allocator.problem import Problem
from mrta.sim.battery import Battery, Station


def worst_admissible(Lb, rb, u_max, away):
    """argmax away . w over {|w_k| <= u_max_k, Lb . w >= rb}: the best vertex of that polygon (None if empty)."""
    ux, uy = u_max
    corners = [(sx * ux, sy * uy) for sx in (-1, 1) for sy in (-1, 1)]
    cands = list(corners)
    if math.isfinite(rb):
        for k, lim in ((0, ux), (1, uy)):  # the row's line Lb . w = rb across each pair of box edges
            for v in (-lim, lim):
                j = 1 - k
                if abs(Lb[j]) > 1e-15:
                    other = (rb - Lb[k] * v) / Lb[j]
                    w = [0.0, 0.0]
                    w[k], w[j] = v, other
                    cands.append(tuple(w))
    ok = [w for w in cands if abs(w[0]) <= ux + 1e-12 and abs(w[1]) <= uy + 1e-12]
    if math.isfinite(rb):
        ok = [w for w in ok if Lb[0] * w[0] + Lb[1] * w[1] >= rb - 1e-12]
    return max(ok, key=lambda w: away[0] * w[0] + away[1] * w[1]) if ok else None


batteries = st.builds(
    lambda cap, idle, per, rate, gain, res: Battery(
        capacity=cap,
        start=cap,
        drain_idle=idle,
        drain_per_input=per,
        charge_rate=rate,
        reserve=res * cap,
        leave=cap,
        gain=gain,
    ),
    st.floats(1.0, 1000.0),
    st.floats(0.0, 5.0),
    st.floats(0.0, 20.0),
    st.floats(0.1, 50.0),
    st.floats(0.05, 2.0),
    st.floats(0.01, 0.3),
)
points = st.tuples(st.floats(-1.5, 1.5), st.floats(-0.9, 0.9))


@settings(max_examples=60, deadline=None)
@given(batteries, points, points, st.floats(0.05, 0.3), st.floats(0.05, 0.3), st.floats(0.0, 1.0))
def test_with_the_row_the_worst_robot_never_runs_out(battery, p0, q, ux, uy, share):
    """From any charge at or above the barrier's need, a robot driving away as hard as the row lets it keeps
    a positive charge (integrated here: E' = -(idle + per_input ||w||), + charge_rate at the station)."""
    u_max = (ux, uy)
    station = Station(q[0], q[1], 0.08)
    need = needed(battery, p0, station, u_max)
    if need > battery.capacity:
        return  # no start can reach the station: refused at load (test below)
    e = need + share * (battery.capacity - need)
    p = list(p0)
    dt = 0.01
    for _ in range(3000):
        row = barrier_row(battery, e, p, [station], u_max, 0)
        d = math.hypot(p[0] - q[0], p[1] - q[1])
        away = ((p[0] - q[0]) / d, (p[1] - q[1]) / d) if d > 0 else (1.0, 0.0)
        w = worst_admissible(row.Lb, row.rb if binds(row, u_max) else -math.inf, u_max, away)
        assert w is not None, "the row left no admissible input"
        inside = d <= station.radius
        rate = battery.charge_rate if inside else -(battery.drain_idle + battery.drain_per_input * math.hypot(*w))
        e = min(battery.capacity, e + rate * dt)
        assert e > 0.0, (e, p)
        p = [p[0] + w[0] * dt, p[1] + w[1] * dt]


def test_zero_drain_leaves_the_robot_free():
    b = Battery(capacity=10.0, start=3.0, reserve=1.0, leave=10.0)
    row = barrier_row(b, 3.0, (1.0, 0.5), [Station(-1.0, -0.5, 0.08)], (0.2, 0.2), 0)
    assert per_metre(b, (0.2, 0.2)) == 0.0 and row.h == pytest.approx(2.0) and not binds(row, (0.2, 0.2))


def test_a_robot_at_the_station_has_no_row():
    b = Battery(capacity=10.0, start=0.5, drain_idle=1.0, charge_rate=1.0, reserve=1.0, leave=10.0)
    row = barrier_row(b, 0.5, (0.03, 0.0), [Station(0.0, 0.0, 0.08)], (0.2, 0.2), 0)
    assert row.rb == -math.inf and not binds(row, (0.2, 0.2))


def test_the_search_obeys_the_hard_row_and_gives_up_the_task_it_forbids():
    """Robot 0's task 0 lies at +x, its hard row forbids any +x motion: the search must give it task 1
    (at -x); the answer meets the row, and without the row it would have taken task 0."""
    Lg = np.array([[[2.0, 0.0], [-2.0, 0.0]], [[2.0, 0.0], [-2.0, 0.0]]])
    r = np.full((2, 2), 0.05)
    s = np.ones((2, 2))
    u_max = np.full((2, 2), 0.2)
    free = solve(Problem.build(Lg, r, s, u_max, [0.5, 0.5], prev_top=[0, 1]), seed_top=[0, 1])
    barrier = np.array([[-1.0, 0.0, 0.05], [0.0, 0.0, -np.inf]])
    bound = solve(Problem.build(Lg, r, s, u_max, [0.5, 0.5], barrier=barrier), seed_top=[0, 1])
    assert free.top.tolist() == [0, 1] and bound.status == "optimal"
    assert bound.top[0] == 1 and -bound.u[0, 0] >= 0.05 - 1e-6


def test_a_disallowed_top_task_is_never_taken():
    Lg = np.array([[[2.0, 0.0], [-2.0, 0.0]]])
    allowed = np.array([[False, True]])
    sol = solve(Problem.build(Lg, [[0.01, 0.1]], [[1.0, 1.0]], [[0.2, 0.2]], [1.0, 0.0], allowed=allowed))
    assert sol.top.tolist() == [1]
