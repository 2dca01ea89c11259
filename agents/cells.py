"""The arena's neighbourhood cells: square cells of CELL metres, the squares [i s, (i+1) s) x [j s, (j+1) s).

In real time each robot puts a copy of its state on the key of the cell its output point is in
(mrta/<team>/near/<i>/<j>/<robot>, mrta.wire.Keys.near), and its guard subscribes to the cells that meet a disc
around its own output point (agents/guard.py says which disc and why): so it hears its neighbours and not
the whole team. Pure functions; the sender and every receiver compute a point's cell with the same one.
"""

from __future__ import annotations

import math

CELL = 0.25  # m: 13 x 8 cells on the 3.2 x 2 m arena; a guard's ~0.7 m disc meets ~31 of them in the arena
# A cell is kept if its square is within radius + SLACK of the centre: a point's cell comes from a rounded
# division (p / CELL), so a point a few ulps outside its square's exact bounds is still in the cell that
# named it, and the disc's test must not lose that cell by the same few ulps.
SLACK = 1e-9


def cell_of(p, size: float = CELL) -> tuple[int, int]:
    """The cell (i, j) holding output point p = (x, y)."""
    return math.floor(p[0] / size), math.floor(p[1] / size)


def cells_within(c, radius: float, size: float = CELL, box=None) -> frozenset[tuple[int, int]]:
    """Every cell whose square meets the closed disc of `radius` around point c (so every point within
    `radius` of c is in one of them); with box = (x_min, x_max, y_min, y_max), only the cells of its points
    (no robot can be beyond a wall: the others would hold nobody)."""
    r = radius + SLACK
    (i0, j0), (i1, j1) = cell_of((c[0] - r, c[1] - r), size), cell_of((c[0] + r, c[1] + r), size)
    if box is not None:
        (bi0, bj0), (bi1, bj1) = cell_of((box[0], box[2]), size), cell_of((box[1], box[3]), size)
        i0, j0, i1, j1 = max(i0, bi0), max(j0, bj0), min(i1, bi1), min(j1, bj1)
    out = []
    for i in range(i0, i1 + 1):
        dx = max(i * size - c[0], 0.0, c[0] - (i + 1) * size)  # the centre's distance to the square, along x
        for j in range(j0, j1 + 1):
            dy = max(j * size - c[1], 0.0, c[1] - (j + 1) * size)
            if dx * dx + dy * dy <= r * r:
                out.append((i, j))
    return frozenset(out)
