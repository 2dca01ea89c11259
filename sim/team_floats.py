"""A small team's rows in plain floats (the team filter's first path up to FLOAT_CHECK_UP_TO robots).

Up to a few robots, building the team's rows by the robots' own arithmetic (mrta.sim.filter_rows.FilterRows)
costs less than the small numpy operations of mrta.sim.team_rows; the two paths are held together by
tests/sim/test_safety_clusters.py.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np

from mrta.sim.filter_rows import FLAT, FilterRows, box_rows, wall_margin
from mrta.sim.kinds import RobotModel
from mrta.sim.safety_qp import _Rows

# A sparse row (i, g_i, j, g_j, rhs): g_i . w_i + g_j . w_j <= rhs (mrta.sim.safety_qp._Rows, one at a time)
Sparse = tuple[int, tuple[float, float], int, tuple[float, float], float]
Inverse = tuple[float, float, float, float]  # J^-1, row by row


def float_rows(
    rows_of: FilterRows, models: Sequence[RobotModel], xs: Sequence[np.ndarray], u_nom: np.ndarray
) -> Literal[True] | tuple[_Rows, np.ndarray, list[Inverse]] | None:
    """The team's rows in plain floats, by the robots' own arithmetic (mrta.sim.filter_rows.FilterRows): True when
    the nominal inputs pass every row and the box (they are then the QP's optimum), else (rows with the box
    rows, w_nom (n, 2), J^-1 per robot) for the QP; None when a row is not finite or a J is singular (the
    numpy rows decide).

    The pair row -e.(w_i - w_j) <= a_ij is checked as the numpy rows' lhs adds it up, (-e.w_i) + (e.w_j);
    a decision at a row's rounding edge is harmless either way: the QP's answer is then within rounding of
    u_nom (tests/sim/test_safety_clusters.py holds the two paths together).
    """
    states, inputs = [x.tolist() for x in xs], u_nom.tolist()
    maps = [m.point_map(x) for m, x in zip(models, states)]
    w = [(J[0] * u0 + J[1] * u1, J[2] * u0 + J[3] * u1) for (J, _), (u0, u1) in zip(maps, inputs)]
    lims = [m.input_limits for m in models]
    safe = all(abs(u0) <= l0 and abs(u1) <= l1 for (u0, u1), (l0, l1) in zip(inputs, lims))
    rows: list[Sparse] = []
    try:
        for i, (m, x, (J, c)) in enumerate(zip(models, states, maps)):
            p, d_i, (wx, wy) = m.point(x), rows_of.d_of(m.kind), w[i]
            for j in range(i + 1, len(models)):
                row = rows_of.pair(p, J, c, lims[i], d_i, models[j], states[j])
                if row is not None:
                    nx, ny, rhs = row
                    rows.append((i, (-nx, -ny), j, (nx, ny), rhs))
                    safe = safe and (-nx * wx + -ny * wy) + (nx * w[j][0] + ny * w[j][1]) <= rhs
            margin = wall_margin(rows_of.boundary_margin, m, x, p)
            for n0, n1, rhs in rows_of.walls(p, J, c, lims[i], max(d_i, rows_of.wall(m.kind)), margin):
                rows.append((i, (n0, n1), i, (0.0, 0.0), rhs))
                safe = safe and n0 * wx + n1 * wy <= rhs
        body, body_safe = _float_body_rows(rows_of, models, states, inputs)
    except (OverflowError, ZeroDivisionError):
        return None
    if not all(math.isfinite(row[-1]) for row in rows) or not all(math.isfinite(row[-1]) for row in body):
        return None
    if safe and body_safe:
        return True
    invs: list[Inverse] = []  # the box's rows and J^-1 per robot
    for i, ((J, _), lim) in enumerate(zip(maps, lims)):
        box = box_rows(J, lim)
        if box is None:
            return None
        for n0, n1, rhs in box[0]:
            rows.append((i, (n0, n1), i, (0.0, 0.0), rhs))
        invs.append(box[1])
    for i, (g0, g1), j, (k0, k1), rhs in body:  # g . u_i + k . u_j <= rhs in w (u = J^-1 w), a unit row
        inv, inv_j = invs[i], invs[j]
        a0, a1 = g0 * inv[0] + g1 * inv[2], g0 * inv[1] + g1 * inv[3]
        b0, b1 = k0 * inv_j[0] + k1 * inv_j[2], k0 * inv_j[1] + k1 * inv_j[3]
        norm = math.sqrt((a0 * a0 + a1 * a1) + (b0 * b0 + b1 * b1))
        rows.append((i, (a0 / norm, a1 / norm), j, (b0 / norm, b1 / norm), rhs / norm))
    a, ga, b, gb, h = zip(*rows)
    return _Rows(np.array(a), np.array(ga), np.array(b), np.array(gb), np.array(h)), np.array(w), invs


def _float_body_rows(
    rows_of: FilterRows,
    models: Sequence[RobotModel],
    states: Sequence[Sequence[float]],
    inputs: Sequence[Sequence[float]],
) -> tuple[list[Sparse], bool]:
    """The team's body rows in plain floats, (i, g_i, j, g_j, rhs): g_i . u_i + g_j . u_j <= rhs in the inputs,
    those no input moves left out; and whether the inputs `inputs` satisfy them all."""
    rows: list[Sparse] = []
    safe = True
    cmaps = [m.centre_map(x) for m, x in zip(models, states)]
    for i, (m, x, (K, k)) in enumerate(zip(models, states, cmaps)):
        c, lim = m.centre(x), m.input_limits
        for j in range(i + 1, len(models)):
            d_i, offset = rows_of.d_of(m.kind), math.dist(m.point(x), c)
            row = rows_of.body_pair(c, (K, k), lim, d_i, m.body_radius, offset, models[j], states[j])
            if row is not None:
                (nx, ny, rhs), L = row, cmaps[j][0]
                g, g_j = (
                    (-(nx * K[0] + ny * K[2]), -(nx * K[1] + ny * K[3])),
                    (nx * L[0] + ny * L[2], nx * L[1] + ny * L[3]),
                )
                rows.append((i, g, j, g_j, rhs))
    rows = [r for r in rows if math.hypot(*r[1]) > FLAT or math.hypot(*r[3]) > FLAT]
    for i, g, j, g_j, rhs in rows:
        u, u_j = inputs[i], inputs[j]
        safe = safe and (g[0] * u[0] + g[1] * u[1]) + (g_j[0] * u_j[0] + g_j[1] * u_j[1]) <= rhs
    return rows, safe
