"""Commercial / academic MIQP solvers on the same model, for the solver benchmark.

Each anchor builds the MIQP of docs/method.md sec. 4 literally (no decomposition, nothing eliminated;
the switch cost as sum_{i: prev_i >= 0} (1 - alpha_i,prev_i); the needs of docs/method.md sec. 12 as its
rows: head counts, requirements, sum_m alpha_im <= 1 with |w_i| <= u_max sum_m alpha_im for idling; the batteries'
terms of sec. 13 as rows too: Lb_i . w_i >= rb_i, and alpha_im = 0 for a top task robot i may not take). Gurobi (gurobipy) takes the quadratic
objective as it is; SCIP (pyscipopt) only a linear one, so each robot's and each task's term is an
epigraph variable (convex quadratic rows, outer-approximated; one per term keeps the cuts tight).
Fair comparison: output silenced, one thread, the solvers' default tolerances; solve_time_s is the wall
time around optimize() only, build_time_s the model's building.

The anchors are not ground truth: with a large delta_max the big-M rows are badly scaled, and an alpha
within the integrality tolerance of 1 buys slack the exact problem does not have (SCIP's epigraph rows
are also met only to its feastol). Callers round alpha (`top`) and re-evaluate it exactly.
gurobipy and pyscipopt are imported lazily (`gurobi_available()`, `scip_available()`); the size-limited
pip licence's refusal is reported as status "size_limit", never raised.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mrta.allocator.problem import Problem


@dataclass
class AnchorResult:
    solver: str  # "gurobi" | "scip"
    status: str  # "optimal" | "time_limit" | "size_limit" | "infeasible" | "error: ..."
    objective: float = float("nan")  # the solver's own objective value (nan without a solution)
    top: np.ndarray | None = None  # (N,) each robot's rounded top task (argmax of alpha_i)
    solve_time_s: float = float("nan")  # wall time around optimize() only
    build_time_s: float = float("nan")  # wall time to build the model
    alpha_frac: float = float("nan")  # max |alpha - round(alpha)|: how far from integral
    info: dict = field(default_factory=dict)

    @property
    def has_solution(self) -> bool:
        return self.top is not None


# ---------------------------------------------------------------- availability

_GUROBI_ENV = None


def gurobi_available() -> bool:
    try:
        _gurobi_env()
    except Exception:
        return False
    return True


def scip_available() -> bool:
    try:
        import pyscipopt  # noqa: F401 (probing for the optional SCIP)
    except Exception:
        return False
    return True


def available() -> dict:
    """{"gurobi": bool, "scip": bool}."""
    return {"gurobi": gurobi_available(), "scip": scip_available()}


def _gurobi_env():
    """One silenced environment, reused (starting one reads the licence: not part of a solve)."""
    global _GUROBI_ENV
    if _GUROBI_ENV is None:
        import gurobipy as gp

        env = gp.Env(empty=True)
        env.setParam("OutputFlag", 0)
        env.setParam("LogToConsole", 0)
        env.start()
        _GUROBI_ENV = env
    return _GUROBI_ENV


def _round_top(alpha: np.ndarray) -> tuple[np.ndarray, float]:
    top = np.where(alpha.max(axis=1) > 0.5, np.argmax(alpha, axis=1), -1).astype(int)  # -1: idle
    frac = float(np.max(np.abs(alpha - np.round(alpha)))) if alpha.size else 0.0
    return top, frac


def _need_rows(problem: Problem, alpha: list, u: list) -> list:
    """The needs' rows as (lhs, sense, rhs) over a solver's expressions: alpha (N lists of M), u (N lists of 2)."""
    needs = problem.needs
    N, M = problem.n_robots, problem.n_tasks
    rows = _charge_rows(problem, alpha, u)
    if needs is None:
        return rows + [(sum(alpha[i]), "==", 1.0) for i in range(N)]
    rows += [(sum(alpha[i]), "<=" if needs.allow_idle else "==", 1.0) for i in range(N)]
    for m in range(M):
        heads = sum(alpha[i][m] for i in range(N))
        rows += [(heads, ">=", float(needs.n_min[m])), (heads, "<=", float(needs.n_max[m]))]
        for k in np.flatnonzero(needs.requires[m] > 0):
            have = sum(float(needs.capability[i, k]) * alpha[i][m] for i in range(N))
            rows.append((have, ">=", float(needs.requires[m, k])))
    if needs.allow_idle:  # an idle robot stops, or drives to its park at the given idle_w
        parked = np.zeros((N, 2)) if problem.idle_w is None else problem.idle_w
        for i in range(N):
            for k in range(2):
                reach, held = float(problem.u_max[i, k]) * sum(alpha[i]), sum(alpha[i])
                w = u[i][k] - float(parked[i, k]) * (1 - held)
                rows += [(w - reach, "<=", 0.0), (w + reach, ">=", 0.0)]
    return rows


def _charge_rows(problem: Problem, alpha: list, u: list) -> list:
    """The batteries' rows (docs/method.md sec. 13): each robot's hard row, and its disallowed top tasks at 0."""
    rows = []
    if problem.barrier is not None:
        for i, (bx, by, rb) in enumerate(problem.barrier.tolist()):
            if np.isfinite(rb):
                rows.append((bx * u[i][0] + by * u[i][1], ">=", rb))
    if problem.allowed is not None:
        rows += [(alpha[i][m], "<=", 0.0) for i, m in zip(*np.nonzero(~problem.allowed))]
    return rows


def _add_rows(add, rows: list) -> None:
    for lhs, sense, rhs in rows:
        add(lhs <= rhs if sense == "<=" else (lhs >= rhs if sense == ">=" else lhs == rhs))


def _switching(problem: Problem) -> list[tuple[int, int]]:
    """(robot, previous task) pairs that pay params.switch_cost unless they keep that task."""
    if problem.params.switch_cost == 0.0 or problem.prev_top is None:
        return []
    return [(i, int(j)) for i, j in enumerate(problem.prev_top) if j >= 0]


# ---------------------------------------------------------------- Gurobi


def _gurobi_objective(gp, problem: Problem, u: list, delta: list, alpha: list):
    """The MIQP's objective over Gurobi's variables: distribution error, input effort, slack cost, switching."""
    N, M = problem.n_robots, problem.n_tasks
    p = problem.params
    elig = (problem.s > 0).astype(float)
    obj = gp.QuadExpr()
    for m in range(M):
        pi_m = gp.LinExpr()
        pi_m.addTerms((elig[:, m] / N).tolist(), [alpha[i][m] for i in range(N)])
        dev = problem.pi_star[m] - pi_m
        obj += p.C * problem.T[m] * dev * dev
    for i in range(N):
        obj += u[i][0] * u[i][0] + u[i][1] * u[i][1]
        for m in range(M):
            if problem.s[i, m] > 0:
                obj += p.l * problem.s[i, m] * delta[i][m] * delta[i][m]
    for i, j in _switching(problem):  # switch term: switch_cost * (1 - alpha_i,prev_i)
        obj += p.switch_cost * (1.0 - alpha[i][j])
    return obj


def solve_gurobi(problem: Problem, time_limit: float = 60.0) -> AnchorResult:
    """The MIQP by Gurobi, one thread, default tolerances."""
    try:
        import gurobipy as gp
        from gurobipy import GRB
    except Exception as exc:
        return AnchorResult("gurobi", f"error: gurobipy not importable ({exc})")
    try:
        env = _gurobi_env()
    except Exception as exc:
        return AnchorResult("gurobi", f"error: no Gurobi environment ({exc})")

    N, M = problem.n_robots, problem.n_tasks
    p = problem.params
    t0 = time.perf_counter()
    model = gp.Model("mrta_miqp", env=env)
    try:
        model.Params.Threads = 1
        model.Params.TimeLimit = float(time_limit)
        lb_u = -problem.u_max
        u = model.addMVar((N, 2), lb=lb_u, ub=problem.u_max, name="u").tolist()
        delta = model.addMVar((N, M), lb=0.0, ub=p.delta_max, name="delta").tolist()
        alpha_mv = model.addMVar((N, M), vtype=GRB.BINARY, name="alpha")
        alpha = alpha_mv.tolist()
        for i in range(N):
            for m in range(M):
                Lg = problem.Lg[i, m]
                model.addConstr(Lg[0] * u[i][0] + Lg[1] * u[i][1] + delta[i][m] >= problem.r[i, m])
            for m in range(M):
                for n in range(M):
                    if n != m:
                        model.addConstr(delta[i][m] - delta[i][n] / p.kappa <= p.delta_max - p.delta_max * alpha[i][m])
        _add_rows(model.addConstr, _need_rows(problem, alpha, u))
        obj = _gurobi_objective(gp, problem, u, delta, alpha)
        model.setObjective(obj, GRB.MINIMIZE)
        model.update()
        build = time.perf_counter() - t0

        t1 = time.perf_counter()
        try:
            model.optimize()
        except gp.GurobiError as exc:
            elapsed = time.perf_counter() - t1
            if exc.errno == GRB.Error.SIZE_LIMIT_EXCEEDED or "size-limited" in str(exc):
                return AnchorResult(
                    "gurobi",
                    "size_limit",
                    solve_time_s=elapsed,
                    build_time_s=build,
                    info={"message": str(exc), "vars": model.NumVars, "constrs": model.NumConstrs},
                )
            return AnchorResult("gurobi", f"error: {exc}", solve_time_s=elapsed, build_time_s=build)
        elapsed = time.perf_counter() - t1

        st = model.Status
        status = {
            GRB.OPTIMAL: "optimal",
            GRB.TIME_LIMIT: "time_limit",
            GRB.INFEASIBLE: "infeasible",
            GRB.INF_OR_UNBD: "infeasible",
        }.get(st, f"error: status {st}")
        info = {
            "vars": model.NumVars,
            "constrs": model.NumConstrs,
            "nodes": float(model.NodeCount),
            "runtime_s": float(model.Runtime),  # Gurobi's own solve time (the model already built)
        }
        if model.SolCount == 0:
            return AnchorResult("gurobi", status, solve_time_s=elapsed, build_time_s=build, info=info)
        top, frac = _round_top(np.asarray(alpha_mv.X))
        info["mip_gap"] = float(model.MIPGap)
        return AnchorResult("gurobi", status, float(model.ObjVal), top, elapsed, build, frac, info)
    except gp.GurobiError as exc:
        return AnchorResult("gurobi", f"error: {exc}", build_time_s=time.perf_counter() - t0)
    finally:
        model.dispose()


# ---------------------------------------------------------------- SCIP


def solve_scip(problem: Problem, time_limit: float = 60.0) -> AnchorResult:
    """The MIQP by SCIP, in a forked child process.

    pyscipopt 6.3 corrupted the heap and aborted the whole benchmark on a
    50x5 instance ("malloc assertion failure" inside optimize); isolated, such
    a crash becomes this instance's status, "error: crashed (signal N)".
    The timings are measured inside the child, around optimize() only.
    """
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_scip_child, args=(send, problem, time_limit), daemon=True)
    child.start()
    send.close()
    result = None
    if recv.poll(time_limit + 120.0):
        try:
            result = recv.recv()
        except EOFError:
            result = None
    child.join(5.0)
    if child.is_alive():
        child.kill()
        child.join()
        return result or AnchorResult("scip", "error: hung past its time limit")
    if result is None:
        return AnchorResult(
            "scip",
            f"error: crashed (signal {-child.exitcode})"
            if child.exitcode and child.exitcode < 0
            else f"error: exited with status {child.exitcode}",
        )
    return result


def _scip_child(conn, problem: Problem, time_limit: float) -> None:
    try:
        conn.send(_solve_scip_here(problem, time_limit))
    finally:
        conn.close()


def _solve_scip_here(problem: Problem, time_limit: float = 60.0) -> AnchorResult:
    """The MIQP by SCIP (epigraph objective), sequential, default tolerances."""
    try:
        from pyscipopt import Model, quicksum
    except Exception as exc:
        return AnchorResult("scip", f"error: pyscipopt not importable ({exc})")

    N, M = problem.n_robots, problem.n_tasks
    p = problem.params
    t0 = time.perf_counter()
    try:
        model = Model("mrta_miqp")
        model.hideOutput()
        model.setParam("timing/clocktype", 1)  # the limit on SCIP's own CPU time: a loaded host cannot eat it
        model.setParam("limits/time", float(time_limit))
        model.setParam("parallel/maxnthreads", 1)
        model.setParam("lp/threads", 1)
        u = [
            [model.addVar(lb=-problem.u_max[i, k], ub=problem.u_max[i, k], name=f"u_{i}_{k}") for k in range(2)]
            for i in range(N)
        ]
        delta = [[model.addVar(lb=0.0, ub=p.delta_max, name=f"d_{i}_{m}") for m in range(M)] for i in range(N)]
        alpha = [[model.addVar(vtype="B", name=f"a_{i}_{m}") for m in range(M)] for i in range(N)]
        z = [model.addVar(lb=0.0, ub=None, name=f"z_{i}") for i in range(N)]
        w = [model.addVar(lb=0.0, ub=None, name=f"w_{m}") for m in range(M)]
        for i in range(N):
            for m in range(M):
                Lg = problem.Lg[i, m]
                model.addCons(float(Lg[0]) * u[i][0] + float(Lg[1]) * u[i][1] + delta[i][m] >= float(problem.r[i, m]))
            for m in range(M):
                for n in range(M):
                    if n != m:
                        model.addCons(delta[i][m] - delta[i][n] / p.kappa <= p.delta_max - p.delta_max * alpha[i][m])
            model.addCons(
                z[i]
                >= u[i][0] * u[i][0]
                + u[i][1] * u[i][1]
                + quicksum(
                    float(p.l * problem.s[i, m]) * delta[i][m] * delta[i][m] for m in range(M) if problem.s[i, m] > 0
                )
            )
        _add_rows(model.addCons, _need_rows(problem, alpha, u))
        for m in range(M):
            pi_m = quicksum((1.0 / N) * alpha[i][m] for i in range(N) if problem.s[i, m] > 0)
            dev = float(problem.pi_star[m]) - pi_m
            model.addCons(w[m] >= float(p.C * problem.T[m]) * dev * dev)
        switch = quicksum(p.switch_cost * (1.0 - alpha[i][j]) for i, j in _switching(problem))
        model.setObjective(quicksum(z) + quicksum(w) + switch, "minimize")
        build = time.perf_counter() - t0

        t1 = time.perf_counter()
        model.optimize()
        elapsed = time.perf_counter() - t1

        st = model.getStatus()
        status = {"optimal": "optimal", "timelimit": "time_limit", "infeasible": "infeasible"}.get(
            st, f"error: status {st}"
        )
        info = {"vars": model.getNVars(), "constrs": model.getNConss(), "nodes": float(model.getNNodes())}
        if model.getNSols() == 0:
            return AnchorResult("scip", status, solve_time_s=elapsed, build_time_s=build, info=info)
        sol = model.getBestSol()
        a = np.array([[model.getSolVal(sol, alpha[i][m]) for m in range(M)] for i in range(N)])
        top, frac = _round_top(a)
        info["gap"] = float(model.getGap())
        return AnchorResult("scip", status, float(model.getObjVal()), top, elapsed, build, frac, info)
    except Exception as exc:
        return AnchorResult("scip", f"error: {type(exc).__name__}: {exc}", build_time_s=time.perf_counter() - t0)
