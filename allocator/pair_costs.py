"""The search's table of pair costs c_i(m), by one of two QP engines.

For every pair (robot i, top task m) the table holds the exact cost c_i(m) + switch_i(m) (once solved;
+inf when infeasible) or a lower bound on it. The engines fill it differently:

* "piqp": `bounds.pair_lower_bounds` for every pair, then one PIQP solve per pair the search asks for.
* "native": `pair_qp.solve_pairs` (compiled) on every pair up front, up to FIRST_STEPS active-set steps
  each (exact when the duality gap certifies it, else a dual lower bound); a pair still open when the
  search asks for it is solved by PIQP.

Both give the same exact costs (to the QPs' accuracy): the engine changes the search's speed, never its
answer. A pair is +inf only with a proof (`robot_qp.screen_infeasible`'s single rows, or `feasibility`'s
Farkas certificate); a PIQP infeasible without one, or a failure, leaves the pair unresolved (nan, with its
lower bound) and the search says so.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.allocator.feasibility import infeasibility_certificate
from mrta.allocator.pair_batch import PairCache
from mrta.allocator.pair_bounds import pair_lower_bounds, top_row_bounds
from mrta.allocator.pair_dual import CERT_ABS
from mrta.allocator.pair_qp import solve_pairs
from mrta.allocator.problem import Problem, switch_costs
from mrta.allocator.robot_qp import RobotQPResult, screen_infeasible, slack_caps, solve_robot_qp

ENGINES = ("native", "piqp")
DEFAULT_ENGINE = "native"
# Native active-set steps per pair (a pair stops once certified; a step costs well under a
# microsecond). A step changes one row's piece, so the steps grow with M: wide 100x10 settles 99.3% of
# its pairs within 15, wide 1000x20 only 92% within 20 but 99.98% within 40. Those left then are solved
# on the box's sides and the task rows' caps (`pair_qp`); the few still open go to PIQP.
FIRST_STEPS = 40
# A fallback solve's duality gap must close to this, relative: an interior point's multipliers are good to
# ~1e-10 of the cost on the wide family (the native engine's own points, to 1e-10).
FALLBACK_REL = 1e-9


class PairCosts:
    """exact (N, M): c_i(m) + switch, nan while unknown; bounds (N, M): lower bounds where unknown;
    unresolved (N, M): pairs no engine could solve or prove infeasible (their exact cost stays nan)."""

    def __init__(self, problem: Problem, engine: str = DEFAULT_ENGINE, cache: PairCache | None = None):
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
        self.problem, self.engine = problem, engine
        N, M = problem.n_robots, problem.n_tasks
        pr = problem.params
        self.switch = switch_costs(problem)  # a pair constant: added to exact costs and bounds alike
        self.exact = np.full((N, M), np.nan)
        screened = screen_infeasible(problem.Lg, problem.r, problem.u_max, pr)
        if problem.allowed is not None:
            screened |= ~problem.allowed  # a top task a robot may not take: as if infeasible
        self.hard = _binding_rows(problem)
        for i, row in self.hard.items():
            if np.abs(row[:2]) @ problem.u_max[i] < row[2]:  # the hard row alone is unmeetable
                screened[i] = True
        self.exact[screened] = np.inf
        self.screened = screened
        self.unresolved = np.zeros((N, M), dtype=bool)
        self.u = np.zeros((N, M, 2))
        self.delta = np.zeros((N, M, M))
        self.stats: dict[str, Any] = {
            "engine": engine,
            "qp_solves": 0,
            "qp_iterations": 0,
            "native_pairs": 0,
            "native_certified": 0,
            "native_steps": 0,
            "pairs": N * M,
            "screened_infeasible": int(screened.sum()),
            "certified_infeasible": 0,
            "clarabel_solves": 0,
            "unresolved": 0,
        }
        self.lazy = False
        if engine == "piqp":
            self.bounds = pair_lower_bounds(problem) + self.switch
            return
        self.bounds = np.full((N, M), -np.inf)
        # with the last step's multipliers (`pair_batch`): their dual bounds now, the pairs when asked for
        self.lazy = cache is not None and cache.fits(problem)
        if cache is not None and self.lazy:
            self.bounds = cache.bounds(problem) + self.switch
        else:
            self._native(np.nonzero(~screened), FIRST_STEPS)
        if np.isnan(self.exact).any():  # the cheap closed-form bound as a floor under the dual ones
            self.bounds = np.maximum(self.bounds, top_row_bounds(problem) + self.switch)

    def estimate(self) -> np.ndarray:
        """The exact cost where known, else the lower bound."""
        return np.where(np.isnan(self.exact), self.bounds, self.exact)

    def evaluate(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Make the cost of every pair (rows[k], cols[k]) exact, where an engine can (else: unresolved)."""
        unknown = np.isnan(self.exact[rows, cols]) & ~self.unresolved[rows, cols]
        if not unknown.any():
            return
        rows, cols = rows[unknown], cols[unknown]
        if self.lazy:
            self._native((rows, cols), FIRST_STEPS)
            still = np.isnan(self.exact[rows, cols])
            rows, cols = rows[still], cols[still]
        for i, m in zip(rows.tolist(), cols.tolist()):
            self._piqp(i, m)

    def remember(self, cache: PairCache) -> None:
        """Keep the multipliers of every pair solved here (finite, exact) in `cache`, for the next step."""
        rows, cols = np.nonzero(np.isfinite(self.exact) & ~self.screened)
        cache.remember(self.problem, rows, cols, self.u[rows, cols], self.delta[rows, cols])

    def _native(self, pairs: tuple[np.ndarray, ...], steps: int) -> None:
        # contiguous, as every caller's: one compiled specialisation of the kernel, loaded at warm-up
        rows, cols = np.ascontiguousarray(pairs[0]), np.ascontiguousarray(pairs[1])
        if rows.size == 0:
            return
        p = self.problem
        M = p.n_tasks
        batch = solve_pairs(p.Lg, p.r, p.s, p.u_max, cols, p.params, max_iter=steps, rows=rows)
        # flat indices: on these small arrays several times cheaper than fancy indexing
        ok = batch.certified
        self.stats["native_pairs"] += int(rows.size)
        self.stats["native_certified"] += int(ok.sum())
        self.stats["native_steps"] += batch.iterations
        flat = rows * M + cols
        f_ok, f_no = flat[ok], flat[~ok]
        self.exact.reshape(-1)[f_ok] = batch.cost[ok] + self.switch.take(f_ok)
        if flat.size == self.exact.size and np.array_equal(flat, np.arange(flat.size)):
            # every pair in the table's order (a cold solve): the batch's points are the table's, no copy
            # (u and delta are read only where the cost is exact, so the open pairs' last iterates do no harm)
            self.u, self.delta = batch.u.reshape(self.u.shape), batch.delta.reshape(self.delta.shape)
        else:
            self.u.reshape(-1, 2)[f_ok] = batch.u.compress(ok, axis=0)
            self.delta.reshape(-1, M)[f_ok] = batch.delta.compress(ok, axis=0)
        bounds = self.bounds.reshape(-1)
        bounds[f_no] = np.maximum(bounds[f_no], batch.lower[~ok] + self.switch.take(f_no))
        if batch.infeasible.any():  # proven (`pair_farkas`): without the hard row, so with it too
            self.exact.reshape(-1)[flat[batch.infeasible]] = np.inf
            self.stats["certified_infeasible"] += int(batch.infeasible.sum())
        if self.hard:
            self._demote_violating(rows[ok], cols[ok])

    def _demote_violating(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """The native engine solves without the hard rows: a pair it certified (rows[k], cols[k]) whose input
        meets its robot's hard row is optimal with it too; any other's cost is only a lower bound, for PIQP."""
        for i, m in zip(rows.tolist(), cols.tolist()):
            row = self.hard.get(i)
            if row is not None and self.u[i, m] @ row[:2] < row[2]:
                self.bounds[i, m] = max(self.bounds[i, m], self.exact[i, m])
                self.exact[i, m] = np.nan

    def _piqp(self, i: int, m: int) -> None:
        p = self.problem
        hard = self.hard.get(i)
        row: dict[str, Any] = {} if hard is None else {"hard": hard}  # the robot's hard row, where it binds
        res = solve_robot_qp(p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, p.params, screened=True, **row)
        self.stats["qp_solves"] += 1
        self.stats["qp_iterations"] += res.iterations
        if not res.feasible and infeasibility_certificate(p.Lg[i], p.r[i], p.u_max[i], m, p.params, **row) is None:
            # PIQP's word is no proof, and the pair may be feasible: a second interior-point method
            res = solve_robot_qp(
                p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, p.params, screened=True, backend="clarabel", **row
            )
            self.stats["clarabel_solves"] += 1
            if not (res.feasible and _gap_closes(p, i, m, res, hard)):
                self.unresolved[i, m] = True
                self.stats["unresolved"] += 1
                return
        elif not res.feasible:
            self.stats["certified_infeasible"] += 1
        self.exact[i, m] = res.cost + self.switch[i, m]
        self.u[i, m], self.delta[i, m] = res.u, res.delta


def _binding_rows(p: Problem) -> dict[int, np.ndarray]:
    """{robot: its hard row [Lb_x, Lb_y, rb]} for the robots whose row some input in their box violates
    (a row the box implies changes no pair QP)."""
    if p.barrier is None:
        return {}
    reach = np.abs(p.barrier[:, :2]) * p.u_max
    binding = p.barrier[:, 2] > -reach.sum(axis=1)
    return {int(i): p.barrier[i] for i in np.flatnonzero(binding)}


def dual_value(
    p: Problem, i: int, m: int, lam: np.ndarray, mu: np.ndarray, hard: np.ndarray | None = None, nu: float = 0.0
) -> float:
    """q(lambda, mu) <= c_i(m) for any lambda, mu >= 0: the Lagrangian of the pair's QP (task rows
    lambda, priority rows kappa delta_m - delta_n <= 0 mu, the robot's hard row nu) minimised over the
    boxes, the slacks' boxes those of `slack_caps` (the same QP, so the same value)."""
    g, r, w, um = p.Lg[i], p.r[i], p.params.l * p.s[i], p.u_max[i]
    v = lam @ g + (nu * hard[:2] if hard is not None else 0.0)
    x = np.clip(0.5 * v, -um, um)
    c = lam + mu
    c[m] = lam[m] - p.params.kappa * mu.sum()
    cap = slack_caps(g, r, um, m, p.params)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.clip(np.where(w > 0, c / (2.0 * w), 0.0), 0.0, cap)
    slack = np.where(w > 0, w * d * d - c * d, -np.maximum(c, 0.0) * cap)
    return float(lam @ r + x @ x - v @ x + slack.sum() + (nu * hard[2] if hard is not None else 0.0))


def _gap_closes(p: Problem, i: int, m: int, res: RobotQPResult, hard: np.ndarray | None = None) -> bool:
    """Whether the solver's multipliers prove its cost optimal: cost - q(lambda, mu) within the native
    engine's tolerance (`dual_value`)."""
    M = p.n_tasks
    rows = 2 * M - 1 + (hard is not None)
    if res.duals is None or res.duals.shape != (rows,) or not np.all(np.isfinite(res.duals)):
        return False
    lam = np.maximum(res.duals[:M], 0.0)
    mu = np.zeros(M)
    mu[np.arange(M) != m] = np.maximum(res.duals[M : 2 * M - 1], 0.0) / p.params.kappa  # d_m - d_n / kappa <= 0
    nu = max(float(res.duals[-1]), 0.0) if hard is not None else 0.0
    return bool(res.cost - dual_value(p, i, m, lam, mu, hard, nu) <= CERT_ABS + FALLBACK_REL * abs(res.cost))
