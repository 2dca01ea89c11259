"""A pair QP's primal active-set steps (compiled) and its top-slack-cap candidate, each certified by duality.

From a point consistent with its pattern (`pair_pattern`), move towards the pattern's minimiser until
the first row changes piece (a kink row becomes an equality K; a smooth boundary just switches the
piece); at the minimiser, release the kink or top row whose multiplier has the wrong sign (a kink row
also when t reaches 0 on the way), or, if none has, certify the pair by the duality gap
(`pair_dual`). Every iterate's point is feasible and its multipliers give a valid lower bound, so the
method only decides how many pairs are certified, never what a certified cost is. After CRASH_AT steps the
steps start afresh once, from the point a few pattern minimisers lead to (`_crash`): a step changes one
row's piece, a minimiser all of them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrta.allocator.pair_dual import clip, dual_value, fmax, fmin, gap_closes, nan_to_floor
from mrta.allocator.pair_pattern import pattern_solve

_jit = njit(cache=True, error_model="numpy", nogil=True)  # as in pair_dual

Answer = tuple[float, bool, float]  # (cost, certified, lower bound)
# After this many steps, one fresh start (`_crash`): on wide-range pairs a step changes one row and the
# steps then need M or more; reading every row at once halves them (paper pairs mostly end before it).
CRASH_AT, CRASH_ROUNDS = 3, 3


@_jit
def _violation(y: float, two_wd: float) -> float:
    """How far a kink row's multiplier is outside [0, 2 w delta]."""
    return -y if y < 0 else (y - two_wd if y > two_wd else 0.0)


@_jit
def capped(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    kappa: float,
    dmax: float,
    tau: float,
    u_out: np.ndarray,
    d_out: np.ndarray,
    lam: np.ndarray,
    mu: np.ndarray,
) -> Answer:
    """The pair's optimum when its top slack sits on its cap t = tau = dmax / kappa: (cost, certified, lower).

    There the priority rows hold every other slack at kappa t = dmax, so F is ||u||^2 plus constants and the
    optimum is the least-norm u on the top row g_m . u = r_m - tau, when that u lies in the box and keeps
    every other row within dmax (else not certified). The steps never reach this pattern (they know no cap
    on t). Certified by the duality gap: lambda_m from 2 u = lambda_m g_m, and the priority rows' mu, each
    at least the 2 w_n dmax that keeps delta_n at its cap, summing to what holds t at tau (a lone task:
    tau = dmax, held by its slack's own box in the dual).
    """
    M = r.shape[0]
    gm0, gm1 = g[m, 0], g[m, 1]
    a2 = gm0 * gm0 + gm1 * gm1
    need = r[m] - tau
    if not (a2 > 0 and need > 0):
        return np.inf, False, -np.inf
    scale = need / a2
    u0, u1 = scale * gm0, scale * gm1
    for _ in range(8):  # rounding may leave the top row a hair short of tau: step out (the gap test absorbs it)
        if r[m] - gm0 * u0 - gm1 * u1 <= tau:
            break
        u0, u1 = u0 * (1.0 + 1e-15), u1 * (1.0 + 1e-15)
    if not (r[m] - gm0 * u0 - gm1 * u1 <= tau and abs(u0) <= um0 and abs(u1) <= um1):
        return np.inf, False, -np.inf
    upper = u0 * u0 + u1 * u1 + w[m] * tau * tau
    floor = 0.0  # sum of the least mu_n (2 w_n dmax) over the other rows
    for n in range(M):
        if n != m:
            if not r[n] - g[n, 0] * u0 - g[n, 1] * u1 <= dmax:
                return np.inf, False, -np.inf
            upper += w[n] * dmax * dmax
            floor += 2.0 * w[n] * dmax
    lam_m = 2.0 * scale
    extra = (lam_m - 2.0 * w[m] * tau) / (kappa if M > 1 else 1.0) - floor  # what holds t at tau, beyond the floor
    if not extra >= 0.0:
        return np.inf, False, -np.inf  # a smaller t pays: not this pattern
    sum_mu = 0.0
    for n in range(M):
        lam[n] = 0.0
        mu[n] = 0.0 if n == m else 2.0 * w[n] * dmax + extra / (M - 1)
        sum_mu += mu[n]
    lam[m] = lam_m if w[m] > 0 or M == 1 else fmin(lam_m, kappa * sum_mu)
    q = dual_value(g, r, w, um0, um1, m, lam, mu, sum_mu, kappa, dmax)
    if gap_closes(upper, q):
        u_out[0], u_out[1] = u0, u1
        for n in range(M):
            d_out[n] = tau if n == m else dmax
        return upper, True, fmin(q, upper)
    return np.inf, False, nan_to_floor(q)


@_jit
def _ratio_test(
    r: np.ndarray,
    w: np.ndarray,
    m: int,
    isR: np.ndarray,
    isK: np.ndarray,
    a0: np.ndarray,
    a_s: np.ndarray,
    kt0: float,
    kt1: float,
) -> tuple[float, int, int]:
    """Along z -> z_s, the first row to leave its piece: (its step fraction, the row, the kink rows held)."""
    alpha_row, blocker, n_kinks = np.inf, 0, 0
    for n in range(r.shape[0]):
        if n == m or not w[n] > 0:
            continue
        if isK[n]:
            n_kinks += 1
            continue
        phi0, phi1 = a0[n] - kt0, a_s[n] - kt1
        if phi1 < 0 if isR[n] else phi1 > 0:
            ratio = phi0 / (phi0 - phi1)
            if ratio < alpha_row:
                alpha_row, blocker = ratio, n
    return fmax(alpha_row, 0.0), blocker, n_kinks


@_jit
def _point_dual(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    n0: float,
    n1: float,
    pat: tuple[bool, float, float, float, int, int],
    kappa: float,
    dmax: float,
    tau: float,
    a_n: np.ndarray,
    dl: np.ndarray,
    two_wd: np.ndarray,
    lam: np.ndarray,
    mu: np.ndarray,
) -> tuple[float, bool, float, bool, bool]:
    """The point u = (n0, n1) with its least slacks (dl), its cost (an upper bound) and whether it is feasible,
    and the multipliers of the pattern (lam, mu) with their dual value: (upper, feasible, q, kink1, kink2)."""
    top_on, y0, y1, y2, k1, k2 = pat
    M = r.shape[0]
    for n in range(M):
        a_n[n] = r[n] - g[n, 0] * n0 - g[n, 1] * n1
    t_c = fmax(a_n[m], 0.0)
    kt_c = kappa * t_c
    upper = n0 * n0 + n1 * n1
    feasible = t_c <= tau
    for n in range(M):
        d = t_c if n == m else fmax(fmax(a_n[n], kt_c), 0.0)
        dl[n] = d
        upper += w[n] * d * d
        feasible = feasible and d <= dmax
        # other rows: lambda_n + mu_n = 2 w_n delta_n, split by where the point has them
        two_wd[n] = 2.0 * w[n] * d if n != m and w[n] > 0 else 0.0
        lam[n] = 0.0 if top_on and a_n[n] < kt_c else two_wd[n]
    # the kink rows' lambda_j from the solve (a nan multiplier leaves its row as it is)
    kink1 = k1 >= 0 and y1 == y1
    kink2 = k2 >= 0 and y2 == y2
    if kink1:
        lam[k1] = fmin(fmax(y1, 0.0), two_wd[k1])
    if kink2:
        lam[k2] = fmin(fmax(y2, 0.0), two_wd[k2])
    sum_mu = 0.0
    for n in range(M):
        mu[n] = two_wd[n] - lam[n]
        sum_mu += mu[n]
    # lambda_m: the solve's multiplier; when the top slack costs nothing (s_m = 0) the dual has a kink at
    # lambda_m = kappa sum mu (beyond it: -dmax per unit): rounding must not cross it
    lam_m = fmax(y0, 0.0) if top_on else 0.0
    lam[m] = lam_m if w[m] > 0 else fmin(lam_m, kappa * sum_mu)
    q = dual_value(g, r, w, um0, um1, m, lam, mu, sum_mu, kappa, dmax)
    return upper, feasible, q, kink1, kink2


@_jit
def _next_pattern(
    isR: np.ndarray,
    isK: np.ndarray,
    a_n: np.ndarray,
    two_wd: np.ndarray,
    regime: bool,
    how: tuple[bool, bool, bool, bool],
    blocker: int,
    n_kinks: int,
    pat: tuple[bool, float, float, float, int, int],
    kinks: tuple[bool, bool],
    t_new: float,
) -> tuple[bool, float, bool]:
    """The next pattern (isR, isK in place) after a step that ended how = (at_min, by_top, by_row, ok_s):
    (regime, t, stop). stop: at a minimiser with nothing to release, or stuck (left to PIQP)."""
    at_min, by_top, by_row, ok_s = how
    top_on, y0, y1, y2, k1, k2 = pat
    kink1, kink2 = kinks
    # a row blocked: a kink row joins the equalities (T; a third one at one point is degenerate: left to
    # PIQP), a smooth boundary switches piece (S)
    give_up = False
    if by_row:
        if regime:
            give_up = n_kinks >= 2
            isK[blocker], isR[blocker] = True, False
        else:
            isR[blocker] = not isR[blocker]
    # at the minimiser but not certified: release the kink row whose multiplier is worst (below 0: the row
    # itself does not bind, the priority row sets delta_n; above 2 w delta: the priority row does not bind)
    v1 = _violation(y1, two_wd[k1]) if kink1 else 0.0
    v2 = _violation(y2, two_wd[k2]) if kink2 else 0.0
    worst = -1 if v1 <= 0 and v2 <= 0 else (k2 if v2 > v1 else k1)
    has_viol = worst >= 0
    # t reaching 0 while a kink row's multiplier is wrong: release that row first (T stays, at t = 0); the
    # flip to S would forget the kink and come back to it (a cycle)
    release_first = by_top and regime and has_viol
    if (at_min or release_first) and has_viol:
        isK[worst], isR[worst] = False, (y2 if worst == k2 else y1) > two_wd[worst]
        if release_first:
            t_new = 0.0
    # the top row blocked (T -> S at t = 0, S -> T at a_m = 0) or wants to be slack: rows re-read
    top_neg = at_min and not has_viol and top_on and y0 < 0
    if (by_top and not release_first) or top_neg:
        regime = by_top and not regime
        for n in range(a_n.shape[0]):
            isR[n] = a_n[n] > 0
            isK[n] = False
        t_new = 0.0
    stop = (at_min and not has_viol and not top_neg) or not ok_s or give_up
    return regime, t_new, stop


@_jit
def _start(
    g: np.ndarray,
    r: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    kappa: float,
    a0: np.ndarray,
    isR: np.ndarray,
    isK: np.ndarray,
) -> tuple[float, float, float, bool]:
    """The first point, where the top row alone is met at least cost (u = 0 if it already is), its rows a0
    and its pattern (isR, isK): (u0, u1, t, regime)."""
    gm0, gm1, rm = g[m, 0], g[m, 1], r[m]
    a2 = gm0 * gm0 + gm1 * gm1
    scale = fmax(rm, 0.0) / a2 if a2 > 0 else 0.0
    u0, u1 = clip(scale * gm0, -um0, um0), clip(scale * gm1, -um1, um1)
    for n in range(r.shape[0]):
        a0[n] = r[n] - g[n, 0] * u0 - g[n, 1] * u1
    t = fmax(a0[m], 0.0)
    regime = rm > 0
    for n in range(r.shape[0]):
        isR[n] = a0[n] > (kappa * t if regime else 0.0)
        isK[n] = False
    return u0, u1, t, regime


@_jit
def _read(
    g: np.ndarray,
    r: np.ndarray,
    m: int,
    kappa: float,
    u0: float,
    u1: float,
    a0: np.ndarray,
    isR: np.ndarray,
    isK: np.ndarray,
) -> tuple[float, bool]:
    """The pattern a point u has (its rows a0, isR, isK): (t, regime)."""
    for n in range(r.shape[0]):
        a0[n] = r[n] - g[n, 0] * u0 - g[n, 1] * u1
    t = fmax(a0[m], 0.0)
    for n in range(r.shape[0]):
        isR[n] = a0[n] > kappa * t
        isK[n] = False
    return t, a0[m] >= 0.0


@_jit
def _crash(
    g: np.ndarray,
    r: np.ndarray,
    w: np.ndarray,
    um0: float,
    um1: float,
    m: int,
    kappa: float,
    u0: float,
    u1: float,
    a0: np.ndarray,
    isR: np.ndarray,
    isK: np.ndarray,
    rounds: int,
) -> tuple[float, float, float, bool]:
    """A new start: from u, the minimiser of the pattern u has, clipped to the box, rounds times (every row's
    piece at once, where a step changes one). Returns (u0, u1, t, regime) with its pattern in a0, isR, isK."""
    t, regime = _read(g, r, m, kappa, u0, u1, a0, isR, isK)
    for _ in range(rounds):
        s0, s1, _ts, _on, _y0, _y1, _y2, _k1, _k2 = pattern_solve(g, r, w, m, isR, isK, regime, kappa)
        if not math.isfinite(s0 + s1):
            break
        u0, u1 = clip(s0, -um0, um0), clip(s1, -um1, um1)
        t, regime = _read(g, r, m, kappa, u0, u1, a0, isR, isK)
    return u0, u1, t, regime


@_jit
def solve_pair(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    kappa: float,
    dmax: float,
    tau: float,
    max_iter: int,
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    scratch: np.ndarray,
    flags: np.ndarray,
) -> tuple[float, bool, float, int]:
    """One pair's active-set steps, weights w (`pair_qp`); scratch (7, M) and flags (2, M) are work rows
    (scratch[5], scratch[6] end as the last multipliers lambda, mu). Writes its point into u_out, d_out when
    certified (else u_out holds the last iterate, in the box) and returns (cost, certified, lower, steps)."""
    M = r.shape[0]
    um0, um1 = um[0], um[1]
    a0, a_s, a_n, dl, two_wd, lam, mu = (
        scratch[0],
        scratch[1],
        scratch[2],
        scratch[3],
        scratch[4],
        scratch[5],
        scratch[6],
    )
    isR, isK = flags[0], flags[1]
    u0, u1, t, regime = _start(g, r, um0, um1, m, kappa, a0, isR, isK)
    lower, steps = -np.inf, 0
    last0, last1 = u0, u1
    for it in range(1, max_iter + 1):
        steps = it
        s0, s1, ts, top_on, y0, y1, y2, k1, k2 = pattern_solve(g, r, w, m, isR, isK, regime, kappa)
        for n in range(M):
            a_s[n] = r[n] - g[n, 0] * s0 - g[n, 1] * s1
        if not top_on:
            ts = a_s[m] if regime else 0.0  # nothing weighs t: t = a_m
        ok_s = math.isfinite(s0 + s1 + ts)
        kt0, kt1 = (kappa * t, kappa * ts) if regime else (0.0, 0.0)
        alpha_row, blocker, n_kinks = _ratio_test(r, w, m, isR, isK, a0, a_s, kt0, kt1)
        top0, top1 = (t, ts) if regime else (a0[m], a_s[m])  # T: t >= 0 must hold; S: a_m <= 0 must hold
        top_ratio = fmax(top0 / (top0 - top1), 0.0) if (top1 < 0 if regime else top1 > 0) else np.inf
        alpha = fmin(1.0, fmin(alpha_row, top_ratio)) if ok_s else 0.0
        if not ok_s:
            s0, s1, ts = u0, u1, t
        n0 = clip(u0 + alpha * (s0 - u0), -um0, um0)  # the pattern ignores the box: clip
        n1 = clip(u1 + alpha * (s1 - u1), -um1, um1)
        last0, last1 = n0, n1
        t_new = t + alpha * (ts - t)
        at_min = ok_s and alpha >= 1.0
        by_top = ok_s and not at_min and top_ratio <= alpha_row
        by_row = ok_s and not at_min and not by_top
        pat = (top_on, y0, y1, y2, k1, k2)
        upper, feasible, q, kink1, kink2 = _point_dual(
            g, r, w, um0, um1, m, n0, n1, pat, kappa, dmax, tau, a_n, dl, two_wd, lam, mu
        )
        lower = fmax(lower, nan_to_floor(q))
        if at_min and feasible and gap_closes(upper, q):
            u_out[0], u_out[1] = n0, n1
            d_out[:] = dl
            return upper, True, fmin(lower, upper), steps
        how = (at_min, by_top, by_row, ok_s)
        regime, t_new, stop = _next_pattern(
            isR, isK, a_n, two_wd, regime, how, blocker, n_kinks, pat, (kink1, kink2), t_new
        )
        if stop:
            break
        u0, u1, t = n0, n1, t_new
        a0[:] = a_n
        if it == CRASH_AT:
            u0, u1, t, regime = _crash(g, r, w, um0, um1, m, kappa, u0, u1, a0, isR, isK, CRASH_ROUNDS)
    u_out[0], u_out[1] = last0, last1
    cost, ok, q = capped(g, r, w, um0, um1, m, kappa, dmax, tau, u_out, d_out, lam, mu)
    return cost, ok, fmax(lower, q), steps
