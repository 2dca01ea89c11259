"""`mrta bench solver`'s exactness checks: every answer re-evaluated exactly, our bugs collected loudly.

An allocation's exact objective comes from per-robot PIQP QPs (`ExactEvaluator`); our objective must equal
it (and, N <= TEAM_QP_MAX_N, the whole-team QP of our allocation), both engines must agree, and an anchor's
rounded allocation better than ours is our bug (`Ledger`). Definitions: docs/performance.md sec. 8.
"""

from __future__ import annotations

import time

import numpy as np

from mrta.allocator import miqp
from mrta.allocator.enumerate import fixed_alpha_qp
from mrta.allocator.problem import Problem, distribution_cost, eligible_counts, switch_cost_of
from mrta.allocator.robot_qp import solve_robot_qp
from mrta.bench import anchors

REL_TOL = 1e-6  # "exact": within 1e-6 relative of our optimum...
# ...but never finer than what the QPs themselves resolve: PIQP runs at eps_abs 1e-9,
# which on objectives of ~1e-3 (a distribution met exactly) leaves ~1e-9 of noise.
ABS_FLOOR = 1e-8
TEAM_QP_MAX_N = 20  # independent whole-team QP check of our allocation up to this N
ENGINE_TOL = 1e-8  # the two QP engines agree to this, relative to max(1, |objective|)


def _worse(a: float, b: float) -> bool:
    """a exceeds b by more than REL_TOL relative (inf counts as worse)."""
    if not np.isfinite(a):
        return np.isfinite(b)
    return a > b + max(REL_TOL * abs(b), ABS_FLOOR)


class ExactEvaluator:
    """Exact objective of a rounded allocation via per-robot QPs, cached per (robot, task)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.cost: dict[tuple[int, int], float] = {}

    def __call__(self, top) -> float:
        pr = self.problem
        if top is None or len(top) != pr.n_robots or np.any(np.asarray(top) < 0):
            return float("inf")
        total = 0.0
        for i, m in enumerate(top):
            key = (i, int(m))
            if key not in self.cost:
                hard = pr.barrier[i] if pr.barrier is not None and np.isfinite(pr.barrier[i, 2]) else None
                res = solve_robot_qp(pr.Lg[i], pr.r[i], pr.s[i], pr.u_max[i], int(m), pr.params, hard=hard)
                self.cost[key] = res.cost if pr.allowed is None or pr.allowed[i, int(m)] else np.inf
            total += self.cost[key]
        if not np.isfinite(total):
            return float("inf")
        top = np.asarray(top)
        return total + distribution_cost(eligible_counts(top, pr), pr) + switch_cost_of(top, pr)


class Ledger:
    """Our-bug reports, collected across the whole run."""

    def __init__(self, log):
        self.log = log
        self.bugs = []

    def bug(self, where: str, msg: str):
        self.bugs.append({"where": where, "message": msg})
        self.log(f"!!! OUR BUG [{where}]: {msg}")


# ---------------------------------------------------------------- one instance


def _run_ours(problem, seed_top=None, engine=None):
    c0, t0 = time.process_time(), time.perf_counter()
    sol = (
        miqp.solve(problem, seed_top=seed_top)
        if engine is None
        else miqp.solve(problem, seed_top=seed_top, engine=engine)
    )
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sol, {
        "time_s": dt,
        "cpu_s": cpu,
        "status": sol.status,
        "objective": float(sol.objective),
        "top": [int(m) for m in sol.top],
        "qp_solves": int(sol.stats.get("qp_solves", 0)),
        "rounds": int(sol.stats.get("rounds", 0)),
    }


def _check_ours(problem, sol, ev: ExactEvaluator, ledger: Ledger, where: str, team_check: bool = True) -> float:
    """Our objective, cross-checked against the per-robot re-evaluation and (small N) the whole-team QP."""
    if sol.status != "optimal":
        return float("inf")
    mine = ev(sol.top)
    if abs(mine - sol.objective) > max(REL_TOL * abs(mine), ABS_FLOOR):
        ledger.bug(where, f"our objective {sol.objective!r} != per-robot re-evaluation {mine!r}")
    if team_check and problem.n_robots <= TEAM_QP_MAX_N:
        res = fixed_alpha_qp(problem, tuple(int(m) for m in sol.top))
        team = float("inf") if res is None else res[0]
        if abs(team - sol.objective) > max(REL_TOL * abs(team), ABS_FLOOR):
            ledger.bug(where, f"our objective {sol.objective!r} != whole-team QP of our allocation {team!r}")
    return float(sol.objective)


def _check_engines(sol, alt, ledger: Ledger, where: str) -> None:
    """The native and the PIQP engine must give the same status and objective (ENGINE_TOL)."""
    if sol.status != alt.status:
        ledger.bug(where, f"engines disagree: native {sol.status}, piqp {alt.status}")
    elif sol.status == "optimal" and abs(sol.objective - alt.objective) > ENGINE_TOL * max(1.0, abs(alt.objective)):
        ledger.bug(where, f"engines disagree: native {sol.objective!r}, piqp {alt.objective!r}")


def _judge_anchor(res: anchors.AnchorResult, ours_obj: float, ev: ExactEvaluator, ledger: Ledger, where: str) -> dict:
    rec = {
        "status": res.status,
        "time_s": res.solve_time_s,
        "build_s": res.build_time_s,
        "objective_reported": res.objective,
        "alpha_frac": res.alpha_frac,
        "top": None if res.top is None else [int(m) for m in res.top],
        "info": {k: v for k, v in res.info.items() if k != "message"},
    }
    if "message" in res.info:
        rec["message"] = res.info["message"]
    exact = ev(res.top) if res.has_solution else float("inf")
    rec["objective_exact"] = exact
    rec["error"] = False
    rec["claims_optimal"] = res.status in ("optimal", "infeasible")
    if res.status == "optimal":
        rec["error"] = _worse(exact, ours_obj)
        rec["reported_below_optimum"] = bool(np.isfinite(ours_obj) and _worse(ours_obj, res.objective))
        rec["underreport_rel"] = (
            float((ours_obj - res.objective) / max(abs(ours_obj), 1e-12)) if np.isfinite(ours_obj) else None
        )
    elif res.status == "infeasible":
        rec["error"] = bool(np.isfinite(ours_obj))
    elif res.status == "time_limit":
        rec["incumbent_worse"] = _worse(exact, ours_obj)
    if res.has_solution and _worse(ours_obj, exact):
        ledger.bug(where, f"{res.solver} allocation {rec['top']} has exact objective {exact!r} < ours {ours_obj!r}")
    return rec
