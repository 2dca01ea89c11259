"""The search's table of pair costs c_i(m), by one of two QP engines.

For every pair (robot i, top task m) the table holds either the exact cost
c_i(m) + switch_i(m) (once solved; +inf when infeasible) or a lower bound on it.
The engines differ in how they fill it:

* "piqp": the bounds of `bounds.pair_lower_bounds` for every pair, then one PIQP
  solve per pair the search asks for (the design's branch-and-bound with PIQP).
* "native": `pair_qp.solve_pairs` (compiled) on every pair up front, up to
  FIRST_STEPS active-set steps each: nearly all pairs come out exact (certified
  by their duality gap), the rest with a dual lower bound. A pair the search
  asks for that is still open is solved by PIQP.

Both give the same exact costs (to the QPs' accuracy); which one the search
uses changes its speed, never its answer.
"""

from __future__ import annotations

import numpy as np

from mrta.allocator.pair_bounds import pair_lower_bounds, top_row_bounds
from mrta.allocator.pair_qp import solve_pairs
from mrta.allocator.problem import Problem, switch_costs
from mrta.allocator.robot_qp import screen_infeasible, solve_robot_qp

ENGINES = ("native", "piqp")
DEFAULT_ENGINE = "native"
# Native active-set steps per pair (a pair stops once certified; a step costs well under a
# microsecond). Paper-like 10x5: 90% certified after 2 steps, all but ~0.2% after 10; 100x10: 96%
# after 3, all but ~0.1% after 10. The few left after 20 are stuck (active input bounds or
# slack caps, degenerate kinks): more steps do not certify them, PIQP does.
FIRST_STEPS = 20


class PairCosts:
    """exact (N, M): c_i(m) + switch, nan while unknown; bounds (N, M): lower bounds where unknown."""

    def __init__(self, problem: Problem, engine: str = DEFAULT_ENGINE):
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, not {engine!r}")
        self.problem, self.engine = problem, engine
        N, M = problem.n_robots, problem.n_tasks
        pr = problem.params
        self.switch = switch_costs(problem)  # a pair constant: added to exact costs and bounds alike
        self.exact = np.full((N, M), np.nan)
        screened = screen_infeasible(problem.Lg, problem.r, problem.u_max, pr)
        self.exact[screened] = np.inf
        self.u = np.zeros((N, M, 2))
        self.delta = np.zeros((N, M, M))
        self.stats = {
            "engine": engine,
            "qp_solves": 0,
            "qp_iterations": 0,
            "native_pairs": 0,
            "native_certified": 0,
            "native_steps": 0,
            "pairs": N * M,
            "screened_infeasible": int(screened.sum()),
        }
        if engine == "piqp":
            self.bounds = pair_lower_bounds(problem) + self.switch
            return
        self.bounds = np.full((N, M), -np.inf)
        self._native(np.nonzero(~screened), FIRST_STEPS)
        if np.isnan(self.exact).any():  # the cheap closed-form bound as a floor under the dual ones
            self.bounds = np.maximum(self.bounds, top_row_bounds(problem) + self.switch)

    def estimate(self) -> np.ndarray:
        """The exact cost where known, else the lower bound."""
        return np.where(np.isnan(self.exact), self.bounds, self.exact)

    def evaluate(self, rows: np.ndarray, cols: np.ndarray) -> None:
        """Make the cost of every pair (rows[k], cols[k]) exact."""
        unknown = np.isnan(self.exact[rows, cols])
        if not unknown.any():
            return
        rows, cols = rows[unknown], cols[unknown]
        for i, m in zip(rows.tolist(), cols.tolist()):
            self._piqp(i, m)

    def _native(self, pairs, steps: int) -> None:
        rows, cols = pairs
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
        self.u.reshape(-1, 2)[f_ok] = batch.u.compress(ok, axis=0)
        self.delta.reshape(-1, M)[f_ok] = batch.delta.compress(ok, axis=0)
        bounds = self.bounds.reshape(-1)
        bounds[f_no] = np.maximum(bounds[f_no], batch.lower[~ok] + self.switch.take(f_no))

    def _piqp(self, i: int, m: int) -> None:
        p = self.problem
        res = solve_robot_qp(p.Lg[i], p.r[i], p.s[i], p.u_max[i], m, p.params, screened=True)
        self.stats["qp_solves"] += 1
        self.stats["qp_iterations"] += res.iterations
        self.exact[i, m] = res.cost + self.switch[i, m]
        self.u[i, m], self.delta[i, m] = res.u, res.delta
