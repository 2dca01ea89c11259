"""A pair whose optimum holds a task row's slack at its cap (compiled): solved on that row's line, certified.

Where delta_n = dmax binds (n not the top task) the optimum lies on the line g_n . u = r_n - dmax, the
steps of `pair_steps` (which know no cap on a row) never reach it. On the line u = p + s e (p its point
nearest 0, e its direction, so ||u||^2 = ||p||^2 + s^2) the pair is a one-input QP: the rows folded as on
a side of the box (`pair_qp`), s on a symmetric range holding the line's part of the box. Its minimiser,
or the end of that part it passes (a vertex of the line and the box, solved with both inputs held), is
then certified on the pair's own dual (`pair_dual`) with lambda_n chosen to make the Lagrangian
stationary in u: the line's multiplier lives in lambda_n + mu_n beyond 2 w_n dmax. The point is checked on
the pair's own rows, a hair inside the cap, so a certified cost is a feasible point's, whatever the fold.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrta.allocator.pair_dual import dual_value, fmax, gap_closes, nan_to_floor
from mrta.allocator.pair_steps import solve_pair

_jit = njit(cache=True, error_model="numpy", nogil=True)  # as in pair_dual

INSIDE_REL = 1e-13  # the line is moved this far (relative to the row's magnitudes) inside the cap


@_jit
def point_cost(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    m: int,
    kappa: float,
    dmax: float,
    tau: float,
    u0: float,
    u1: float,
    d_out: np.ndarray,
) -> tuple[float, bool]:
    """The pair's cost at u with its least slacks (d_out), and whether u meets every cap: (cost, feasible)."""
    t = fmax(r[m] - g[m, 0] * u0 - g[m, 1] * u1, 0.0)
    cost, ok = u0 * u0 + u1 * u1, t <= tau
    for n in range(r.shape[0]):
        d = t if n == m else fmax(fmax(r[n] - g[n, 0] * u0 - g[n, 1] * u1, kappa * t), 0.0)
        d_out[n] = d
        cost += w[n] * d * d
        ok = ok and d <= dmax
    return cost, ok


@_jit
def _line(
    g: np.ndarray, r: np.ndarray, um: np.ndarray, n: int, dmax: float
) -> tuple[float, float, float, float, float, float]:
    """Row n's cap line just inside the cap: (p0, p1, e0, e1, s_lo, s_hi), s_lo > s_hi when it misses the box."""
    gn0, gn1 = g[n, 0], g[n, 1]
    a2 = gn0 * gn0 + gn1 * gn1
    norm = math.sqrt(a2)
    inside = INSIDE_REL * (abs(r[n]) + dmax + abs(gn0) * um[0] + abs(gn1) * um[1])
    scale = (r[n] - dmax + inside) / a2
    p0, p1, e0, e1 = scale * gn0, scale * gn1, -gn1 / norm, gn0 / norm
    lo, hi = -np.inf, np.inf
    for c in range(2):
        pc, ec = (p0, e0) if c == 0 else (p1, e1)
        if ec != 0.0:
            a, b = (-um[c] - pc) / ec, (um[c] - pc) / ec
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        elif abs(pc) > um[c]:
            lo, hi = 1.0, -1.0
    return p0, p1, e0, e1, lo, hi


@_jit
def _fold(
    g: np.ndarray, r: np.ndarray, p0: float, p1: float, e0: float, e1: float, gs: np.ndarray, rs: np.ndarray
) -> None:
    """The rows along u = p + s e: input s first, the second input gone."""
    for j in range(r.shape[0]):
        gs[j, 0] = g[j, 0] * e0 + g[j, 1] * e1
        gs[j, 1] = 0.0
        rs[j] = r[j] - g[j, 0] * p0 - g[j, 1] * p1


@_jit
def _best_dual(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um: np.ndarray,
    m: int,
    lines: tuple[int, int],
    consts: tuple[float, float, float, int],
    u0: float,
    u1: float,
    lam: np.ndarray,
    mu: np.ndarray,
) -> float:
    """The best dual value over a few multipliers of the cap rows (n, n2; n2 -1: one row) that make the
    Lagrangian stationary at u (in both inputs, or in one, the other held by the box), the others as given;
    lam is left at the best."""
    kappa, dmax = consts[0], consts[1]
    n, n2 = lines
    v0 = v1 = 0.0
    for j in range(r.shape[0]):
        if j != n and j != n2:
            v0 += lam[j] * g[j, 0]
            v1 += lam[j] * g[j, 1]
    x0, x1 = 2.0 * u0 - v0, 2.0 * u1 - v1  # what the cap rows' lambda g must make up
    a0, a1 = g[n, 0], g[n, 1]
    b0, b1 = (g[n2, 0], g[n2, 1]) if n2 >= 0 else (0.0, 0.0)
    sum_mu = mu.sum()
    best, keep1, keep2 = -np.inf, lam[n], lam[n2] if n2 >= 0 else 0.0
    det = a0 * b1 - a1 * b0
    for k in range(5):
        c2 = 0.0
        if k == 0 and n2 >= 0:  # both rows: the 2x2 system
            c1, c2 = (x0 * b1 - x1 * b0) / det, (a0 * x1 - a1 * x0) / det
        elif k == 0:  # one row, stationary along it
            c1 = (x0 * a0 + x1 * a1) / (a0 * a0 + a1 * a1)
        elif k == 1:
            c1 = x0 / a0 if a0 != 0.0 else -1.0
        elif k == 2:
            c1 = x1 / a1 if a1 != 0.0 else -1.0
        elif k == 3 and n2 >= 0:
            c1, c2 = 0.0, (x0 / b0 if b0 != 0.0 else -1.0)
        else:
            c1, c2 = 0.0, (x1 / b1 if b1 != 0.0 else -1.0)
        lam[n] = fmax(c1, 0.0)
        if n2 >= 0:
            lam[n2] = fmax(c2, 0.0)
        q = nan_to_floor(dual_value(g, r, w, um[0], um[1], m, lam, mu, sum_mu, kappa, dmax))
        if q > best:
            best, keep1, keep2 = q, lam[n], lam[n2] if n2 >= 0 else 0.0
    lam[n] = keep1
    if n2 >= 0:
        lam[n2] = keep2
    return best


@_jit
def _certify(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um: np.ndarray,
    m: int,
    lines: tuple[int, int],
    consts: tuple[float, float, float, int],
    point: tuple[float, float],
    u_out: np.ndarray,
    d_out: np.ndarray,
    scratch: np.ndarray,
) -> tuple[float, bool, float]:
    """The point's cost on the pair's own rows against its dual, the last multipliers (scratch[5], [6]) refit
    on the cap rows: (cost, certified, lower). Writes u_out, d_out when certified."""
    kappa, dmax, tau = consts[0], consts[1], consts[2]
    u0, u1 = min(max(point[0], -um[0]), um[0]), min(max(point[1], -um[1]), um[1])
    upper, feasible = point_cost(g, r, w, m, kappa, dmax, tau, u0, u1, d_out)
    q = _best_dual(g, r, w, um, m, lines, consts, u0, u1, scratch[5], scratch[6])
    if feasible and gap_closes(upper, q):
        u_out[0], u_out[1] = u0, u1
        return upper, True, min(q, upper)
    return np.inf, False, q


@_jit
def _vertex(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    lines: tuple[int, int],
    consts: tuple[float, float, float, int],
    point: tuple[float, float],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    scratch: np.ndarray,
    flags: np.ndarray,
    gs: np.ndarray,
    rs: np.ndarray,
) -> tuple[float, bool, float, int]:
    """The pair at a fixed u (a vertex: both inputs held, the rows folded in), then `_certify`d."""
    kappa, dmax, tau, max_iter = consts
    for j in range(r.shape[0]):
        gs[j, 0] = gs[j, 1] = 0.0
        rs[j] = r[j] - g[j, 0] * point[0] - g[j, 1] * point[1]
    held = np.zeros(2)
    _, ok, _, steps = solve_pair(gs, rs, held, m, kappa, dmax, tau, max_iter, u_out, d_out, w, scratch, flags)
    if not ok:
        return np.inf, False, -np.inf, steps
    c, ok, q = _certify(g, r, w, um, m, lines, consts, point, u_out, d_out, scratch)
    return c, ok, q, steps


@_jit
def solve_on_line(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    n: int,
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    scratch: np.ndarray,
    flags: np.ndarray,
    gs: np.ndarray,
    rs: np.ndarray,
) -> tuple[float, bool, float, int]:
    """The pair on row n's cap line (n != m): its minimiser there, else each end of the line's part of the box.
    Returns (cost, certified, lower, steps) like `pair_steps.solve_pair`."""
    kappa, dmax, tau, max_iter = consts
    if g[n, 0] == 0.0 and g[n, 1] == 0.0:
        return np.inf, False, -np.inf, 0
    p0, p1, e0, e1, lo, hi = _line(g, r, um, n, dmax)
    if not lo <= hi:
        return np.inf, False, -np.inf, 0
    _fold(g, r, p0, p1, e0, e1, gs, rs)
    half = np.empty(2)
    half[0], half[1] = max(abs(lo), abs(hi)), 0.0
    _, ok, _, steps = solve_pair(gs, rs, half, m, kappa, dmax, tau, max_iter, u_out, d_out, w, scratch, flags)
    s, lower = u_out[0], -np.inf  # the fold's own bound is not the pair's
    if ok and lo <= s <= hi:
        c, ok, q = _certify(g, r, w, um, m, (n, -1), consts, (p0 + s * e0, p1 + s * e1), u_out, d_out, scratch)
        if ok:
            return c, True, q, steps
        lower = fmax(lower, q)
    first = lo if (ok and s < lo) else hi  # the end the minimiser passed first
    for end in (first, lo + hi - first):
        point = (p0 + end * e0, p1 + end * e1)
        c, ok, q, more = _vertex(g, r, um, m, (n, -1), consts, point, u_out, d_out, w, scratch, flags, gs, rs)
        steps, lower = steps + more, fmax(lower, q)
        if ok:
            return c, True, lower, steps
    return np.inf, False, lower, steps


@_jit
def solve_at_crossing(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    lines: tuple[int, int],
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    scratch: np.ndarray,
    flags: np.ndarray,
    gs: np.ndarray,
    rs: np.ndarray,
) -> tuple[float, bool, float, int]:
    """The pair where the cap lines of rows n, n2 (neither the top) cross, inside the box: like `solve_on_line`."""
    n, n2 = lines
    dmax = consts[1]
    a0, a1, b0, b1 = g[n, 0], g[n, 1], g[n2, 0], g[n2, 1]
    det = a0 * b1 - a1 * b0
    if det == 0.0:
        return np.inf, False, -np.inf, 0
    f1 = r[n] - dmax + INSIDE_REL * (abs(r[n]) + dmax + abs(a0) * um[0] + abs(a1) * um[1])
    f2 = r[n2] - dmax + INSIDE_REL * (abs(r[n2]) + dmax + abs(b0) * um[0] + abs(b1) * um[1])
    point = ((f1 * b1 - a1 * f2) / det, (a0 * f2 - b0 * f1) / det)
    if not (abs(point[0]) <= um[0] and abs(point[1]) <= um[1]):
        return np.inf, False, -np.inf, 0
    return _vertex(g, r, um, m, lines, consts, point, u_out, d_out, w, scratch, flags, gs, rs)


@_jit
def solve_at_top_crossing(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um: np.ndarray,
    m: int,
    n: int,
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    lam: np.ndarray,
    mu: np.ndarray,
) -> tuple[float, bool, float]:
    """The pair where the top row's cap line (t = tau) crosses row n's (delta_n = dmax), inside the box:
    (cost, certified, lower). There kappa t = dmax holds every other slack at its cap, so F is ||u||^2 plus
    constants and the point is a vertex of the feasible set; folding into row n's line (`solve_on_line`)
    loses the pull of its normal part, so the multipliers are built here: 2 u = lambda_m g_m + lambda_n g_n,
    the priority rows' mu at least what holds each delta at dmax, their sum what holds t at tau."""
    kappa, dmax, tau = consts[0], consts[1], consts[2]
    M = r.shape[0]
    a0, a1, b0, b1 = g[m, 0], g[m, 1], g[n, 0], g[n, 1]
    det = a0 * b1 - a1 * b0
    if det == 0.0 or M < 2:
        return np.inf, False, -np.inf
    f1 = r[m] - tau + INSIDE_REL * (abs(r[m]) + tau + abs(a0) * um[0] + abs(a1) * um[1])
    f2 = r[n] - dmax + INSIDE_REL * (abs(r[n]) + dmax + abs(b0) * um[0] + abs(b1) * um[1])
    u0, u1 = (f1 * b1 - a1 * f2) / det, (a0 * f2 - b0 * f1) / det
    if not (abs(u0) < um[0] and abs(u1) < um[1]):
        return np.inf, False, -np.inf
    upper, feasible = point_cost(g, r, w, m, kappa, dmax, tau, u0, u1, d_out)
    if not feasible:
        return np.inf, False, -np.inf
    lam_m, lam_n = 2.0 * (u0 * b1 - u1 * b0) / det, 2.0 * (a0 * u1 - a1 * u0) / det
    lam_m, lam_n = fmax(lam_m, 0.0), fmax(lam_n, 0.0)
    floor = 0.0
    for j in range(M):
        lam[j] = 0.0
        mu[j] = 0.0 if j == m else fmax(2.0 * w[j] * dmax - (lam_n if j == n else 0.0), 0.0)
        floor += mu[j]
    lam[m], lam[n] = lam_m, lam_n
    extra = (lam_m - 2.0 * w[m] * tau) / kappa - floor  # what holds t at tau, beyond the floor
    if not extra >= 0.0:
        return np.inf, False, -np.inf
    for j in range(M):
        if j != m:
            mu[j] += extra / (M - 1)
    q = nan_to_floor(dual_value(g, r, w, um[0], um[1], m, lam, mu, mu.sum(), kappa, dmax))
    if gap_closes(upper, q):
        u_out[0], u_out[1] = u0, u1
        return upper, True, min(q, upper)
    return np.inf, False, q
