"""One robot's own barrier filter in plain floats, its QP solved exactly in closed form: the agent's.

`create_robot_filter(...)` returns `robot_fn(model, x, u_nominal, others=()) -> (u, info)`: the team filter's
rows that involve this robot (mrta.sim.filter_rows) in its output-point velocity w = J u: a pair and a body
row per robot heard (its measured velocity taken for the coming interval, plus a tolerance), its four wall
rows and its box |u| <= u_max. A command within the box that passes every row comes back unchanged, the very
object (docs/protocol.md sec. 4.2); any other is replaced by the minimiser of ||w - w_nom||^2 over the rows
(`solve_qp2`); none feasible, non-finite data or a singular J: zero velocity.

Why a second implementation beside the PIQP reference (mrta.sim.robot_reference; tests/sim/test_robot_filter.py
holds the two to 1e-9): an agent filters every command of its robot at 30 Hz, and numpy and PIQP would cost
its process memory and CPU for a problem with two unknowns (docs/performance.md sec. 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from mrta.sim.filter_rows import (
    FEASIBLE,
    FLAT,
    PAIR_TOLERANCE,
    WALL_TOLERANCE,
    FilterRows,
    Row,
    box_rows,
    in_w,
    wall_margin,
)
from mrta.sim.kinds import RobotModel

FAR_BEYOND = 1e3  # x the input limits: a command beyond is clipped to them before any arithmetic


def solve_qp2(
    w_nom: tuple[float, float], rows: Sequence[Row], feasible: float = FEASIBLE
) -> tuple[float, float] | None:
    """argmin ||w - w_nom||^2 over w in R^2 subject to a0 w0 + a1 w1 <= b for every row (a0, a1, b), |a| = 1;
    None when no point satisfies every row.

    Exact, by enumerating active sets: the minimiser is w_nom, the projection of w_nom onto one violated row's
    line, or the meeting point of two rows' lines (more active rows in the plane meet at the same point). Each
    feasible candidate costs at least the optimum and the objective is strictly convex, so the cheapest
    feasible candidate is the minimiser: no iterations, no tolerance beyond rounding. The caller drops the rows
    no input in the box can violate first (they are never active): a crowd costs a handful of candidates."""
    wx, wy = w_nom
    cands = []
    for a0, a1, b in rows:
        v = a0 * wx + a1 * wy - b
        if v > 0.0:  # violated: its projection may be the answer
            cands.append((v * v, wx - v * a0, wy - v * a1))
    for k in range(len(rows)):
        a0, a1, b = rows[k]
        for c0, c1, d in rows[k + 1 :]:
            det = a0 * c1 - a1 * c0
            if abs(det) < 1e-12:
                continue  # parallel lines: no vertex
            x, y = (b * c1 - a1 * d) / det, (a0 * d - c0 * b) / det
            cands.append(((x - wx) * (x - wx) + (y - wy) * (y - wy), x, y))  # never ** (it raises on overflow)
    cands.sort()
    for _, x, y in cands:
        if all(a0 * x + a1 * y <= b + feasible for a0, a1, b in rows):
            return x, y
    return None


def _own_rows(
    rows_of: FilterRows,
    model: RobotModel,
    x: Sequence[float],
    J: Sequence[float],
    c: Sequence[float],
    others: Sequence[Any],
    pair_tolerance: float,
    wall_tolerance: float,
    info: dict[str, Any],
) -> tuple[list[Row], list[Row]]:
    """Robot i's rows for its own filter: (rows a . w <= b on its output point, body rows g . u <= b on the centres,
    in its input u; those no input moves, |g| <= FLAT, left out). `others` (m_j, x_j, pdot_j, cdot_j)."""
    lim, d_i, radius = model.input_limits, rows_of.d_of(model.kind), model.body_radius
    p, centre, (K, k), rows, body = model.point(x), model.centre(x), model.centre_map(x), [], []
    offset, d_wall = math.dist(p, centre), max(d_i, rows_of.wall(model.kind))
    for m_j, x_j, pdot_j, cdot_j in others:
        row = rows_of.pair(p, J, c, lim, d_i, m_j, x_j)
        if row is not None:
            info["n_pairs"] += 1
            nx, ny, rhs = row
            # team row -e.(w_i - w_j) <= rhs with w_j the other's measured velocity
            rows.append((-nx, -ny, rhs - (nx * pdot_j[0] + ny * pdot_j[1]) + pair_tolerance))
        row = rows_of.body_pair(centre, (K, k), lim, d_i, radius, offset, m_j, x_j)
        if row is not None:  # -e.(K u_i - c_j') <= rhs
            (nx, ny, rhs), g = row, (-(row[0] * K[0] + row[1] * K[2]), -(row[0] * K[1] + row[1] * K[3]))
            body.append((*g, rhs - (nx * cdot_j[0] + ny * cdot_j[1]) + pair_tolerance))
    margin = wall_margin(rows_of.boundary_margin, model, x, p)
    rows += [(n0, n1, rhs + wall_tolerance) for n0, n1, rhs in rows_of.walls(p, J, c, lim, d_wall, margin)]
    return rows, [g for g in body if math.hypot(g[0], g[1]) > FLAT]


def create_robot_filter(
    pair_tolerance: float = PAIR_TOLERANCE, wall_tolerance: float = WALL_TOLERANCE, **params: Any
) -> Callable[..., tuple[Any, dict[str, Any]]]:
    """One robot's own barrier filter: `robot_fn(model, x, u_nominal, others=()) -> (u, info)`.

    params: the rows' (mrta.sim.filter_rows.FilterRows: radius, gains, margins, ...), the team filter's;
    `others` holds (model_j, x_j, pdot_j, cdot_j) for the robots heard, pdot_j and cdot_j their measured
    output-point and body-centre velocities. u is `u_nominal` itself when it passes, else a tuple; info
    {"status": "ok" | "fallback", "reason", "corrected", "n_pairs", "clipped" (a command beyond FAR_BEYOND x
    the limits, clipped to them first)}. Total: any float input gives a finite input within the limits, never
    an exception. The reference, solved by PIQP: mrta.sim.robot_reference.
    """
    rows_of = FilterRows(**params)
    if not (pair_tolerance >= 0.0 and wall_tolerance >= 0.0):
        raise ValueError("tolerances must be >= 0")

    def robot_fn(model: RobotModel, x: Any, u_nominal: Any, others: Sequence[Any] = ()) -> tuple[Any, dict[str, Any]]:
        info: dict[str, Any] = {"status": "ok", "reason": "", "corrected": False, "n_pairs": 0, "clipped": False}
        if len(u_nominal) != 2 or len(x) != model.n_state:
            raise ValueError(f"u ({len(u_nominal)},), x ({len(x)},) for a {model.kind}")
        u0, u1 = float(u_nominal[0]), float(u_nominal[1])
        if not (math.isfinite(u0) and math.isfinite(u1) and all(math.isfinite(v) for v in x)):
            return _stop(info, "non-finite state or command")
        lim = model.input_limits
        if not (abs(u0) <= FAR_BEYOND * lim[0] and abs(u1) <= FAR_BEYOND * lim[1]):
            # far outside the box no input is "nearer" it in any useful sense, and its squares overflow: clip first
            u0, u1 = min(max(u0, -lim[0]), lim[0]), min(max(u1, -lim[1]), lim[1])
            info["clipped"] = True
            u_nominal = (u0, u1)
        try:
            J, c = model.point_map(x)
            rows, body = _own_rows(rows_of, model, x, J, c, others, pair_tolerance, wall_tolerance, info)
        except (OverflowError, ZeroDivisionError, ValueError):  # ValueError: cos(inf) of a neighbour's heading
            return _stop(info, "non-finite constraint data")
        if not all(math.isfinite(v) for row in (*rows, *body) for v in row):
            return _stop(info, "non-finite constraint data")
        w0, w1 = J[0] * u0 + J[1] * u1, J[2] * u0 + J[3] * u1
        if not (math.isfinite(w0) and math.isfinite(w1)):
            return _stop(info, "non-finite constraint data")
        if (
            abs(u0) <= lim[0]
            and abs(u1) <= lim[1]
            and all(a0 * w0 + a1 * w1 <= b for a0, a1, b in rows)
            and all(g0 * u0 + g1 * u1 <= b for g0, g1, b in body)
        ):
            return u_nominal, info
        return _correct((w0, w1), J, lim, rows, body, info)

    return robot_fn


def _stop(info: dict[str, Any], reason: str) -> tuple[tuple[float, float], dict[str, Any]]:
    info.update(status="fallback", reason=reason, corrected=True)
    return (0.0, 0.0), info


def _correct(
    w_nom: tuple[float, float],
    J: Sequence[float],
    lim: Sequence[float],
    rows: list[tuple[float, float, float]],
    body: list[tuple[float, float, float]],
    info: dict[str, Any],
) -> tuple[tuple[float, float], dict[str, Any]]:
    """The QP's answer for a command that failed a row: the nearest input in w that passes them all."""
    box = box_rows(J, lim)
    if box is None:
        return _stop(info, "singular output map")
    box_w, inv = box
    rows = rows + in_w(body, inv)
    # a row no input inside the box can violate is never active: drop it (solve_qp2)
    rows = [
        (a0, a1, b)
        for a0, a1, b in rows
        if not b >= (abs(a0 * J[0] + a1 * J[2]) * lim[0] + abs(a0 * J[1] + a1 * J[3]) * lim[1]) * (1.0 + 1e-9) + 1e-12
    ]
    w = solve_qp2(w_nom, rows + box_w)
    if w is None:
        return _stop(info, "QP infeasible")
    info["corrected"] = True
    v = (inv[0] * w[0] + inv[1] * w[1], inv[2] * w[0] + inv[3] * w[1])
    # rounding sits within ~1e-16 of the box: clip so limit checks pass
    return (min(max(v[0], -lim[0]), lim[0]), min(max(v[1], -lim[1]), lim[1])), info
