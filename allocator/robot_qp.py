"""One robot's QP for a fixed top-priority task, solved by PIQP.

For a fixed alpha the MIQP separates per robot (docs/method.md sec. 4). With robot
i's top task m, its QP in z = [u (2), delta (M)] is

    minimise   ||u||^2 + l * sum_n s_n delta_n^2
    subject to Lg_n . u + delta_n >= r_n               for all n
               delta_m - delta_n / kappa <= 0          for n != m
               -u_max <= u <= u_max,  0 <= delta <= delta_max

(the big-M rows of the other tasks, delta_n - delta_k/kappa <= delta_max, are
implied by the bounds and left out). Its optimal value is the robot's cost
c_i(m); the allocation search combines these costs exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import piqp

from mrta.allocator.problem import Params

# Feasibility and residual tolerance for accepting PIQP's answer; the solver
# itself runs at PIQP_EPS_ABS so the objective is accurate far below 1e-6.
FEAS_TOL = 1e-6
# PIQP's own tolerances, residuals and duality gap alike. With eps 1e-9 and its
# default duality-gap tolerance its costs were up to ~5e-9 above the certified
# native optimum per pair (a few robots add up past 1e-8).
PIQP_EPS_ABS = 1e-11
PIQP_EPS_REL = 1e-12


@dataclass
class RobotQPResult:
    feasible: bool
    cost: float  # +inf when infeasible
    u: np.ndarray
    delta: np.ndarray
    iterations: int = 0


def _infeasible(n_tasks: int) -> RobotQPResult:
    return RobotQPResult(False, float("inf"), np.zeros(2), np.zeros(n_tasks))


def top_slack_cap(params: Params, n_tasks: int) -> float:
    """Largest slack the top task may take: delta_max/kappa, or delta_max when it is the only task."""
    return params.delta_max / params.kappa if n_tasks > 1 else params.delta_max


def screen_infeasible(Lg: np.ndarray, r: np.ndarray, u_max: np.ndarray, params: Params) -> np.ndarray:
    """Top tasks that are certainly infeasible, from single rows (exact necessary conditions).

    Lg (..., M, 2), r (..., M), u_max (..., 2) -> bool (..., M). As the top task,
    row m needs Lg_m . u >= r_m - delta_max/kappa; every row n needs
    Lg_n . u >= r_n - delta_max. The best a box-bounded u can do on a row is
    |Lg_n| . u_max. The joint condition (all rows at once) is left to PIQP.
    """
    reach = np.abs(Lg) @ u_max[..., :, None] if u_max.ndim > 1 else np.abs(Lg) @ u_max
    reach = reach.reshape(r.shape)
    slack = FEAS_TOL * (1.0 + np.abs(r))
    top_bad = reach < r - top_slack_cap(params, r.shape[-1]) - slack
    any_bad = np.any(reach < r - params.delta_max - slack, axis=-1, keepdims=True)
    return top_bad | any_bad


@lru_cache(maxsize=256)
def _constraint_template(M: int, top: int, kappa: float) -> np.ndarray:
    """G without the Lg block: -I on the slacks of the task rows, then the priority rows
    delta_top - delta_n / kappa <= 0 for n != top. Read-only; callers copy it."""
    G = np.zeros((2 * M - 1, 2 + M), order="F")
    G[:M, 2:] = -np.eye(M)
    for row, k in enumerate((k for k in range(M) if k != top), start=M):
        G[row, 2 + top] = 1.0
        G[row, 2 + k] = -1.0 / kappa
    G.flags.writeable = False
    return G


def solve_robot_qp(
    Lg: np.ndarray, r: np.ndarray, s: np.ndarray, u_max: np.ndarray, top: int, params: Params, screened: bool = False
) -> RobotQPResult:
    """c_i(top) and its minimiser. Shapes are checked here because PIQP crashes on bad ones.

    screened=True: the caller already ran screen_infeasible on this pair.
    """
    M = r.shape[0]
    if Lg.shape != (M, 2) or s.shape != (M,) or u_max.shape != (2,) or not 0 <= top < M:
        raise ValueError(f"robot QP shapes: Lg {Lg.shape}, r {r.shape}, s {s.shape}, u_max {u_max.shape}, top {top}")
    if not screened and screen_infeasible(Lg, r, u_max, params)[top]:
        return _infeasible(M)

    n = 2 + M
    P = np.diag(np.concatenate(([2.0, 2.0], 2.0 * params.l * s))).T  # symmetric: .T is Fortran-ordered
    G = _constraint_template(M, top, params.kappa).copy(order="F")
    G[:M, :2] = -Lg
    h = np.concatenate((-r, np.zeros(M - 1)))
    x_l = np.concatenate((-u_max, np.zeros(M)))
    x_u = np.concatenate((u_max, np.full(M, params.delta_max)))

    solver = piqp.DenseSolver()
    settings = solver.settings
    settings.verbose = False
    settings.eps_abs = PIQP_EPS_ABS
    settings.eps_rel = PIQP_EPS_REL
    settings.eps_duality_gap_abs = PIQP_EPS_ABS
    settings.eps_duality_gap_rel = PIQP_EPS_REL
    solver.setup(P=P, c=np.zeros(n), G=G, h_u=h, x_l=x_l, x_u=x_u)
    status = solver.solve()
    z = np.array(solver.result.x, copy=True)  # PIQP reuses result.x on the next solve
    iters = int(solver.result.info.iter)
    if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(z)):
        # PIQP_PRIMAL_INFEASIBLE, or a numerical failure that we also treat as
        # "no certified solution for this top task".
        return RobotQPResult(False, float("inf"), np.zeros(2), np.zeros(M), iters)

    np.clip(z, x_l, x_u, out=z)
    if np.max(G @ z - h) > FEAS_TOL * (1.0 + np.max(np.abs(h))):
        return RobotQPResult(False, float("inf"), np.zeros(2), np.zeros(M), iters)
    u, delta = z[:2], _least_slacks(Lg, r, z[:2], top, params.kappa)
    if delta[top] > top_slack_cap(params, M) or np.any(delta > params.delta_max):
        delta = z[2:]  # within FEAS_TOL of the caps: keep PIQP's own slacks
    cost = float(u @ u + params.l * (s @ (delta * delta)))
    return RobotQPResult(True, cost, u, delta, iters)


def _least_slacks(Lg: np.ndarray, r: np.ndarray, u: np.ndarray, top: int, kappa: float) -> np.ndarray:
    """The smallest slacks that meet every row at u: t = (r_m - Lg_m.u)_+, delta_n = max(r_n - Lg_n.u, kappa t, 0).

    Polishing PIQP's answer this way removes its interior-point slack error (the
    rows then hold exactly, and the cost drops to that of the best slacks for its u),
    which otherwise adds up to ~1e-9 per pair.
    """
    a = r - Lg @ u
    t = max(float(a[top]), 0.0)
    delta = np.maximum(np.maximum(a, kappa * t), 0.0)
    delta[top] = t
    return delta
