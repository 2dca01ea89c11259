"""Many robot QPs, compiled (numba): an active-set solve per pair, certified by Lagrangian duality.

The pair (robot i, top task m) has the QP of `robot_qp`. For a given u its slacks are at their smallest
in closed form, so the QP is a convex piecewise quadratic in u alone; a guess of each row's state (a
pattern, `pair_pattern`) makes it one quadratic, and a primal active-set method (`pair_steps`) moves
between patterns. Exactness does not rest on the method: every iterate gives a feasible point (an upper
bound) and multipliers whose Lagrangian dual value (`pair_dual`) bounds the cost from below; a pair is
solved when the two meet within CERT_ABS + CERT_REL * |U|, far below the search's 1e-6. The steps clip u
to its box, so a pair whose optimum holds an input on its bound is solved again on that side (the input
fixed, its column folded into r: a one-input QP) and certified on the pair's own dual. A pair not
certified is tested for infeasibility in closed form (`pair_farkas`); the rest are reported as open and
the caller solves them by PIQP. The derivation: docs/method.md sec. 11.2.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
from numba import njit

from mrta.allocator import pair_dual, pair_farkas, pair_lines, pair_pattern, pair_steps
from mrta.allocator.kernel_cache import keep_in_step
from mrta.allocator.pair_dual import dual_value, fmin, gap_closes, nan_to_floor
from mrta.allocator.pair_farkas import pair_infeasible
from mrta.allocator.pair_lines import point_cost, solve_at_crossing, solve_at_top_crossing, solve_on_line
from mrta.allocator.pair_steps import solve_pair
from mrta.allocator.problem import Params
from mrta.allocator.robot_qp import top_slack_cap

_jit = njit(cache=True, error_model="numpy", nogil=True)  # as in pair_dual

SIDES = 8  # the box's sides a pair is tried on: u_0 = +-um_0, u_1 = +-um_1, then the four corners


@dataclass
class PairBatch:
    """Answers for P pairs. cost, u and delta are meaningful where certified."""

    cost: np.ndarray  # (P,) c_i(m) to CERT_ABS + CERT_REL |c| (inf where not certified)
    u: np.ndarray  # (P, 2)
    delta: np.ndarray  # (P, M)
    certified: np.ndarray  # (P,) bool
    lower: np.ndarray  # (P,) a valid lower bound on c_i(m) for every pair (the best dual value seen)
    infeasible: np.ndarray  # (P,) bool: proven infeasible by a Farkas certificate (not certified, cost inf)
    iterations: int  # active-set steps of the pair that took the most


@_jit
def _weights(g: np.ndarray, r: np.ndarray, s: np.ndarray, m: int, l: float, w: np.ndarray) -> None:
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
def _has_equal_rows(g: np.ndarray, r: np.ndarray) -> bool:
    """Whether two of a robot's rows are equal (else `_weights` is l s for every top task: checked once a robot)."""
    for n in range(r.shape[0]):
        for j in range(n):
            if g[j, 0] == g[n, 0] and g[j, 1] == g[n, 1] and r[j] == r[n]:
                return True
    return False


@_jit
def _side(um: np.ndarray, side: int) -> tuple[float, float, bool, bool]:
    """The inputs a side holds and which: (b0, b1, holds u_0, holds u_1); sides 0-3 one input, 4-7 corners."""
    hold0 = side in (0, 1) or side >= 4
    hold1 = side >= 2
    b0 = (um[0] if side in (0, 4, 5) else -um[0]) if hold0 else 0.0
    b1 = (um[1] if side in (2, 4, 6) else -um[1]) if hold1 else 0.0
    return b0, b1, hold0, hold1


@_jit
def _solve_on_side(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    scratch: np.ndarray,
    flags: np.ndarray,
    side: int,
    gs: np.ndarray,
    rs: np.ndarray,
) -> tuple[float, bool, float, int]:
    """The pair with its inputs held on one side of the box (`_side`): the held columns folded into r, solved
    as a QP in the free input (or none), then certified on the pair's own dual (the box is in it, so a wrong
    side only fails to certify). Returns (cost, certified, lower, steps) like `solve_pair`."""
    kappa, dmax, tau, max_iter = consts
    b0, b1, hold0, hold1 = _side(um, side)
    M = r.shape[0]
    for n in range(M):
        gs[n, 0] = 0.0 if hold0 else g[n, 0]
        gs[n, 1] = 0.0 if hold1 else g[n, 1]
        rs[n] = r[n] - g[n, 0] * b0 - g[n, 1] * b1
    c, ok, _, steps = solve_pair(gs, rs, um, m, kappa, dmax, tau, max_iter, u_out, d_out, w, scratch, flags)
    lam, mu = scratch[5], scratch[6]  # the side's multipliers: valid on the pair's own Lagrangian, whatever they are
    q = dual_value(g, r, w, um[0], um[1], m, lam, mu, mu.sum(), kappa, dmax)
    if not ok:
        return np.inf, False, nan_to_floor(q), steps
    if hold0:
        u_out[0] = b0
    if hold1:
        u_out[1] = b1
    upper = c + b0 * b0 + b1 * b1
    if gap_closes(upper, q):
        return upper, True, fmin(q, upper), steps
    return np.inf, False, nan_to_floor(q), steps


@_jit
def _solve_on_caps(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    work: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    live: np.ndarray,
) -> tuple[float, bool, float, int]:
    """The pair with task rows' slacks on their caps (`pair_lines`): where each row's cap line the box lets it
    reach crosses the top row's, on each such line, then where two of them cross. Returns (cost, certified,
    lower, steps) like `solve_pair`."""
    scratch, flags, gs, rs = work
    dmax = consts[1]
    n_live, lower, steps = 0, -np.inf, 0
    for n in range(r.shape[0]):
        if n != m and r[n] + abs(g[n, 0]) * um[0] + abs(g[n, 1]) * um[1] > dmax:
            live[n_live] = n
            n_live += 1
    for p in range(n_live):  # the top row's cap line crossing a row's: a vertex, closed form
        c, ok, lo = solve_at_top_crossing(g, r, w, um, m, live[p], consts, u_out, d_out, scratch[5], scratch[6])
        lower = max(lower, lo)
        if ok:
            return c, True, lower, steps
    for p in range(n_live):
        c, ok, lo, more = solve_on_line(g, r, um, m, live[p], consts, u_out, d_out, w, scratch, flags, gs, rs)
        lower, steps = max(lower, lo), steps + more
        if ok:
            return c, True, lower, steps
    for p in range(n_live):
        for p2 in range(p + 1, n_live):
            lines = (live[p], live[p2])
            c, ok, lo, more = solve_at_crossing(g, r, um, m, lines, consts, u_out, d_out, w, scratch, flags, gs, rs)
            lower, steps = max(lower, lo), steps + more
            if ok:
                return c, True, lower, steps
    return np.inf, False, lower, steps


@_jit
def _side_order(x: np.ndarray, um: np.ndarray, order: np.ndarray) -> None:
    """The sides to try (order, 8), first those where the steps' last iterate x holds an input on the box: its
    corner, then its sides; the rest in turn."""
    at0, at1 = abs(x[0]) >= um[0], abs(x[1]) >= um[1]
    s0, s1 = 0 if x[0] > 0 else 1, 2 if x[1] > 0 else 3
    corner = 4 + (0 if x[0] > 0 else 2) + (0 if x[1] > 0 else 1)
    n = 0
    for side in (corner if at0 and at1 else -1, s0 if at0 else -1, s1 if at1 else -1):
        if side >= 0:
            order[n] = side
            n += 1
    for side in range(SIDES):
        fresh = True
        for j in range(n):
            fresh = fresh and order[j] != side
        if fresh and n < SIDES:
            order[n] = side
            n += 1


@_jit
def _one_pair(
    g: np.ndarray,
    r: np.ndarray,
    um: np.ndarray,
    m: int,
    consts: tuple[float, float, float, int],
    u_out: np.ndarray,
    d_out: np.ndarray,
    w: np.ndarray,
    work: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    more_work: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
) -> tuple[float, bool, float, int, bool]:
    """One pair: the steps, then (unless its rows are proven infeasible) each side of the box, the guessed
    ones first, then the task rows' caps. Returns (cost, certified, lower, steps, infeasible)."""
    kappa, dmax, tau, max_iter = consts
    scratch, flags, gs, rs = work
    fb, fy, live, order = more_work
    c, ok, lo, steps = solve_pair(g, r, um, m, kappa, dmax, tau, max_iter, u_out, d_out, w, scratch, flags)
    if ok:
        return c, True, lo, steps, False
    _, feasible = point_cost(g, r, w, m, kappa, dmax, tau, u_out[0], u_out[1], d_out)  # the last iterate's
    if not feasible and pair_infeasible(g, r, um, m, dmax, tau, fb, live, fy):
        return np.inf, False, lo, steps, True
    _side_order(u_out, um, order)
    for j in range(SIDES):
        c, ok, lo_side, more = _solve_on_side(g, r, um, m, consts, u_out, d_out, w, scratch, flags, order[j], gs, rs)
        lo, steps = max(lo, lo_side), steps + more
        if ok:
            return c, True, lo, steps, False
    c, ok, lo_caps, more = _solve_on_caps(g, r, um, m, consts, u_out, d_out, w, work, live)
    return c, ok, max(lo, lo_caps), steps + more, False


@_jit
def _solve_all(
    Lg: np.ndarray,
    r: np.ndarray,
    s: np.ndarray,
    u_max: np.ndarray,
    rows: np.ndarray,
    top: np.ndarray,
    params: tuple[float, float, float, float, int],
    cost: np.ndarray,
    u: np.ndarray,
    delta: np.ndarray,
    certified: np.ndarray,
    lower: np.ndarray,
    infeasible: np.ndarray,
) -> int:
    """Every pair (rows[k], top[k]) in turn; returns the most steps any pair took (-1: an index out of range)."""
    l, kappa, dmax, tau, max_iter = params
    consts = (kappa, dmax, tau, max_iter)
    M = r.shape[1]
    w, scratch, flags = np.empty(M), np.empty((7, M)), np.empty((2, M), np.bool_)
    work = (scratch, flags, np.empty((M, 2)), np.empty(M))
    more_work = (np.empty(M), np.empty(M), np.empty(M, np.int64), np.empty(SIDES, np.int64))
    most, last, equal = 0, -1, False
    for k in range(rows.shape[0]):
        i, m = rows[k], top[k]
        if not (0 <= i < r.shape[0] and 0 <= m < M):
            return -1  # no bounds checks in compiled code: the caller raises
        if i != last:
            last, equal = i, _has_equal_rows(Lg[i], r[i])
        if equal:
            _weights(Lg[i], r[i], s[i], m, l, w)
        else:
            for n in range(M):
                w[n] = l * s[i, n]
        c, ok, lo, steps, bad = _one_pair(Lg[i], r[i], u_max[i], m, consts, u[k], delta[k], w, work, more_work)
        cost[k], certified[k], lower[k], infeasible[k] = c, ok, lo, bad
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

    Each pair: up to max_iter active-set steps (`pair_steps`), then, if still open, the same on each side
    of the input box in turn. Pairs still open are left uncertified, with the best dual value seen as
    their lower bound, and flagged infeasible where a Farkas certificate proves it (`pair_farkas`).
    """
    M = r.shape[1]
    top = np.asarray(top, dtype=np.int64)
    rows = np.arange(top.size, dtype=np.int64) if rows is None else np.asarray(rows, dtype=np.int64)
    P = rows.size
    cost, lower = np.empty(P), np.empty(P)
    u, delta = np.zeros((P, 2)), np.zeros((P, M))
    certified, infeasible = np.empty(P, dtype=bool), np.empty(P, dtype=bool)
    f = np.ascontiguousarray
    consts = (float(params.l), float(params.kappa), float(params.delta_max), float(top_slack_cap(params, M)))
    most = _solve_all(
        f(Lg, dtype=float),
        f(r, dtype=float),
        f(s, dtype=float),
        f(u_max, dtype=float),
        rows,
        top,
        (*consts, int(max_iter)),
        cost,
        u,
        delta,
        certified,
        lower,
        infeasible,
    )
    if most < 0:
        raise ValueError(f"pairs: robot rows in [0, {r.shape[0]}) and top tasks in [0, {M}) expected")
    return PairBatch(cost, u, delta, certified, lower, infeasible, int(most))


keep_in_step("pair_qp", (pair_dual, pair_farkas, pair_lines, pair_pattern, pair_steps, sys.modules[__name__]))
