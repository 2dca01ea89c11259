"""A cheap test that the robot's own filter passes a command unchanged, tried before the filter builds its rows.

`clear_test(rows, model, models)` returns `clear(x, u, others) -> bool` for mrta.sim.robot_filter's `robot_fn(model,
x, u, others)`: True only if that filter would return `u` itself. Each of the filter's rows (docs/protocol.md sec.
4.2) has a right-hand side "allowed(B, D, M, C, S)" that is at least B - M clamp(1 - D/band, 0, 1) + C whenever the
clearance D >= 0 (the recovery branch and the floor only raise it), and C, the drift, is zero for every kind here
(checked; else the test always says False). So the test evaluates each row's left-hand side exactly as the filter
does and compares it with that lower bound, without the supports, maps and candidates the filter builds:
a few flops per neighbour instead of a pair and a body row (docs/performance.md sec. 17). It checks a body row
for every neighbour, also where the filter leaves it out, and says False on any clearance below zero, any
value that is not finite and any arithmetic error: then the filter decides. tests/agents/test_clear.py holds it
to the filter on wide seeded families.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from mrta.sim.filter_rows import BODY_BAND, BODY_SLACK, PAIR_TOLERANCE, WALL_TOLERANCE, FilterRows, wall_margin

SLACK = 1e-9  # m/s kept below each bound: the filter's own arithmetic may round the same row differently


def _drift_free(models) -> bool:
    for m in models:
        x = m.pose_state(0.3, -0.2, 0.7)
        if m.point_map(x)[1] != (0.0, 0.0) or m.centre_map(x)[1] != (0.0, 0.0):
            return False
    return True


def clear_test(
    rows: FilterRows,
    model,
    models: dict,
    pair_tolerance: float = PAIR_TOLERANCE,
    wall_tolerance: float = WALL_TOLERANCE,
) -> Callable[[Sequence[float], Sequence[float], Sequence[Any]], bool]:
    """The test for robot `model` (its kind's filter with FilterRows `rows`, the tolerances the filter's);
    models: kind -> model of every kind it may hear (for their margins and body radii)."""
    if not _drift_free((model, *models.values())):
        return lambda x, u, others: False
    r, k, band, arena = rows.safety_radius, rows.barrier_gain, rows.band, rows.arena
    gamma, b_gain = rows.gamma, rows.b_gain
    lim, d_i, radius = model.input_limits, rows.d_of(model.kind), model.body_radius
    d_wall = max(d_i, rows.wall(model.kind))
    margin_of = {kind: d_i + rows.d_of(kind) for kind in models}
    body_r = {kind: radius + m.body_radius + BODY_SLACK for kind, m in models.items()}
    tol_p, tol_w = pair_tolerance - SLACK, wall_tolerance - SLACK

    def bound(dist: float, r_min: float, margin: float, band: float) -> float:
        """A pair or body row's least right-hand side at distance `dist` kept `r_min` apart, plus its tolerance;
        -inf inside the barrier or when not finite (the filter stops on a row that is not finite)."""
        clearance = dist - r_min
        if not clearance >= 0.0:
            return -math.inf
        b = gamma(dist * dist - r_min * r_min, k) / (2.0 * dist) - margin * max(1.0 - clearance / band, 0.0) + tol_p
        return b if b - b == 0.0 else -math.inf

    def clear(x: Sequence[float], u: Sequence[float], others: Sequence[Any]) -> bool:
        u0, u1 = u[0], u[1]
        if not (abs(u0) <= lim[0] and abs(u1) <= lim[1] and all(math.isfinite(v) for v in x)):
            return False
        try:
            J, _ = model.point_map(x)
            (K, _), p, c = model.centre_map(x), model.point(x), model.centre(x)
            w0, w1 = J[0] * u0 + J[1] * u1, J[2] * u0 + J[3] * u1
            v0, v1 = K[0] * u0 + K[1] * u1, K[2] * u0 + K[3] * u1  # the body centre's velocity
            m_w = wall_margin(rows.boundary_margin, model, x, p)
            for n0, n1, dw in (
                (1.0, 0.0, arena.x_max - m_w - p[0]),
                (-1.0, 0.0, p[0] - arena.x_min - m_w),
                (0.0, 1.0, arena.y_max - m_w - p[1]),
                (0.0, -1.0, p[1] - arena.y_min - m_w),
            ):
                b = gamma(dw, b_gain) - d_wall * max(1.0 - dw / band, 0.0) + tol_w if dw >= 0.0 else -math.inf
                if not (b - b == 0.0 and n0 * w0 + n1 * w1 <= b):
                    return False
            for m_j, x_j, pdot, cdot in others:
                q, cj, margin = m_j.point(x_j), m_j.centre(x_j), margin_of[m_j.kind]
                ex, ey = p[0] - q[0], p[1] - q[1]
                dist = math.sqrt(ex * ex + ey * ey)
                if not (
                    dist > 0.0 and -(ex * (w0 - pdot[0]) + ey * (w1 - pdot[1])) / dist <= bound(dist, r, margin, band)
                ):
                    return False
                ex, ey = c[0] - cj[0], c[1] - cj[1]
                dist = math.sqrt(ex * ex + ey * ey)
                if not (
                    dist > 0.0
                    and -(ex * (v0 - cdot[0]) + ey * (v1 - cdot[1])) / dist
                    <= bound(dist, body_r[m_j.kind], margin, BODY_BAND)
                ):
                    return False
        except (OverflowError, ZeroDivisionError, ValueError):
            return False
        return True

    return clear
