"""Lower bounds b_i(m) <= c_i(m) on the pair costs, for every pair at once (vectorised).

The search (`miqp`) prunes every pair whose bound cannot beat the incumbent; the
tighter the bounds, the fewer pair QPs it solves. Both bounds are valid for any
input; neither needs a QP solve.
"""

from __future__ import annotations

import numpy as np

from mrta.allocator.problem import Problem
from mrta.allocator.robot_qp import top_slack_cap


def top_row_bounds(problem: Problem) -> np.ndarray:
    """Closed-form b_i(m) <= c_i(m) from the top row alone (vectorised).

    With m on top, delta_m =: t <= top_slack_cap and every other slack
    delta_n >= kappa t, so the cost is at least ||u||^2 + w t^2 with
    w = l (s_m + kappa^2 sum_{n != m} s_n), subject to Lg_m . u >= r_m - t.
    Dropping the box on u, min ||u||^2 = (r_m - t)_+^2 / |Lg_m|^2, and the
    remaining 1-D problem in t has the closed form used below.
    """
    p = problem.params
    s = problem.s
    w = p.l * (s + p.kappa**2 * (s.sum(axis=1, keepdims=True) - s))
    q = problem.r
    a = np.sum(problem.Lg**2, axis=2)
    tau = top_slack_cap(p, problem.n_tasks)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(q / (a * w + 1.0), 0.0, tau)
        t = np.where(a > 0, t, np.minimum(np.maximum(q, 0.0), tau))
        rest = np.maximum(q - t, 0.0)
        lb = w * t**2 + np.where(a > 0, rest**2 / a, np.where(rest > 0, np.inf, 0.0))
    return np.where(q > 0, lb, 0.0)


def _penalty(problem: Problem, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """R(u), its gradient and its Hessian for every pair (i, top m); u is (N, M, 2): one input per pair.

    With slacks at their smallest for a given u (t = delta_m = (r_m - Lg_m.u)_+,
    delta_n = max(0, r_n - Lg_n.u, kappa t)), the pair's cost is
    ||u||^2 + R(u), R = l s_m t^2 + l sum_{n != m} s_n delta_n^2: convex in u
    on the whole box (the hard caps on the slacks are left out).
    """
    p = problem.params
    M = problem.n_tasks
    Lg, s = problem.Lg, problem.s  # (N, M, 2), (N, M)
    resid = problem.r[:, None, :] - np.einsum("ink,imk->imn", Lg, u)  # [i, top, row]
    idx = np.arange(M)
    t = np.maximum(resid[:, idx, idx], 0.0)  # (N, M)
    kt = p.kappa * t[:, :, None]
    other = ~np.eye(M, dtype=bool)[None]
    via_row = other & (resid > 0) & (resid >= kt)  # delta_n set by its own row
    via_top = other & ~via_row & (kt > 0)  # delta_n set by the priority row
    delta = np.where(via_row, resid, np.where(via_top, kt, 0.0))
    weight = p.l * s[:, None, :]  # [i, top, row]
    R = p.l * s * t**2 + np.sum(np.where(other, weight * delta**2, 0.0), axis=2)
    # d delta_n / du: -Lg_n via its row, -kappa Lg_m via the top row
    coef_row = np.where(via_row, 2.0 * weight * delta, 0.0)  # multiplies -Lg_n
    coef_top = 2.0 * p.l * s * t + p.kappa * np.sum(np.where(via_top, 2.0 * weight * delta, 0.0), axis=2)
    grad = -np.einsum("imn,ink->imk", coef_row, Lg) - coef_top[:, :, None] * Lg
    # Hessian of the active quadratic pieces (2x2 per pair, as [h00, h01, h11])
    curv_row = np.where(via_row, 2.0 * weight, 0.0)
    curv_top = 2.0 * p.l * s * (t > 0) + p.kappa**2 * np.sum(np.where(via_top, 2.0 * weight, 0.0), axis=2)
    L0, L1 = Lg[..., 0], Lg[..., 1]
    hess = [np.einsum("imn,in->im", curv_row, a * b) + curv_top * a * b for a, b in ((L0, L0), (L0, L1), (L1, L1))]
    return R, grad, hess


def _linearised_bound(problem: Problem, u0: np.ndarray, R: np.ndarray, g: np.ndarray) -> np.ndarray:
    """min over the box of ||u||^2 + R(u0) + g . (u - u0), g = grad R(u0): a lower bound for any u0.

    R is convex, so its tangent plane at any u0 lies below it; the box
    minimum of ||u||^2 + g.u is separable (u_k = clip(-g_k/2)). The bound is
    exact when u0 is the pair's minimiser and no slack cap binds there.
    """
    umax = problem.u_max[:, None, :]
    u = np.clip(-g / 2.0, -umax, umax)
    bound: np.ndarray = R - np.sum(g * u0, axis=2) + np.sum(u**2 + g * u, axis=2)
    return bound


def pair_lower_bounds(problem: Problem, newton_steps: int = 2) -> np.ndarray:
    """b_i(m) <= c_i(m) for every pair, tight when the pair's slack caps do not bind.

    A few projected Newton steps on every pair's reduced cost find points
    near the minimisers; the tangent-plane bound at each iterate is valid
    whatever the iterate, so the steps only affect tightness, never validity.
    """
    bound = top_row_bounds(problem)
    umax = problem.u_max[:, None, :]
    # start where the top row alone is met at least cost: u = r_m Lg_m / |Lg_m|^2
    a = np.sum(problem.Lg**2, axis=2, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(a > 0, np.maximum(problem.r, 0.0)[..., None] * problem.Lg / a, 0.0)
    u = np.clip(u, -umax, umax)
    for k in range(newton_steps + 1):
        R, g, (h00, h01, h11) = _penalty(problem, u)
        bound = np.maximum(bound, _linearised_bound(problem, u, R, g))
        if k == newton_steps:
            break
        h00, h11 = h00 + 2.0, h11 + 2.0  # + Hessian of ||u||^2
        grad = g + 2.0 * u
        # Projected Newton (Bertsekas): a coordinate on its bound with the
        # gradient pushing outwards stays there; Newton on the free ones.
        held = ((u <= -umax + 1e-12) & (grad > 0)) | ((u >= umax - 1e-12) & (grad < 0))
        f0, f1 = ~held[..., 0], ~held[..., 1]
        both = f0 & f1
        step = np.zeros_like(u)
        with np.errstate(all="ignore"):  # extreme kappa can overflow: such steps are dropped below
            det = h00 * h11 - h01 * h01
            step[..., 0] = np.where(
                both, (h11 * grad[..., 0] - h01 * grad[..., 1]) / det, np.where(f0, grad[..., 0] / h00, 0.0)
            )
            step[..., 1] = np.where(
                both, (h00 * grad[..., 1] - h01 * grad[..., 0]) / det, np.where(f1, grad[..., 1] / h11, 0.0)
            )
        step[~np.isfinite(step)] = 0.0
        u_next = np.clip(u - step, -umax, umax)
        if np.max(np.abs(u_next - u)) < 1e-12:  # every pair converged: the bound is as tight as it gets
            break
        u = u_next
    return bound
