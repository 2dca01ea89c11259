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
CLARABEL_TOL = 1e-10  # Clarabel's gap and feasibility tolerances (its defaults are 1e-8)


@dataclass
class RobotQPResult:
    feasible: bool
    cost: float  # +inf when infeasible
    u: np.ndarray
    delta: np.ndarray
    iterations: int = 0
    duals: np.ndarray | None = None  # multipliers of the task rows (M) then the priority rows (M - 1), if known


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
    out: np.ndarray = top_bad | any_bad
    return out


def slack_caps(Lg: np.ndarray, r: np.ndarray, u_max: np.ndarray, top: int, params: Params) -> np.ndarray:
    """Upper bounds on the slacks (M,) that change neither the QP's value nor its feasibility.

    At the optimum every weighted slack is its least value for u (`_least_slacks`), and an unweighted one
    may take it: t = (a_m(u))_+ <= min(tau, R_m^+) and delta_n = max(a_n(u), kappa t, 0) <= max(R_n,
    kappa t, 0), with R_n = r_n + |Lg_n| . u_max the most a row can ask within the box. Capping at these
    instead of delta_max (up to ~1e6 where the rows ask ~1) keeps the interior-point solve scaled: with
    the loose cap PIQP called feasible pairs infeasible (issue 21).
    """
    reach = r + np.abs(Lg) @ u_max
    t_cap = min(top_slack_cap(params, r.shape[0]), max(float(reach[top]), 0.0))
    caps: np.ndarray = np.minimum(params.delta_max, np.maximum(np.maximum(reach, params.kappa * t_cap), 0.0))
    caps[top] = t_cap
    return caps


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
    Lg: np.ndarray,
    r: np.ndarray,
    s: np.ndarray,
    u_max: np.ndarray,
    top: int,
    params: Params,
    screened: bool = False,
    backend: str = "piqp",
    hard: np.ndarray | None = None,
) -> RobotQPResult:
    """c_i(top) and its minimiser. Shapes are checked here because PIQP crashes on bad ones.

    screened=True: the caller already ran screen_infeasible on this pair. backend "piqp" (the
    reference engine) or "clarabel" (a second interior-point method, for the pairs PIQP fails on).
    A result with feasible False is that solver's word only, not a proof (`mrta.allocator.feasibility`).
    hard: [Lb_x, Lb_y, rb], one more row Lb . u >= rb without a slack (Problem.barrier); its multiplier
    is the last of `duals`.
    """
    M = r.shape[0]
    if Lg.shape != (M, 2) or s.shape != (M,) or u_max.shape != (2,) or not 0 <= top < M:
        raise ValueError(f"robot QP shapes: Lg {Lg.shape}, r {r.shape}, s {s.shape}, u_max {u_max.shape}, top {top}")
    if not screened and screen_infeasible(Lg, r, u_max, params)[top]:
        return _infeasible(M)

    P = np.diag(np.concatenate(([2.0, 2.0], 2.0 * params.l * s))).T  # symmetric: .T is Fortran-ordered
    G = _constraint_template(M, top, params.kappa).copy(order="F")
    G[:M, :2] = -Lg
    h = np.concatenate((-r, np.zeros(M - 1)))
    if hard is not None:
        G = np.vstack((G, np.concatenate((-hard[:2], np.zeros(M))))).copy(order="F")
        h = np.append(h, -hard[2])
    x_l = np.concatenate((-u_max, np.zeros(M)))
    x_u = np.concatenate((u_max, slack_caps(Lg, r, u_max, top, params)))
    z, iters, duals = (_piqp if backend == "piqp" else _clarabel)(P, G, h, x_l, x_u)
    if z is None:
        return RobotQPResult(False, float("inf"), np.zeros(2), np.zeros(M), iters)

    np.clip(z, x_l, x_u, out=z)
    # the least slacks at the solver's u meet every row exactly: within the caps they are a feasible point
    u, delta = z[:2], _least_slacks(Lg, r, z[:2], top, params.kappa)
    if delta[top] > top_slack_cap(params, M) or np.any(delta > params.delta_max):
        if np.max(G @ z - h) > FEAS_TOL * (1.0 + np.max(np.abs(h))):
            return RobotQPResult(False, float("inf"), np.zeros(2), np.zeros(M), iters)
        delta = z[2:]  # within FEAS_TOL of the caps: keep the solver's own slacks
    cost = float(u @ u + params.l * (s @ (delta * delta)))
    return RobotQPResult(True, cost, u, delta, iters, duals)


Solved = tuple[np.ndarray | None, int, np.ndarray]  # (z or None, iterations, row multipliers)


def _piqp(P: np.ndarray, G: np.ndarray, h: np.ndarray, x_l: np.ndarray, x_u: np.ndarray) -> Solved:
    """(z, iterations, row multipliers) from PIQP, z None unless solved."""
    solver = piqp.DenseSolver()
    settings = solver.settings
    settings.verbose = False
    settings.eps_abs = PIQP_EPS_ABS
    settings.eps_rel = PIQP_EPS_REL
    settings.eps_duality_gap_abs = PIQP_EPS_ABS
    settings.eps_duality_gap_rel = PIQP_EPS_REL
    solver.setup(P=P, c=np.zeros(P.shape[0]), G=G, h_u=h, x_l=x_l, x_u=x_u)
    status = solver.solve()
    z = np.array(solver.result.x, copy=True)  # PIQP reuses result.x on the next solve
    iters = int(solver.result.info.iter)
    y = np.array(solver.result.z_u, copy=True)  # the multipliers of G z <= h_u
    return (z if status == piqp.PIQP_SOLVED and np.all(np.isfinite(z)) else None), iters, y


def _clarabel(P: np.ndarray, G: np.ndarray, h: np.ndarray, x_l: np.ndarray, x_u: np.ndarray) -> Solved:
    """(z, iterations, row multipliers) from Clarabel on the same model (the box as rows), z None unless solved."""
    import clarabel
    import scipy.sparse as sp

    n = P.shape[0]
    eye = np.eye(n)
    A = sp.csc_matrix(np.vstack([G, eye, -eye]))
    b = np.concatenate([h, x_u, -x_l])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = CLARABEL_TOL
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(P), np.zeros(n), A, b, [clarabel.NonnegativeConeT(b.size)], settings
    ).solve()
    z = np.array(sol.x, dtype=float)
    ok = str(sol.status) == "Solved" and z.shape == (n,) and np.all(np.isfinite(z))
    return (z if ok else None), int(sol.iterations), np.array(sol.z, dtype=float)[: G.shape[0]]


def _least_slacks(Lg: np.ndarray, r: np.ndarray, u: np.ndarray, top: int, kappa: float) -> np.ndarray:
    """The smallest slacks that meet every row at u: t = (r_m - Lg_m.u)_+, delta_n = max(r_n - Lg_n.u, kappa t, 0).

    Polishing PIQP's answer this way removes its interior-point slack error (the
    rows then hold exactly, and the cost drops to that of the best slacks for its u),
    which otherwise adds up to ~1e-9 per pair.
    """
    a = r - Lg @ u
    t = max(float(a[top]), 0.0)
    delta: np.ndarray = np.maximum(np.maximum(a, kappa * t), 0.0)
    delta[top] = t
    return delta
