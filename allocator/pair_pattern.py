"""One pattern of a pair QP: its quadratic's minimiser in z = (u, t) and its equalities' multipliers.

A pattern fixes each other row's state (R: its own row sets delta_n; P: the priority row, kappa t; K:
both, a kink held as an equality) and the top row's regime (T: met with t = a_m >= 0; S: slack, t = 0),
which makes the pair's piecewise quadratic F one quadratic (docs/method.md sec. 11.2).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy", nogil=True)  # as in pair_dual


Pattern = tuple[float, float, float, bool, float, float, float, int, int]


@_jit
def _sym3_solve(
    g00: float, g01: float, g02: float, g11: float, g12: float, g22: float, b0: float, b1: float, b2: float
) -> tuple[float, float, float]:
    """The symmetric 3x3 system G y = b by cofactors."""
    c00, c01, c02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11
    c11, c12, c22 = g00 * g22 - g02 * g02, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01
    det = g00 * c00 + g01 * c01 + g02 * c02
    return (
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    )


@_jit
def _sums(
    g: np.ndarray, r: np.ndarray, w: np.ndarray, m: int, isR: np.ndarray, isK: np.ndarray
) -> tuple[float, float, float, float, float, float, int, int]:
    """sum_R w (g g^T, g r) as (s00, h01, s11, b0, b1), the weight of the P and K rows, and the first two K rows."""
    s00 = h01 = s11 = b0 = b1 = 0.0
    wk = 0.0
    k1 = k2 = -1
    for n in range(r.shape[0]):
        if n == m or not w[n] > 0:
            continue
        if isR[n]:
            g0, g1 = g[n, 0], g[n, 1]
            wn = w[n]
            s00 += wn * (g0 * g0)
            h01 += wn * (g0 * g1)
            s11 += wn * (g1 * g1)
            b0 += wn * (g0 * r[n])
            b1 += wn * (g1 * r[n])
        else:
            wk += w[n]
        if isK[n]:
            if k1 < 0:
                k1 = n
            elif k2 < 0:
                k2 = n
    return s00, h01, s11, b0, b1, wk, k1, k2


@_jit
def pattern_solve(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    m: int,
    isR: np.ndarray,
    isK: np.ndarray,
    regime: bool,
    kappa: float,
) -> Pattern:
    """The pattern's minimiser in z = (u, t), and the multipliers of its equalities.

    The objective is ||u||^2 + W t^2 + sum_R w_n (r_n - g_n . u)^2 with W = w_m + kappa^2 sum_{P, K} w_n,
    subject to: in regime T the top row g_m . u + t = r_m and each kink row g_j . u + kappa t = r_j; in
    regime S (or when nothing weighs t) the top row is free and t plays no part. t stays a variable so
    that the huge kappa^2 weight never meets the u block (eliminating it loses ~4 digits of the top row's
    multiplier at kappa = 1e4). Returns u0, u1, t, top_on, the multipliers y0 (lambda_m), y1, y2 (the kink
    rows') and the kink rows k1, k2 (-1: none; a third at one point is degenerate: the caller gives up).
    """
    s00, h01, s11, b0, b1, wk, k1, k2 = _sums(g, r, w, m, isR, isK)
    W = w[m] + kappa**2 * wk
    top_on = regime and W > 0  # without a weight on t the top row never binds: t = a_m(u), free
    h00, h11 = 1.0 + s00, 1.0 + s11
    det = h00 * h11 - h01 * h01  # >= 1: Q = (I + sum_R w g g^T)^-1 is well conditioned
    q00, q01, q11 = h11 / det, -h01 / det, h00 / det
    uf0, uf1 = q00 * b0 + q01 * b1, q01 * b0 + q11 * b1  # the minimiser without equalities
    if not top_on:
        return uf0, uf1, 0.0, False, 0.0, 0.0, 0.0, -1, -1
    ht = 0.5 / W
    # equality rows j: (ex_j, ey_j, et_j) . z = f_j; H^-1 e_j with H^-1 = blockdiag(Q / 2, 1 / (2 W))
    ex0, ey0 = g[m, 0], g[m, 1]
    hx0, hy0, hz0 = 0.5 * (q00 * ex0 + q01 * ey0), 0.5 * (q01 * ex0 + q11 * ey0), ht
    rhs0 = r[m] - ex0 * uf0 - ey0 * uf1
    G00 = ex0 * hx0 + ey0 * hy0 + hz0
    if k1 < 0:
        y0 = rhs0 / G00
        return uf0 + y0 * hx0, uf1 + y0 * hy0, y0 * hz0, True, y0, 0.0, 0.0, -1, -1
    # kink rows; an unused second one is zero with an identity pivot (right-hand side 0, y = 0)
    ex1, ey1 = g[k1, 0], g[k1, 1]
    hx1, hy1, hz1 = 0.5 * (q00 * ex1 + q01 * ey1), 0.5 * (q01 * ex1 + q11 * ey1), ht * kappa
    rhs1 = r[k1] - ex1 * uf0 - ey1 * uf1
    ex2 = ey2 = hx2 = hy2 = hz2 = rhs2 = et2 = 0.0
    pad2 = 1.0
    if k2 >= 0:
        ex2, ey2, et2, pad2 = g[k2, 0], g[k2, 1], kappa, 0.0
        hx2, hy2, hz2 = 0.5 * (q00 * ex2 + q01 * ey2), 0.5 * (q01 * ex2 + q11 * ey2), ht * kappa
        rhs2 = r[k2] - ex2 * uf0 - ey2 * uf1
    y0, y1, y2 = _sym3_solve(
        G00,
        ex0 * hx1 + ey0 * hy1 + hz1,
        ex0 * hx2 + ey0 * hy2 + hz2,
        ex1 * hx1 + ey1 * hy1 + kappa * hz1,
        ex1 * hx2 + ey1 * hy2 + kappa * hz2,
        ex2 * hx2 + ey2 * hy2 + et2 * hz2 + pad2,
        rhs0,
        rhs1,
        rhs2,
    )
    u0 = uf0 + (y0 * hx0 + y1 * hx1 + y2 * hx2)
    u1 = uf1 + (y0 * hy0 + y1 * hy1 + y2 * hy2)
    return u0, u1, y0 * hz0 + y1 * hz1 + y2 * hz2, True, y0, y1, y2, k1, k2
