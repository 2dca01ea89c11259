"""Proofs that a pair (robot, top task) is infeasible: a Farkas certificate, checked with a margin.

With top task m the slacks can be at their least for u (`robot_qp._least_slacks`), so the pair is
feasible iff some u in the box meets the M half-planes
    Lg_m . u >= r_m - tau,   Lg_n . u >= r_n - delta_max  (n != m),   tau = `top_slack_cap`
(the priority rows then cap every other slack at kappa t <= delta_max). A 2-variable LP: HiGHS
(scipy's linprog) maximises the margin e of all rows at once; when e < 0 its dual multipliers y >= 0
combine the rows into one that no u in the box meets:
    sum_j y_j b_j  >  |sum_j y_j Lg_j| . u_max,
which is checked here in floating point with a margin far above its rounding. A pair is called
infeasible only when that check passes: an interior-point solver's "infeasible" is not a proof. The
multipliers come from `pair_farkas` (closed form, compiled); HiGHS is asked only when its best ray is
too close to the margin to decide.
"""

from __future__ import annotations

import numpy as np

from mrta.allocator.pair_farkas import MARGIN_REL, best_certificate
from mrta.allocator.problem import Params
from mrta.allocator.robot_qp import top_slack_cap

# `pair_farkas`'s best ratio below this: the rows are feasible (no multipliers can pass), HiGHS not asked.
FEASIBLE_BELOW = -1e-6


def half_planes(r: np.ndarray, top: int, params: Params) -> np.ndarray:
    """The right-hand sides b (M,) of the pair's feasibility rows Lg_j . u >= b_j."""
    b: np.ndarray = np.asarray(r, dtype=float) - params.delta_max
    b[top] = r[top] - top_slack_cap(params, r.shape[0])
    return b


def farkas_holds(Lg: np.ndarray, b: np.ndarray, u_max: np.ndarray, y: np.ndarray) -> bool:
    """Whether multipliers y >= 0 prove {u in the box : Lg u >= b} empty, with a margin."""
    y = np.asarray(y, dtype=float)
    if y.shape != b.shape or not np.all(np.isfinite(y)) or np.any(y < 0) or not np.any(y > 0):
        return False
    v = y @ Lg
    excess = float(y @ b - np.abs(v) @ u_max)
    scale = float(y @ (np.abs(b) + np.abs(Lg) @ u_max))
    return excess > MARGIN_REL * scale + 1e-300


def infeasibility_certificate(
    Lg: np.ndarray, r: np.ndarray, u_max: np.ndarray, top: int, params: Params, hard: np.ndarray | None = None
) -> np.ndarray | None:
    """Multipliers y (M,) proving the pair infeasible (`farkas_holds`), or None when there is no proof.

    hard: [Lb_x, Lb_y, rb], a row Lb . u >= rb without a slack (Problem.barrier): one more half-plane,
    whose multiplier is y's last (M + 1)."""
    b = half_planes(r, top, params)
    if hard is not None:
        Lg, b = np.vstack((Lg, hard[None, :2])), np.append(b, hard[2])
    Lg, u_max = np.ascontiguousarray(Lg, dtype=float), np.ascontiguousarray(u_max, dtype=float)
    y = np.empty(b.size)
    best = best_certificate(Lg, b, u_max, np.empty(b.size, dtype=np.int64), y)
    if best > MARGIN_REL and farkas_holds(Lg, b, u_max, y):
        return y
    if best < FEASIBLE_BELOW:
        return None
    return _highs_certificate(Lg, b, u_max)


def _highs_certificate(Lg: np.ndarray, b: np.ndarray, u_max: np.ndarray) -> np.ndarray | None:
    """The multipliers of HiGHS' largest-margin LP, when they pass `farkas_holds` (else None)."""
    from scipy.optimize import linprog

    sigma = 1.0 + np.abs(Lg) @ u_max + np.abs(b)  # each row's margin in units of its own size
    # variables (u0, u1, e): maximise e subject to Lg_j . u - sigma_j e >= b_j, u in the box, e <= 1
    A = np.hstack([-Lg, sigma[:, None]])
    bounds = [(-u_max[0], u_max[0]), (-u_max[1], u_max[1]), (None, 1.0)]
    res = linprog(np.array([0.0, 0.0, -1.0]), A_ub=A, b_ub=-b, bounds=bounds, method="highs")
    if res.status != 0 or -res.fun >= 0:
        return None
    y = np.maximum(-np.asarray(res.ineqlin.marginals, dtype=float), 0.0)
    return y if farkas_holds(Lg, b, u_max, y) else None


def warm_up() -> None:
    """Import scipy's LP solver now (a first import takes ~0.3-3 s) and load `pair_farkas`'s kernel: not inside
    an allocator's first step."""
    from scipy.optimize import linprog  # noqa: F401

    infeasibility_certificate(np.ones((2, 2)), np.array([1.0, 9.0]), np.ones(2), 0, Params(1.0, 1.0, 2.0, 1.0))
