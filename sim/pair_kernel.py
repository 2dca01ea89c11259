"""The team filter's pair, body and wall rows in one compiled pass: mrta.sim.team_rows' arithmetic, row by row.

At 16 robots a row's numpy operations work on arrays of a dozen rows, so their per-call cost was most of the
filter's time (docs/performance.md sec. 4). These kernels do the same operations in the same order on each
row, so their rows are the numpy expressions' bit for bit, zeros' signs included (tests/sim/test_pair_kernel.py
holds them to it): an array's x**2 is x * x and its h**3 libm's pow (math.pow here), np.hypot is libm's
hypot, an einsum or matrix product adds up from +0, and np.maximum / np.minimum / np.clip keep a NaN.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrta.sim.filter_rows import SUPPORT_SLACK

_jit = njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _max(a: float, b: float) -> float:
    """np.maximum of two floats (a NaN wins)."""
    return a if (a >= b or a != a) else b


@_jit
def _min(a: float, b: float) -> float:
    """np.minimum of two floats (a NaN wins)."""
    return a if (a <= b or a != a) else b


@_jit
def _gamma(h: float, gain: float, cubic: bool) -> float:
    # The Robotarium's cube: negligible far from the boundary (out of the task controller's way) and flat as
    # h -> 0, so the allowed approach speed falls smoothly to zero and an Euler step does not overshoot. The
    # linear gain (cubic=False) brakes from far away, or with gain*dt > 1 jumps the barrier: small gains only.
    return gain * math.pow(h, 3.0) if cubic else gain * h


@_jit
def _support(J: np.ndarray, u_lim: np.ndarray, r: int, n0: float, n1: float) -> float:
    """max over the box |u| <= u_lim of n^T J_r u: robot r's top output speed along n = (n0, n1)."""
    s0 = J[r, 0, 0] * n0 + J[r, 1, 0] * n1
    s1 = J[r, 0, 1] * n0 + J[r, 1, 1] * n1
    out: float = abs(s0) * u_lim[r, 0] + abs(s1) * u_lim[r, 1]
    return out


@_jit
def _allowed(
    barrier: float,
    clearance: float,
    margin: float,
    drift: float,
    support: float,
    recovery_speed: float,
    recovery_gain: float,
    band: float,
) -> float:
    """The right-hand side of a row "input's approach speed <= allowed".

    barrier: gamma(h) / |dh/dp|, the plain Robotarium bound; clearance: metres outside the barrier (< 0
    inside); margin: the worst push along the row; drift: the modelled drift's share; support: the fastest
    the row's robots can move away along it.
    """
    # Inside the barrier the cube is almost flat: escalate linearly with the penetration instead, up to
    # recovery_speed, so a push larger than the margin is held at (push - margin) / recovery_gain.
    allowed = _min(barrier, recovery_gain * clearance) if clearance < 0.0 else barrier
    allowed = _max(allowed, -recovery_speed)
    # The margin comes on top (inside the radius too), fading out within `band` so it does not brake robots
    # far apart.
    weight = _min(_max(1.0 - clearance / band, 0.0), 1.0)
    allowed = allowed - margin * weight + drift
    if np.isfinite(recovery_speed):
        # Never more than the robots can produce along the row: one row alone always has a solution.
        allowed = _max(allowed, -(1.0 - SUPPORT_SLACK) * support)
    return allowed


@_jit
def wall_rows(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    inside: np.ndarray,
    margin: np.ndarray,
    walls: np.ndarray,
    gain: float,
    cubic: bool,
    recovery_speed: float,
    recovery_gain: float,
    band: float,
) -> np.ndarray:
    """team_rows.boundary_blocks' right-hand sides (4 n,): per robot, towards x_max, x_min, y_max, y_min.

    walls: (x_min, x_max, y_min, y_max); inside: how far each output point stays inside them. The drift's
    share -c . n_k is added up from zero, as the numpy rows' matrix product does (a zero drift is +0)."""
    n = p.shape[0]
    h = np.empty(4 * n)
    x_min, x_max, y_min, y_max = walls[0], walls[1], walls[2], walls[3]
    for a in range(n):
        bm, px, py, ca, cb = inside[a], p[a, 0], p[a, 1], -c[a, 0], -c[a, 1]
        top_x = abs(J[a, 0, 0]) * u_lim[a, 0] + abs(J[a, 0, 1]) * u_lim[a, 1]
        top_y = abs(J[a, 1, 0]) * u_lim[a, 0] + abs(J[a, 1, 1]) * u_lim[a, 1]
        dists = ((x_max - bm) - px, (px - x_min) - bm, (y_max - bm) - py, (py - y_min) - bm)
        drifts = (
            (0.0 + ca * 1.0) + cb * 0.0,
            (0.0 + ca * -1.0) + cb * 0.0,
            (0.0 + ca * 0.0) + cb * 1.0,
            (0.0 + ca * 0.0) + cb * -1.0,
        )
        tops = (top_x, top_x, top_y, top_y)
        for k in range(4):
            d = dists[k]
            h[4 * a + k] = _allowed(
                _gamma(d, gain, cubic), d, margin[a], drifts[k], tops[k], recovery_speed, recovery_gain, band
            )
    return h


@_jit
def pair_rows(
    p: np.ndarray,
    c: np.ndarray,
    J: np.ndarray,
    u_lim: np.ndarray,
    margin: np.ndarray,
    radii: np.ndarray,
    use_radii: bool,
    safety_radius: float,
    safety_radius_sq: float,
    gain: float,
    cubic: bool,
    pair_radius: float,
    recovery_speed: float,
    recovery_gain: float,
    band: float,
    drop_redundant: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(i, j, e_hat (R, 2), rhs): team_rows.pair_blocks' rows -e_hat . (w_i - w_j) <= rhs, in its order;
    safety_radius_sq: Python's safety_radius**2 (libm's pow, which the kernel's own r * r may not equal)."""
    n = p.shape[0]
    m = n * (n - 1) // 2
    rows_i, rows_j = np.empty(m, np.int64), np.empty(m, np.int64)
    e_hat, rhs = np.empty((m, 2)), np.empty(m)
    reach = np.empty(n)
    for a in range(n):
        reach[a] = (
            (np.hypot(J[a, 0, 0], J[a, 1, 0]) * u_lim[a, 0] + np.hypot(J[a, 0, 1], J[a, 1, 1]) * u_lim[a, 1])
            + margin[a]
            + np.hypot(c[a, 0], c[a, 1])
        )
    k = 0
    for i in range(n):
        for j in range(i + 1, n):
            ex, ey = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1]
            dist = np.sqrt(ex * ex + ey * ey)
            if not dist < pair_radius:
                continue
            r = (radii[i] + radii[j]) + safety_radius if use_radii else safety_radius
            r2 = r * r if use_radii else safety_radius_sq  # an array's r**2 is r * r, a float's is pow's
            if drop_redundant and dist >= r:
                bound = _gamma(dist * dist - r2, gain, cubic) / (2.0 * _max(dist, 1e-9))
                if bound >= (reach[i] + reach[j]) * (1.0 + 1e-6) + 1e-9:
                    continue
            safe_d = _max(dist, 1e-9)
            nx, ny = (ex / safe_d, ey / safe_d) if dist > 1e-9 else (1.0, 0.0)
            barrier = _gamma(dist * dist - r2, gain, cubic) / (2.0 * safe_d)
            support = _support(J, u_lim, i, nx, ny) + _support(J, u_lim, j, nx, ny)
            drift = (0.0 + nx * (c[i, 0] - c[j, 0])) + ny * (c[i, 1] - c[j, 1])
            allowed = _allowed(
                barrier, dist - r, margin[i] + margin[j], drift, support, recovery_speed, recovery_gain, band
            )
            rows_i[k], rows_j[k], e_hat[k, 0], e_hat[k, 1], rhs[k] = i, j, nx, ny, allowed
            k += 1
    return rows_i[:k], rows_j[:k], e_hat[:k], rhs[:k]


@_jit
def body_rows(
    i: np.ndarray,
    j: np.ndarray,
    e_hat: np.ndarray,
    rhs: np.ndarray,
    K: np.ndarray,
    J_inv: np.ndarray,
    radii: np.ndarray,
    off: np.ndarray,
    covered_within: float,
    slack: float,
    flat: float,
    unit: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """team_rows.body_blocks' rows from the centres' pair rows (i, j, e_hat, rhs): (a, ga, b, gb, h, e) in w,
    without the pairs whose pair row covers the bodies and the rows no input moves; unit: scaled to unit norm."""
    m = i.shape[0]
    a_out, b_out = np.empty(m, np.int64), np.empty(m, np.int64)
    ga_out, gb_out, e_out, h_out = np.empty((m, 2)), np.empty((m, 2)), np.empty((m, 2)), np.empty(m)
    k = 0
    for r in range(m):
        a, b = i[r], j[r]
        if covered_within >= ((radii[a] + radii[b]) + slack + off[a]) + off[b]:
            continue
        n0, n1 = e_hat[r, 0], e_hat[r, 1]
        g0, g1 = -n0, -n1
        # in u: g . K (einsum "rd,rdk->rk", which adds up from zero)
        ua0, ua1 = (0.0 + g0 * K[a, 0, 0]) + g1 * K[a, 1, 0], (0.0 + g0 * K[a, 0, 1]) + g1 * K[a, 1, 1]
        ub0, ub1 = (0.0 + n0 * K[b, 0, 0]) + n1 * K[b, 1, 0], (0.0 + n0 * K[b, 0, 1]) + n1 * K[b, 1, 1]
        if not (np.hypot(ua0, ua1) > flat or np.hypot(ub0, ub1) > flat):
            continue
        # in w: (g K) J^-1 (einsum "rk,rkd->rd")
        wa0 = (0.0 + ua0 * J_inv[a, 0, 0]) + ua1 * J_inv[a, 1, 0]
        wa1 = (0.0 + ua0 * J_inv[a, 0, 1]) + ua1 * J_inv[a, 1, 1]
        wb0 = (0.0 + ub0 * J_inv[b, 0, 0]) + ub1 * J_inv[b, 1, 0]
        wb1 = (0.0 + ub0 * J_inv[b, 0, 1]) + ub1 * J_inv[b, 1, 1]
        h = rhs[r]
        if unit:
            norm = np.sqrt((wa0 * wa0 + wa1 * wa1) + (wb0 * wb0 + wb1 * wb1))
            wa0, wa1, wb0, wb1, h = wa0 / norm, wa1 / norm, wb0 / norm, wb1 / norm, h / norm
        a_out[k], b_out[k], h_out[k] = a, b, h
        ga_out[k, 0], ga_out[k, 1], gb_out[k, 0], gb_out[k, 1] = wa0, wa1, wb0, wb1
        e_out[k, 0], e_out[k, 1] = n0, n1
        k += 1
    return a_out[:k], ga_out[:k], b_out[:k], gb_out[:k], h_out[:k], e_out[:k]


def warm_up() -> None:
    """Load the compiled kernels (numba, from their cache) by one tiny call each, before any real-time step."""
    z2, one, eye = np.zeros((2, 2)), np.ones(2), np.tile(np.eye(2), (2, 1, 1))
    i, j, e, h = pair_rows(z2, z2, eye, z2, one, one, True, 0.1, 0.01, 1.0, True, 1.0, 0.1, 1.0, 0.1, True)
    body_rows(i, j, e, h, eye, eye, one, one, 0.1, 0.01, 1e-12, True)
    wall_rows(z2, z2, eye, z2, one, one, np.array([-1.0, 1.0, -1.0, 1.0]), 1.0, True, 0.1, 1.0, 0.1)
