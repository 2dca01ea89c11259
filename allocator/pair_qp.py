"""Many robot QPs, compiled (numba): an active-set solve per pair, certified by Lagrangian duality.

The pair (robot i, top task m) has the QP of `robot_qp`. For a given u its slacks are at their smallest
in closed form, so the QP is a convex piecewise quadratic in u alone; a guess of each row's state (a
pattern) makes it one quadratic (a 3x3 solve), and a primal active-set method moves between patterns.
Exactness does not rest on the method: every iterate gives a feasible point (an upper bound) and
multipliers whose Lagrangian dual value (a closed form) bounds the cost from below; a pair is solved
when the two meet within CERT_ABS + CERT_REL * |U|, far below the search's 1e-6. The steps clip u to
its box, so a pair whose optimum holds an input on its bound is solved again on that side (the input
fixed, its column folded into r: a one-input QP) and certified on the pair's own dual. Pairs not
certified are reported as such and the caller solves them by PIQP. The derivation: docs/method.md sec. 11.2.

Compiled because it is a few scalar loops over a pair's M rows; `error_model="numpy"` keeps IEEE
division (a singular pattern gives inf/nan and is not certified); `cache=True` keeps the machine code,
so only the first import on a machine compiles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from mrta.allocator.problem import Params
from mrta.allocator.robot_qp import top_slack_cap

CERT_ABS = 1e-12  # duality-gap acceptance, absolute ...
CERT_REL = 1e-10  # ... plus relative to the pair's cost

_jit = njit(cache=True, error_model="numpy", nogil=True)


@dataclass
class PairBatch:
    """Answers for P pairs. cost, u and delta are meaningful where certified."""

    cost: np.ndarray  # (P,) c_i(m) to CERT_ABS + CERT_REL |c| (inf where not certified)
    u: np.ndarray  # (P, 2)
    delta: np.ndarray  # (P, M)
    certified: np.ndarray  # (P,) bool
    lower: np.ndarray  # (P,) a valid lower bound on c_i(m) for every pair (the best dual value seen)
    iterations: int  # active-set steps of the pair that took the most


@_jit
def _max(a, b):
    """np.maximum on scalars: a nan in either gives nan."""
    return a if a > b or a != a else b


@_jit
def _min(a, b):
    """np.minimum on scalars: a nan in either gives nan."""
    return a if a < b or a != a else b


@_jit
def _clip(x, lo, hi):
    return _min(_max(x, lo), hi)


@_jit
def _violation(y, two_wd):
    """How far a kink row's multiplier is outside [0, 2 w delta]."""
    return -y if y < 0 else (y - two_wd if y > two_wd else 0.0)


@_jit
def _dual_value(g, r, w, um0, um1, m, lam, mu, sum_mu, kappa, dmax):
    """q(lambda, mu) = min over the boxes of the Lagrangian: a lower bound on the pair's cost for any lambda, mu >= 0."""
    v0 = v1 = vr = 0.0  # sum_n lambda_n (g0, g1, r)_n
    for n in range(r.shape[0]):
        v0 += lam[n] * g[n, 0]
        v1 += lam[n] * g[n, 1]
        vr += lam[n] * r[n]
    x0 = _clip(0.5 * v0, -um0, um0)
    x1 = _clip(0.5 * v1, -um1, um1)
    val = vr + x0 * x0 + x1 * x1 - v0 * x0 - v1 * x1
    for n in range(r.shape[0]):
        c = lam[n] - kappa * sum_mu if n == m else lam[n] + mu[n]  # the top slack: the caller's pull
        if w[n] > 0:
            x = _clip(c / (2.0 * w[n]), 0.0, dmax)
            val += w[n] * x * x - c * x
        else:
            val -= _max(c, 0.0) * dmax
    return val


@_jit
def _sym3_solve(g00, g01, g02, g11, g12, g22, b0, b1, b2):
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
def _pattern_solve(g, r, w, m, isR, isK, regime, kappa):
    """The pattern's minimiser in z = (u, t), and the multipliers of its equalities.

    The pattern's objective is ||u||^2 + W t^2 + sum_R w_n (r_n - g_n . u)^2 with
    W = w_m + kappa^2 sum_{P, K rows} w_n, subject to equalities: in regime T the top row
    g_m . u + t = r_m and each kink row g_j . u + kappa t = r_j; in regime S (or when
    nothing weighs t) the top row is free and t plays no part. t stays an explicit
    variable so that the huge kappa^2 weight never meets the u block: the top row's tiny
    residual and its multiplier come out accurately (eliminating t loses ~4 digits on
    them at kappa = 1e4). Returns u0, u1, t, top_on, the multipliers y0 (lambda_m), y1, y2
    (the kink rows'), and the kink rows k1, k2 (-1: none; a third one at one point is
    degenerate: the caller gives up).
    """
    s00 = h01 = s11 = b0 = b1 = 0.0  # sum_R w (g g^T, g r)
    wk = 0.0  # sum of w over the P and K rows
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
    W = w[m] + kappa**2 * wk
    top_on = regime and W > 0  # without a weight on t the top row never binds: t = a_m(u), free
    if not top_on:
        k1 = k2 = -1
    h00, h11 = 1.0 + s00, 1.0 + s11
    det = h00 * h11 - h01 * h01  # >= 1: Q = (I + sum_R w g g^T)^-1 is well conditioned
    q00, q01, q11 = h11 / det, -h01 / det, h00 / det
    uf0, uf1 = q00 * b0 + q01 * b1, q01 * b0 + q11 * b1  # the minimiser without equalities
    if not top_on:
        return uf0, uf1, 0.0, False, 0.0, 0.0, 0.0, -1, -1
    ht = 0.5 / W
    # equality rows j: (ex_j, ey_j, et_j) . z = f_j; H^-1 e_j with H^-1 = blockdiag(Q / 2, 1 / (2 W))
    ex0, ey0, f0 = g[m, 0], g[m, 1], r[m]
    hx0, hy0, hz0 = 0.5 * (q00 * ex0 + q01 * ey0), 0.5 * (q01 * ex0 + q11 * ey0), ht
    rhs0 = f0 - ex0 * uf0 - ey0 * uf1
    G00 = ex0 * hx0 + ey0 * hy0 + hz0
    if k1 < 0:
        y0 = rhs0 / G00
        return uf0 + y0 * hx0, uf1 + y0 * hy0, y0 * hz0, True, y0, 0.0, 0.0, -1, -1
    # kink rows; an unused second one is zero with an identity pivot (right-hand side 0, y = 0)
    ex1, ey1, f1 = g[k1, 0], g[k1, 1], r[k1]
    hx1, hy1, hz1 = 0.5 * (q00 * ex1 + q01 * ey1), 0.5 * (q01 * ex1 + q11 * ey1), ht * kappa
    rhs1 = f1 - ex1 * uf0 - ey1 * uf1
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
    return (
        uf0 + (y0 * hx0 + y1 * hx1 + y2 * hx2),
        uf1 + (y0 * hy0 + y1 * hy1 + y2 * hy2),
        y0 * hz0 + y1 * hz1 + y2 * hz2,
        True,
        y0,
        y1,
        y2,
        k1,
        k2,
    )


@_jit
def _capped(g, r, w, um0, um1, m, kappa, dmax, tau, u_out, d_out, lam, mu):
    """The pair's optimum when its top slack sits on its cap t = tau = dmax / kappa: (cost, certified, lower).

    There the priority rows hold every other slack at kappa t = dmax, so F is ||u||^2 plus constants and the
    optimum is the least-norm u on the top row g_m . u = r_m - tau, when that u lies in the box and keeps
    every other row within dmax (else not certified: PIQP). The active-set steps never reach this pattern
    (they know no cap on t); exp1's baseline, once its specializations decay, has many such pairs.
    Certified by the duality gap like the steps' points: lambda_m from 2 u = lambda_m g_m, and the priority
    rows' mu, each at least the 2 w_n dmax that keeps delta_n at its cap, summing to what holds t at tau.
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
    # what holds t at tau beyond the floor (a lone task: its slack's own box [0, delta_max] does)
    extra = (lam_m - 2.0 * w[m] * tau) / (kappa if M > 1 else 1.0) - floor
    if not extra >= 0.0:
        return np.inf, False, -np.inf  # a smaller t pays: not this pattern
    sum_mu = 0.0
    for n in range(M):
        lam[n] = 0.0
        mu[n] = 0.0 if n == m else 2.0 * w[n] * dmax + extra / (M - 1)
        sum_mu += mu[n]
    lam[m] = lam_m if w[m] > 0 or M == 1 else _min(lam_m, kappa * sum_mu)
    q = _dual_value(g, r, w, um0, um1, m, lam, mu, sum_mu, kappa, dmax)
    if upper - q <= CERT_ABS + CERT_REL * abs(upper):
        u_out[0], u_out[1] = u0, u1
        for n in range(M):
            d_out[n] = tau if n == m else dmax
        return upper, True, _min(q, upper)
    return np.inf, False, -np.inf if q != q else q


@_jit
def _weights(g, r, s, m, l, w):
    """w = l s, a row equal to an earlier one (not the top row) joined to it: their least slacks are equal,
    so the QP's value is that of one row with both weights; two equal kink rows would make the equalities
    singular."""
    for n in range(r.shape[0]):
        w[n] = l * s[n]
        for j in range(n):
            if n != m and j != m and w[j] > 0 and g[j, 0] == g[n, 0] and g[j, 1] == g[n, 1] and r[j] == r[n]:
                w[j] += w[n]
                w[n] = 0.0
                break


@_jit
def _solve_pair(g, r, um, m, kappa, dmax, tau, max_iter, u_out, d_out, w, isR, isK, a0, a_s, a_n, dl, two_wd, lam, mu):
    """One pair's active-set steps (the rest of the arguments are scratch rows of length M);
    writes its point into u_out, d_out when certified and returns (cost, certified, lower, steps)."""
    M = r.shape[0]
    um0, um1 = um[0], um[1]
    gm0, gm1, rm = g[m, 0], g[m, 1], r[m]
    # start where the top row alone is met at least cost (u = 0 if it already is)
    a2 = gm0 * gm0 + gm1 * gm1
    scale = _max(rm, 0.0) / a2 if a2 > 0 else 0.0
    u0, u1 = _clip(scale * gm0, -um0, um0), _clip(scale * gm1, -um1, um1)
    for n in range(M):
        a0[n] = r[n] - g[n, 0] * u0 - g[n, 1] * u1
    t = _max(a0[m], 0.0)
    regime = rm > 0
    kt = kappa * t if regime else 0.0
    for n in range(M):
        isR[n] = a0[n] > kt
        isK[n] = False
    lower = -np.inf
    steps = 0
    for it in range(1, max_iter + 1):
        steps = it
        s0, s1, ts, top_on, y0, y1, y2, k1, k2 = _pattern_solve(g, r, w, m, isR, isK, regime, kappa)
        for n in range(M):
            a_s[n] = r[n] - g[n, 0] * s0 - g[n, 1] * s1
        as_m = a_s[m]
        if not top_on:
            ts = as_m if regime else 0.0  # nothing weighs t: t = a_m
        ok_s = math.isfinite(s0 + s1 + ts)
        # ratio test along z -> z_s: the first row to leave its piece blocks
        kt0, kt1 = (kappa * t, kappa * ts) if regime else (0.0, 0.0)
        alpha_row, blocker = np.inf, 0
        n_kinks = 0
        for n in range(M):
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
        alpha_row = _max(alpha_row, 0.0)
        top0, top1 = (t, ts) if regime else (a0[m], as_m)  # T: t >= 0 must hold; S: a_m <= 0 must hold
        top_ratio = _max(top0 / (top0 - top1), 0.0) if (top1 < 0 if regime else top1 > 0) else np.inf
        alpha = _min(1.0, _min(alpha_row, top_ratio)) if ok_s else 0.0
        if not ok_s:
            s0, s1, ts = u0, u1, t
        n0 = _clip(u0 + alpha * (s0 - u0), -um0, um0)  # the pattern ignores the box: clip
        n1 = _clip(u1 + alpha * (s1 - u1), -um1, um1)
        t_new = t + alpha * (ts - t)
        at_min = ok_s and alpha >= 1.0
        by_top = ok_s and not at_min and top_ratio <= alpha_row
        by_row = ok_s and not at_min and not by_top

        # the new point, feasible: its objective is an upper bound; multipliers give the dual's
        for n in range(M):
            a_n[n] = r[n] - g[n, 0] * n0 - g[n, 1] * n1
        t_c = _max(a_n[m], 0.0)
        kt_c = kappa * t_c
        upper = n0 * n0 + n1 * n1
        feasible = t_c <= tau
        for n in range(M):
            d = t_c if n == m else _max(_max(a_n[n], kt_c), 0.0)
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
            lam[k1] = _min(_max(y1, 0.0), two_wd[k1])
        if kink2:
            lam[k2] = _min(_max(y2, 0.0), two_wd[k2])
        sum_mu = 0.0
        for n in range(M):
            mu[n] = two_wd[n] - lam[n]
            sum_mu += mu[n]
        # lambda_m: the solve's multiplier; when the top slack costs nothing (s_m = 0) the dual
        # has a kink at lambda_m = kappa sum mu (beyond it: -dmax per unit): rounding must not cross it
        lam_m = _max(y0, 0.0) if top_on else 0.0
        lam[m] = lam_m if w[m] > 0 else _min(lam_m, kappa * sum_mu)
        q = _dual_value(g, r, w, um0, um1, m, lam, mu, sum_mu, kappa, dmax)
        lower = _max(lower, -np.inf if q != q else q)
        if at_min and feasible and upper - q <= CERT_ABS + CERT_REL * abs(upper):
            u_out[0], u_out[1] = n0, n1
            d_out[:] = dl
            return upper, True, _min(lower, upper), steps

        # next patterns. A row blocked: a kink row joins the equalities (T; a third one at
        # one point is degenerate: left to PIQP), a smooth boundary switches piece (S).
        give_up = False
        if by_row:
            if regime:
                give_up = n_kinks >= 2
                isK[blocker], isR[blocker] = True, False
            else:
                isR[blocker] = not isR[blocker]
        # at the minimiser but not certified: release the kink row whose multiplier is worst
        # (below 0: the row itself does not bind, the priority row sets delta_n; above 2 w delta:
        # the priority row does not bind)
        v1 = _violation(y1, two_wd[k1]) if kink1 else 0.0
        v2 = _violation(y2, two_wd[k2]) if kink2 else 0.0
        worst = -1 if v1 <= 0 and v2 <= 0 else (k2 if v2 > v1 else k1)
        has_viol = worst >= 0
        # t reaching 0 while a kink row's multiplier is wrong: release that row first (T stays, at
        # t = 0); the flip to S would forget the kink and come back to it (a cycle)
        release_first = by_top and regime and has_viol
        if (at_min or release_first) and has_viol:
            isK[worst], isR[worst] = False, (y2 if worst == k2 else y1) > two_wd[worst]
            if release_first:
                t_new = 0.0
        # the top row blocked (T -> S at t = 0, S -> T at a_m = 0) or wants to be slack: rows re-read
        top_neg = at_min and not has_viol and top_on and y0 < 0
        if (by_top and not release_first) or top_neg:
            regime = by_top and not regime
            for n in range(M):
                isR[n] = a_n[n] > 0
                isK[n] = False
            t_new = 0.0
        if (at_min and not has_viol and not top_neg) or not ok_s or give_up:
            break  # stuck: left to PIQP
        u0, u1, t = n0, n1, t_new
        a0[:] = a_n
    cost, ok, q = _capped(g, r, w, um0, um1, m, kappa, dmax, tau, u_out, d_out, lam, mu)
    return cost, ok, _max(lower, q), steps


@_jit
def _solve_on_side(
    g, r, um, m, kappa, dmax, tau, max_iter, u_out, d_out, w, isR, isK, a0, a_s, a_n, dl, two_wd, lam, mu, side, gs, rs
):
    """The pair with u_k held at one bound (side: k = side // 2, sign + for even): the rows with column k
    folded into r, solved as a one-input QP, then certified on the pair's own dual (the box is in it)."""
    # sides 0-3: u_0 = +-um_0 or u_1 = +-um_1; 4-7: a corner (both held)
    b0 = um[0] if side in (0, 4, 5) else (-um[0] if side in (1, 6, 7) else 0.0)
    b1 = um[1] if side in (2, 4, 6) else (-um[1] if side in (3, 5, 7) else 0.0)
    M = r.shape[0]
    for n in range(M):
        gs[n, 0] = 0.0 if side in (0, 1) or side >= 4 else g[n, 0]
        gs[n, 1] = 0.0 if side >= 2 else g[n, 1]
        rs[n] = r[n] - g[n, 0] * b0 - g[n, 1] * b1
    c, ok, lo, steps = _solve_pair(
        gs, rs, um, m, kappa, dmax, tau, max_iter, u_out, d_out, w, isR, isK, a0, a_s, a_n, dl, two_wd, lam, mu
    )
    # the sub-problem's multipliers on the pair's own Lagrangian (valid whatever they are)
    sum_mu = 0.0
    for n in range(M):
        sum_mu += mu[n]
    q = _dual_value(g, r, w, um[0], um[1], m, lam, mu, sum_mu, kappa, dmax)
    if not ok:
        return np.inf, False, -np.inf if q != q else q, steps
    if side in (0, 1) or side >= 4:
        u_out[0] = b0
    if side >= 2:
        u_out[1] = b1
    upper = c + b0 * b0 + b1 * b1
    if upper - q <= CERT_ABS + CERT_REL * abs(upper):
        return upper, True, _min(q, upper), steps
    return np.inf, False, -np.inf if q != q else q, steps


@_jit
def _solve_all(Lg, r, s, u_max, rows, top, l, kappa, dmax, tau, max_iter, cost, u, delta, certified, lower):
    """Every pair (rows[k], top[k]) in turn; returns the most steps any pair took."""
    M = r.shape[1]
    w, a0, a_s, a_n, dl, two_wd, lam, mu = (
        np.empty(M),
        np.empty(M),
        np.empty(M),
        np.empty(M),
        np.empty(M),
        np.empty(M),
        np.empty(M),
        np.empty(M),
    )
    isR, isK = np.empty(M, np.bool_), np.empty(M, np.bool_)
    gs, rs = np.empty((M, 2)), np.empty(M)
    most = 0
    for k in range(rows.shape[0]):
        i = rows[k]
        if not (0 <= i < r.shape[0] and 0 <= top[k] < M):
            return -1  # no bounds checks in compiled code: the caller raises
        _weights(Lg[i], r[i], s[i], top[k], l, w)
        c, ok, lo, steps = _solve_pair(
            Lg[i],
            r[i],
            u_max[i],
            top[k],
            kappa,
            dmax,
            tau,
            max_iter,
            u[k],
            delta[k],
            w,
            isR,
            isK,
            a0,
            a_s,
            a_n,
            dl,
            two_wd,
            lam,
            mu,
        )
        if not ok:
            for side in range(8):
                c2, ok2, lo2, st2 = _solve_on_side(
                    Lg[i],
                    r[i],
                    u_max[i],
                    top[k],
                    kappa,
                    dmax,
                    tau,
                    max_iter,
                    u[k],
                    delta[k],
                    w,
                    isR,
                    isK,
                    a0,
                    a_s,
                    a_n,
                    dl,
                    two_wd,
                    lam,
                    mu,
                    side,
                    gs,
                    rs,
                )
                lo = max(lo, lo2)
                steps += st2
                if ok2:
                    c, ok = c2, ok2
                    break
        cost[k], certified[k], lower[k] = c, ok, lo
        most = max(most, steps)
    return most


def solve_pairs(
    Lg: np.ndarray,
    r: np.ndarray,
    s: np.ndarray,
    u_max: np.ndarray,
    top: np.ndarray,
    params: Params,
    max_iter: int = 10,
    rows: np.ndarray | None = None,
) -> PairBatch:
    """c_i(m) for P pairs: Lg (N, M, 2), r (N, M), s (N, M), u_max (N, 2), top (P,) int, and the
    pairs' robots rows (P,) int (default: pair k is row k, N = P).

    A primal active-set method on the pieces of F: from a point consistent with its
    pattern, move towards the pattern's minimiser until the first row changes piece
    (a kink row becomes an equality K; a smooth boundary just switches the piece);
    at the minimiser, release the kink or top row whose multiplier has the wrong sign
    (a kink row also when t reaches 0 on the way), or, if none has, certify the pair by
    the duality gap. Pairs still open after
    max_iter steps are left uncertified, with the best dual value as their lower bound.
    """
    M = r.shape[1]
    top = np.asarray(top, dtype=np.int64)
    rows = np.arange(top.size, dtype=np.int64) if rows is None else np.asarray(rows, dtype=np.int64)
    P = rows.size
    cost, lower = np.empty(P), np.empty(P)
    u, delta = np.zeros((P, 2)), np.zeros((P, M))
    certified = np.empty(P, dtype=bool)
    f = np.ascontiguousarray
    most = _solve_all(
        f(Lg, dtype=float),
        f(r, dtype=float),
        f(s, dtype=float),
        f(u_max, dtype=float),
        rows,
        top,
        float(params.l),
        float(params.kappa),
        float(params.delta_max),
        float(top_slack_cap(params, M)),
        int(max_iter),
        cost,
        u,
        delta,
        certified,
        lower,
    )
    if most < 0:
        raise ValueError(f"pairs: robot rows in [0, {r.shape[0]}) and top tasks in [0, {M}) expected")
    return PairBatch(cost, u, delta, certified, lower, most)
