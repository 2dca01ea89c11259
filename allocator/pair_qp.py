"""Many robot QPs at once, natively in numpy: an active-set solve certified by Lagrangian duality.

The pair (robot i, top task m) has the QP of `robot_qp`. Writing a_n(u) = r_n - Lg_n . u
and w_n = l s_n, its slacks are at their smallest for a given u,
    t = delta_m = max(0, a_m(u)),   delta_n = max(a_n(u), kappa t, 0)  (n != m),
(larger slacks only cost more), so the QP is a convex piecewise quadratic in u alone,
    F(u) = ||u||^2 + w_m t^2 + sum_{n != m} w_n delta_n^2,
on the box, with the hard caps t <= delta_max/kappa and delta_n <= delta_max.
Each other row is in one of three states: R (its own row sets delta_n = a_n),
P (the priority row sets delta_n = kappa t) or K (both: a_n = kappa t > 0, where F has a
kink); the top row is either met with t = a_m >= 0 (regime T) or slack with t = 0 (S).
A guess of the states (a pattern) makes F one quadratic, with up to two kink lines as
equalities: a 3x3 solve. A primal active-set method moves between patterns.

Exactness does not rest on the method. Every iterate is turned into a feasible point
(its objective is an upper bound U) and into multipliers lambda, mu >= 0 of the task
and priority rows, whose Lagrangian dual value q(lambda, mu) <= c_i(m) has a closed form
(the Lagrangian separates over u and each slack on their boxes). A pair is solved when
U - q <= CERT_ABS + CERT_REL * |U|: its cost is then known to that accuracy, far below
the search's 1e-6. Pairs not certified (active input bounds or slack caps, joint
infeasibility, degenerate kinks) are reported as such; the caller solves them by PIQP.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from allocator.problem import Params
from allocator.robot_qp import top_slack_cap

CERT_ABS = 1e-12  # duality-gap acceptance, absolute ...
CERT_REL = 1e-10  # ... plus relative to the pair's cost


@dataclass
class PairBatch:
    """Answers for P pairs. cost, u and delta are meaningful where certified."""

    cost: np.ndarray  # (P,) c_i(m) to CERT_ABS + CERT_REL |c| (inf where not certified)
    u: np.ndarray  # (P, 2)
    delta: np.ndarray  # (P, M)
    certified: np.ndarray  # (P,) bool
    lower: np.ndarray  # (P,) a valid lower bound on c_i(m) for every pair (the best dual value seen)
    iterations: int


class _Pairs:
    """A batch's per-pair constants, computed once and gathered for the pairs still open.

    Small batches are bound by numpy's per-call cost, not by arithmetic: the row sums the
    steps need are batched matrix products with stacked constants, single rows are read by
    flat indices (`tf`: each pair's top row) and batches are gathered by `take`, which on
    these sizes is several times cheaper than fancy or mask indexing.
    """

    _GATHERED = ("top", "g0", "g1", "r", "gr", "quad", "um0", "um1", "w", "oth", "wt", "ww")

    def __init__(self, Lg, r, s, u_max, top, params: Params):
        P, M = r.shape
        self.top = top
        self.g0, self.g1, self.r = np.ascontiguousarray(Lg[..., 0]), np.ascontiguousarray(Lg[..., 1]), r
        self.gr = np.concatenate((Lg, r[..., None]), axis=2)  # (P, M, 3): g0, g1, r per row
        g0, g1 = self.g0, self.g1
        # products for sum_n w_n (g g^T, g r)_n in one matrix product per step
        self.quad = np.stack((g0 * g0, g0 * g1, g1 * g1, g0 * r, g1 * r), axis=2)
        self.um0, self.um1 = u_max[:, 0], u_max[:, 1]
        self.w = params.l * s
        oth = np.ones((P, M), dtype=bool)
        oth.reshape(-1)[np.arange(P) * M + top] = False
        self.oth = oth
        self.wt = oth & (self.w > 0)  # rows whose slack costs something
        self.ww = self.w * self.wt
        self._top_rows()

    def _top_rows(self):
        P, M = self.w.shape
        self.tf = np.arange(0, P * M, M) + self.top  # flat index of each pair's top row
        self.gm0, self.gm1, self.rm, self.wm = (x.take(self.tf) for x in (self.g0, self.g1, self.r, self.w))

    def take(self, rows: np.ndarray) -> "_Pairs":
        out = object.__new__(_Pairs)
        for k in self._GATHERED:
            setattr(out, k, getattr(self, k).take(rows, axis=0))
        out._top_rows()
        return out

    def residual(self, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """a_n(u) = r_n - Lg_n . u for every row, (P, M)."""
        return self.r - self.g0 * u0[:, None] - self.g1 * u1[:, None]


def _sym3_solve(G, b):
    """Solve symmetric 3x3 systems G y = b given as G = (g00, g01, g02, g11, g12, g22), b (3, L); y (3, L)."""
    g00, g01, g02, g11, g12, g22 = G
    c00, c01, c02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11
    c11, c12, c22 = g00 * g22 - g02 * g02, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01
    det = g00 * c00 + g01 * c01 + g02 * c02
    b0, b1, b2 = b
    return np.stack((c00 * b0 + c01 * b1 + c02 * b2, c01 * b0 + c11 * b1 + c12 * b2,
                     c02 * b0 + c12 * b1 + c22 * b2)) / det


def _pattern_solve(d: _Pairs, regime, isR, isK, kappa):
    """The pattern's minimiser in z = (u, t), and the multipliers of its equalities.

    The pattern's objective is ||u||^2 + W t^2 + sum_R w_n (r_n - g_n . u)^2 with
    W = w_m + kappa^2 sum_{P, K rows} w_n, subject to equalities: in regime T the top row
    g_m . u + t = r_m and each kink row g_j . u + kappa t = r_j; in regime S (or when
    nothing weighs t) the top row is free and t plays no part. t stays an explicit
    variable so that the huge kappa^2 weight never meets the u block: the top row's tiny
    residual and its multiplier come out accurately (eliminating t loses ~4 digits on
    them at kappa = 1e4). Returns u0, u1, t, top_on, y (lambda_m, and with kink rows
    lambda_k1, lambda_k2), and the kink rows k1, k2 with has1, has2.
    """
    L, M = d.w.shape
    wr = d.ww * isR
    W = d.wm + kappa**2 * (d.ww - wr).sum(1)
    top_on = regime & (W > 0)  # without a weight on t the top row never binds: t = a_m(u), free
    s00, h01, s11, b0, b1 = np.matmul(wr[:, None, :], d.quad)[:, 0].T  # sum_R w (g g^T, g r)
    h00, h11 = 1.0 + s00, 1.0 + s11
    det = h00 * h11 - h01 * h01  # >= 1: Q = (I + sum_R w g g^T)^-1 is well conditioned
    q00, q01, q11 = h11 / det, -h01 / det, h00 / det
    uf0, uf1 = q00 * b0 + q01 * b1, q01 * b0 + q11 * b1  # the minimiser without equalities
    ht = 0.5 / np.where(top_on, W, 1.0)
    # equality rows j (ex_j, ey_j, et_j) . z = f_j, stacked (J, L): row 0 is the top row, then
    # up to two kink rows (a third one at one point is degenerate: the caller gives up);
    # unused rows are zero and get an identity pivot (right-hand side 0, y = 0)
    k1 = k2 = np.zeros(L, dtype=int)
    has1 = has2 = np.zeros(L, dtype=bool)
    if isK.any():
        base = np.arange(0, L * M, M)
        k1 = isK.argmax(1)
        has1 = isK.reshape(-1)[base + k1] & top_on
        rest = isK.copy()
        rest.reshape(-1)[base + k1] = False
        k2 = rest.argmax(1)
        has2 = rest.reshape(-1)[base + k2] & top_on
        at = np.stack((d.tf, base + k1, base + k2))
        use = np.stack((top_on, has1, has2)).astype(float)
        et = use * np.array([[1.0], [kappa], [kappa]])
    else:
        at = d.tf[None]
        use = et = top_on.astype(float)[None]
    ex, ey, f = d.g0.take(at) * use, d.g1.take(at) * use, d.r.take(at) * use
    # H^-1 e_j with H^-1 = blockdiag(Q / 2, 1 / (2 W))
    hx = 0.5 * (q00 * ex + q01 * ey)
    hy = 0.5 * (q01 * ex + q11 * ey)
    hz = ht * et
    rhs = f - ex * uf0 - ey * uf1
    gram = ex[:, None] * hx + ey[:, None] * hy + et[:, None] * hz  # (J, J, L)
    pad = 1.0 - use
    if len(at) == 3:
        y = _sym3_solve((gram[0, 0] + pad[0], gram[0, 1], gram[0, 2], gram[1, 1] + pad[1], gram[1, 2],
                         gram[2, 2] + pad[2]), rhs)
    else:
        y = rhs / (gram[0] + pad)
    u0 = uf0 + (y * hx).sum(0)
    u1 = uf1 + (y * hy).sum(0)
    t = (y * hz).sum(0)
    return u0, u1, t, top_on, y, k1, k2, has1, has2


def _dual_value(d: _Pairs, lam, mu, kappa, dmax):
    """q(lambda, mu) = min over the boxes of the Lagrangian: a lower bound on the pair's cost for any lambda, mu >= 0."""
    v0, v1, vr = np.matmul(lam[:, None, :], d.gr)[:, 0].T  # sum_n lambda_n (g0, g1, r)_n
    x0 = np.minimum(np.maximum(0.5 * v0, -d.um0), d.um0)
    x1 = np.minimum(np.maximum(0.5 * v1, -d.um1), d.um1)
    c = lam + mu
    c.reshape(-1)[d.tf] = lam.take(d.tf) - kappa * mu.sum(1)  # the top slack; the same expression as the caller's pull
    x = np.minimum(np.maximum(c / (2.0 * d.w), 0.0), dmax)
    val = np.where(d.w > 0, d.w * x * x - c * x, -np.maximum(c, 0.0) * dmax)
    return vr + x0 * x0 + x1 * x1 - v0 * x0 - v1 * x1 + val.sum(1)


def solve_pairs(Lg: np.ndarray, r: np.ndarray, s: np.ndarray, u_max: np.ndarray, top: np.ndarray,
                params: Params, max_iter: int = 10) -> PairBatch:
    """c_i(m) for P pairs at once: Lg (P, M, 2), r (P, M), s (P, M), u_max (P, 2), top (P,) int.

    A primal active-set method on the pieces of F: from a point consistent with its
    pattern, move towards the pattern's minimiser until the first row changes piece
    (a kink row becomes an equality K; a smooth boundary just switches the piece);
    at the minimiser, release the kink or top row whose multiplier has the wrong sign,
    or, if none has, certify the pair by the duality gap. Pairs still open after
    max_iter steps are left uncertified, with the best dual value as their lower bound.
    """
    P, M = r.shape
    kappa, dmax, tau = params.kappa, params.delta_max, top_slack_cap(params, M)
    full = _Pairs(Lg, r, s, u_max, top, params)
    # start where the top row alone is met at least cost (u = 0 if it already is)
    a2 = full.gm0**2 + full.gm1**2
    scale = np.maximum(full.rm, 0.0) / np.where(a2 > 0, a2, 1.0) * (a2 > 0)
    U0 = np.minimum(np.maximum(scale * full.gm0, -full.um0), full.um0)
    U1 = np.minimum(np.maximum(scale * full.gm1, -full.um1), full.um1)
    A = full.residual(U0, U1)
    T = np.maximum(A.take(full.tf), 0.0)
    REG = full.rm > 0
    ISR = A > (kappa * T * REG)[:, None]
    ISK = np.zeros((P, M), dtype=bool)

    cost = np.empty(P)
    cost.fill(np.inf)
    lower_all = -cost
    best_u = np.zeros((P, 2))
    best_d = np.zeros((P, M))
    done = np.zeros(P, dtype=bool)
    errs = np.seterr(all="ignore")  # singular patterns give inf/nan: such pairs are not certified
    try:
        it = _iterate(full, max_iter, kappa, dmax, tau, U0, U1, T, REG, ISR, ISK, A, cost, lower_all, best_u, best_d,
                      done)
    finally:
        np.seterr(**errs)
    return PairBatch(cost, best_u, best_d, done, lower_all, it)


def _iterate(full, max_iter, kappa, dmax, tau, U0, U1, T, REG, ISR, ISK, A, cost, lower_all, best_u, best_d, done):
    """The active-set steps from the start (U0, U1, T, REG, ISR, ISK, A); fills the result arrays
    (cost, lower_all, best_u, best_d, done) in place and returns the steps taken."""
    P, M = full.w.shape
    live = np.arange(P)  # the pairs still open; d and the state below hold just those
    d = full
    u0, u1, t, regime, isR, isK, a0 = U0, U1, T, REG, ISR, ISK, A
    it = 0
    for it in range(1, max_iter + 1):
        L = live.size
        li = np.arange(L)
        tf = d.tf
        s0, s1, ts, top_on, y, k1, k2, has1, has2 = _pattern_solve(d, regime, isR, isK, kappa)
        a_s = d.residual(s0, s1)
        as_m = a_s.take(tf)
        ts = np.where(top_on, ts, np.where(regime, as_m, 0.0))  # nothing weighs t: t = a_m
        ok_s = np.isfinite(s0 + s1 + ts)
        # ratio test along z -> z_s: the first row to leave its piece blocks
        kt0, kt1 = kappa * t * regime, kappa * ts * regime
        phi0, phi1 = a0 - kt0[:, None], a_s - kt1[:, None]
        cross = d.wt & ~isK & np.where(isR, phi1 < 0, phi1 > 0)
        top0 = np.where(regime, t, a0.take(tf))  # T: t >= 0 must hold; S: a_m <= 0 must hold
        top1 = np.where(regime, ts, as_m)
        top_cross = np.where(regime, top1 < 0, top1 > 0)
        ratio = np.where(cross, phi0 / (phi0 - phi1), np.inf)
        top_ratio = np.maximum(np.where(top_cross, top0 / (top0 - top1), np.inf), 0.0)
        blocker = ratio.argmin(1)
        alpha_row = np.maximum(ratio.reshape(-1)[li * M + blocker], 0.0)
        alpha = np.where(ok_s, np.minimum(1.0, np.minimum(alpha_row, top_ratio)), 0.0)
        if not ok_s.all():
            s0, s1, ts = np.where(ok_s, s0, u0), np.where(ok_s, s1, u1), np.where(ok_s, ts, t)
        n0 = np.minimum(np.maximum(u0 + alpha * (s0 - u0), -d.um0), d.um0)  # the pattern ignores the box: clip
        n1 = np.minimum(np.maximum(u1 + alpha * (s1 - u1), -d.um1), d.um1)
        t_new = t + alpha * (ts - t)
        at_min = ok_s & (alpha >= 1.0)
        by_top = ok_s & ~at_min & (top_ratio <= alpha_row)
        by_row = ok_s & ~at_min & ~by_top

        # the new point, feasible: its objective is an upper bound; multipliers give the dual's
        a_n = d.residual(n0, n1)
        t_c = np.maximum(a_n.take(tf), 0.0)
        kt_c = kappa * t_c
        delta = np.maximum(a_n, kt_c[:, None]) * d.oth
        np.maximum(delta, 0.0, out=delta)
        delta.reshape(-1)[tf] = t_c
        two_wd = 2.0 * d.w * delta * d.wt
        # other rows: lambda_n + mu_n = 2 w_n delta_n, split by where the point has them
        lam = np.where(top_on[:, None] & (a_n < kt_c[:, None]), 0.0, two_wd)
        kinks = has1.any()
        if kinks:  # the kink rows' lambda_j from the solve
            lam_k = np.empty((L, M))
            lam_k.fill(np.nan)
            flat = lam_k.reshape(-1)
            flat[(li * M + k1)[has1]] = y[1][has1]
            flat[(li * M + k2)[has2]] = y[2][has2]
            kink = ~np.isnan(lam_k)
            lam = np.where(kink, np.minimum(np.maximum(np.where(kink, lam_k, 0.0), 0.0), two_wd), lam)
        mu = two_wd - lam
        # lambda_m: the solve's multiplier; when the top slack costs nothing (s_m = 0) the dual
        # has a kink at lambda_m = kappa sum mu (beyond it: -dmax per unit): rounding must not cross it
        pull = kappa * mu.sum(1)
        lam_m = np.where(top_on, np.maximum(y[0], 0.0), 0.0)
        lam.reshape(-1)[tf] = np.where(d.wm > 0, lam_m, np.minimum(lam_m, pull))
        upper = n0 * n0 + n1 * n1 + (d.w * delta * delta).sum(1)
        feasible = (t_c <= tau) & (delta <= dmax).all(1)
        lower = _dual_value(d, lam, mu, kappa, dmax)
        lower = np.where(np.isnan(lower), -np.inf, lower)
        lower_all[live] = np.maximum(lower_all[live], lower)
        ok = at_min & feasible & (upper - lower <= CERT_ABS + CERT_REL * np.abs(upper))
        if ok.any():
            okx = np.flatnonzero(ok)
            sel = live[okx]
            cost[sel] = upper[okx]
            best_u[sel] = np.stack((n0[okx], n1[okx]), axis=1)
            best_d[sel] = delta.take(okx, axis=0)
            done[sel] = True

        # next patterns. A row blocked: a kink row joins the equalities (T; a third one at
        # one point is degenerate: left to PIQP), a smooth boundary switches piece (S).
        nR, nK, nreg = isR.copy(), isK.copy(), regime.copy()
        give_up = np.zeros(L, dtype=bool)
        if by_row.any():
            br = by_row & regime
            give_up = br & (isK.sum(1) >= 2)
            at = (li * M + blocker)[br]
            nK.reshape(-1)[at], nR.reshape(-1)[at] = True, False
            at = (li * M + blocker)[by_row & ~regime]
            nR.reshape(-1)[at] = ~isR.reshape(-1)[at]
        # at the minimiser but not certified: release the kink row whose multiplier is worst
        has_viol = np.zeros(L, dtype=bool)
        if kinks:
            wrong_low = kink & (lam_k < 0)  # the row itself does not bind: the priority row sets delta_n
            wrong_high = kink & (lam_k > two_wd)  # the priority row does not bind
            viol = np.where(wrong_low, -lam_k, np.where(wrong_high, lam_k - two_wd, 0.0))
            worst = viol.argmax(1)
            has_viol = viol.reshape(-1)[li * M + worst] > 0
            rel = at_min & ~ok & has_viol
            at = (li * M + worst)[rel]
            nK.reshape(-1)[at], nR.reshape(-1)[at] = False, wrong_high.reshape(-1)[at]
        # the top row blocked (T -> S at t = 0, S -> T at a_m = 0) or wants to be slack: rows re-read
        top_neg = at_min & ~ok & ~has_viol & top_on & (y[0] < 0)
        flip = by_top | top_neg
        if flip.any():
            nreg[flip] = by_top[flip] & ~regime[flip]
            nR[flip] = a_n[flip] > 0
            nK[flip] = False
            t_new[flip] = 0.0
        stuck = (at_min & ~ok & ~has_viol & ~top_neg) | ~ok_s | give_up
        keep = ~ok & ~stuck
        if keep.all():
            u0, u1, t, regime, isR, isK, a0 = n0, n1, t_new, nreg, nR, nK, a_n
            continue
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            break
        live = live[kept]
        d = full.take(live)
        u0, u1, t, regime = n0[kept], n1[kept], t_new[kept], nreg[kept]
        isR, isK, a0 = nR.take(kept, axis=0), nK.take(kept, axis=0), a_n.take(kept, axis=0)
    np.minimum(lower_all, cost, out=lower_all)
    return it
