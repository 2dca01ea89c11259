"""A pair's infeasibility decided in closed form (compiled): the best Farkas multipliers of a 2-variable LP.

The pair is feasible iff some u in the box meets the rows Lg_j . u >= b_j (`feasibility`), and infeasible
iff some y >= 0 has f(y) = y . b - |y Lg| . u_max > 0. f is concave, piecewise linear and homogeneous, its
pieces cut by the two planes (y Lg)_c = 0, so its best ratio to the scale y . (|b| + |Lg| u_max) is reached
on a ray with at most three rows (Helly's theorem in the plane): one row; two rows whose column c cancels
(y = (|a_kc|, |a_jc|)); three rows with y Lg = 0 (y their columns' cross product, one sign). Rows the whole
box meets take part in no minimal certificate and are skipped. Enumerating these rays decides the pair up
to rounding: the best one is checked with the same margin as `feasibility.farkas_holds`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy", nogil=True)  # as in pair_dual

# A certificate must beat its rounding error by this much, relative to the rows' magnitudes.
MARGIN_REL = 1e-9


@_jit
def _ratio(
    Lg: np.ndarray, b: np.ndarray, um: np.ndarray, idx: tuple[int, int, int], y: tuple[float, float, float]
) -> float:
    """(y . b - |y Lg| . u_max) / (y . (|b| + |Lg| u_max)) for y on up to three rows (idx -1: unused)."""
    v0 = v1 = yb = scale = 0.0
    for k in range(3):
        j, yj = idx[k], y[k]
        if j < 0 or yj == 0.0:
            continue
        v0 += yj * Lg[j, 0]
        v1 += yj * Lg[j, 1]
        yb += yj * b[j]
        scale += yj * (abs(b[j]) + abs(Lg[j, 0]) * um[0] + abs(Lg[j, 1]) * um[1])
    if not scale > 0.0:
        return -np.inf
    return float((yb - abs(v0) * um[0] - abs(v1) * um[1]) / scale)


@_jit
def _det(Lg: np.ndarray, j: int, k: int) -> float:
    return float(Lg[j, 0] * Lg[k, 1] - Lg[j, 1] * Lg[k, 0])


@_jit
def best_certificate(Lg: np.ndarray, b: np.ndarray, um: np.ndarray, live: np.ndarray, y_out: np.ndarray) -> float:
    """The best ratio f(y) / scale(y) over the candidate rays (y_out: its y, length M); stops at the first that
    clears MARGIN_REL. live (M,) is work space. A ratio above MARGIN_REL proves the rows infeasible in the box;
    one clearly below 0 says they are feasible; -inf: no row cuts the box (feasible)."""
    M = b.shape[0]
    n = 0
    for j in range(M):
        y_out[j] = 0.0
        if b[j] > -(abs(Lg[j, 0]) * um[0] + abs(Lg[j, 1]) * um[1]):  # some corner of the box misses row j
            live[n] = j
            n += 1
    best, bi, by = -np.inf, (-1, -1, -1), (0.0, 0.0, 0.0)
    for p in range(n):
        j = int(live[p])
        q = _ratio(Lg, b, um, (j, -1, -1), (1.0, 0.0, 0.0))
        if q > best:
            best, bi, by = q, (j, -1, -1), (1.0, 0.0, 0.0)
    for p in range(n):
        if best > MARGIN_REL:
            break
        j = int(live[p])
        for p2 in range(p + 1, n):
            k = int(live[p2])
            for c in range(2):
                if Lg[j, c] * Lg[k, c] < 0.0:
                    yy = (abs(Lg[k, c]), abs(Lg[j, c]), 0.0)
                    q = _ratio(Lg, b, um, (j, k, -1), yy)
                    if q > best:
                        best, bi, by = q, (j, k, -1), yy
    for p in range(n):
        if best > MARGIN_REL:
            break
        j = int(live[p])
        for p2 in range(p + 1, n):
            k = int(live[p2])
            for p3 in range(p2 + 1, n):
                h = int(live[p3])
                y0, y1, y2 = _det(Lg, k, h), _det(Lg, h, j), _det(Lg, j, k)
                if y0 <= 0.0 and y1 <= 0.0 and y2 <= 0.0:
                    y0, y1, y2 = -y0, -y1, -y2
                if y0 >= 0.0 and y1 >= 0.0 and y2 >= 0.0:
                    q = _ratio(Lg, b, um, (j, k, h), (y0, y1, y2))
                    if q > best:
                        best, bi, by = q, (j, k, h), (y0, y1, y2)
    for k in range(3):
        if bi[k] >= 0:
            y_out[bi[k]] = by[k]
    return best


@_jit
def pair_infeasible(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    dmax: float,
    tau: float,
    b: np.ndarray,
    live: np.ndarray,
    y: np.ndarray,
) -> bool:
    """Whether the pair (rows g, r, top task m) is proven infeasible: b_n = r_n - dmax, b_m = r_m - tau
    (`feasibility.half_planes`); b, live, y (M,) are work space."""
    for n in range(r.shape[0]):
        b[n] = r[n] - (tau if n == m else dmax)
    return best_certificate(g, b, um, live, y) > MARGIN_REL
